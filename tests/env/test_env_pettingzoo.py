"""parallel_env: PettingZoo API and its tests, multi-step determinism, dtype, infos, rendering."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.utils import parallel_to_aec

from mtsearch import EnvConfig
from mtsearch.env import COMPONENTS, BatchedSearchEnv, parallel_env, pettingzoo_env, viewer


def test_parallel_api_test_passes():
    parallel_api_test(parallel_env(EnvConfig(max_steps=60)), num_cycles=100)


def test_aec_api_test_passes():
    # The AEC test checks every observation against its Box: cos φ and sin φ, kept by the
    # angle-sum rule, drift past ±1 by a few ulp within tens of steps.
    api_test(parallel_to_aec(parallel_env(EnvConfig(max_steps=60))), num_cycles=100)


def test_spaces_contain_observations():
    env = parallel_env()
    obs, _ = env.reset(seed=1)
    for agent, o in obs.items():
        assert env.observation_space(agent).contains(o)
        assert env.action_space(agent).n == 3
    assert env.state_space.contains(env.state())


def _trajectory(seed, steps=120):
    env = parallel_env(EnvConfig(max_steps=steps), seed=seed)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [np.stack(list(obs.values()))]
    rewards = []
    while env.agents:
        acts = {a: int(rng.integers(3)) for a in env.agents}
        obs, rew, *_ = env.step(acts)
        out.append(np.stack(list(obs.values())))
        rewards.append(rew["agent_0"])
    return np.stack(out), np.array(rewards)


def test_multi_step_determinism():
    a_obs, a_rew = _trajectory(5)
    b_obs, b_rew = _trajectory(5)
    np.testing.assert_array_equal(a_obs, b_obs)
    np.testing.assert_array_equal(a_rew, b_rew)
    c_obs, _ = _trajectory(6)
    assert not np.array_equal(a_obs[: len(c_obs)], c_obs[: len(a_obs)])
    assert len(a_rew) == 120  # truncation at T_max ends every agent


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_same_episode_as_batched_env(dtype):
    env = parallel_env(seed=3, dtype=dtype)
    obs, _ = env.reset()
    batched = BatchedSearchEnv(EnvConfig(), 1, seed=3)
    first = np.stack(list(obs.values()))
    assert first.dtype == dtype
    np.testing.assert_array_equal(first, batched.reset()[0].astype(dtype))
    rng = np.random.default_rng(0)
    for _ in range(60):
        acts = rng.integers(0, 3, (1, 3))
        obs, rew, *_ = env.step(dict(zip(env.agents, acts[0].tolist(), strict=True)))
        b_obs, b_rew, *_ = batched.step(acts)
        # The same numbers but for the clip to the Box, which moves (cos φ, sin φ) by ulp,
        # and the cast to dtype after it.
        seen = np.stack(list(obs.values()))
        assert seen.dtype == dtype and env.state().dtype == dtype
        np.testing.assert_array_equal(seen, np.clip(b_obs[0], -1.0, 1.0).astype(dtype))
        tol = 1e-14 if dtype == np.float64 else 6e-8
        np.testing.assert_allclose(seen, b_obs[0], rtol=tol, atol=1e-14)
        state = np.clip(batched.state()[0], -1.0, 1.0).astype(dtype)
        np.testing.assert_array_equal(env.state(), state)
        assert rew["agent_2"] == b_rew[0]  # rewards stay the kernels' float64


def test_float32_by_default_and_spaces_follow_dtype():
    env = parallel_env()
    assert env.dtype == np.float32
    assert env.observation_space("agent_0").dtype == np.float32
    assert env.state_space.dtype == np.float32
    for given in (np.float64, "float64", np.dtype("f8"), float):
        env = parallel_env(dtype=given)
        assert env.dtype == np.float64 and env.state_space.dtype == np.float64
        assert env.observation_space("agent_1").dtype == np.float64


@pytest.mark.parametrize("bad", [np.float16, "int32", np.int64, None, True, "nonsense", int])
def test_bad_dtype_names_the_field_and_the_choices(bad):
    pattern = r"^parallel_env\.dtype = .* is invalid: allowed np\.float32 .* or np\.float64"
    with pytest.raises(ValueError, match=pattern):
        parallel_env(dtype=bad)


def test_rgb_array_render():
    env = parallel_env(render_mode="rgb_array", seed=0)
    env.reset()
    env.step({a: 0 for a in env.agents})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # Agent 0 is drawn in green, unfound targets in black.
    green = (frame[..., 1] > 100) & (frame[..., 0] < 60) & (frame[..., 2] < 60)
    black = (frame < 30).all(axis=-1)
    assert green.sum() > 20 and black.sum() > 20
    assert parallel_env().render() is None


def test_bad_render_mode_and_missing_actions():
    with pytest.raises(ValueError, match=r"render_mode = 'ansi' .* 'human', 'rgb_array'"):
        parallel_env(render_mode="ansi")
    env = parallel_env()
    env.reset()
    with pytest.raises(
        ValueError, match=r"every live agent acts .*missing \['agent_1', 'agent_2'\]"
    ):
        env.step({"agent_0": 0})


@pytest.mark.parametrize("bad", [1.5, 1.0, 3, -1, True, np.bool_(False), "1", None, np.array([1])])
def test_bad_action_names_the_agent_and_the_allowed_actions(bad):
    env = parallel_env()
    env.reset()
    pattern = (
        r"^parallel_env\.step\.actions\['agent_1'\] = .* is invalid: allowed an integer in \[0, 2\]"
    )
    with pytest.raises(ValueError, match=pattern) as err:
        env.step({"agent_0": 0, "agent_1": bad, "agent_2": 0})
    assert "shape" not in str(err.value)  # nothing of the batched env's internal arrays
    assert env.batched.t[0] == 0  # the env did not step


def test_action_for_an_unknown_agent_is_rejected():
    env = parallel_env()
    env.reset()
    with pytest.raises(
        ValueError, match=r"actions\['agent_9'\] = 0 is invalid: allowed .*'agent_0'"
    ):
        env.step({"agent_0": 0, "agent_1": 0, "agent_2": 0, "agent_9": 0})
    assert env.batched.t[0] == 0


def test_numpy_integer_actions_are_accepted():
    env = parallel_env(seed=2)
    env.reset()
    batched = BatchedSearchEnv(EnvConfig(), 1, seed=2)
    batched.reset()
    obs, *_ = env.step({"agent_0": np.int8(2), "agent_1": np.uint64(0), "agent_2": np.array(1)})
    b_obs, *_ = batched.step(np.array([[2, 0, 1]]))
    np.testing.assert_array_equal(np.stack(list(obs.values())), b_obs[0].astype(np.float32))


INFO_KEYS = {f"reward_{c}" for c in COMPONENTS} | {"sensor", "odor", "targets_found"}


def test_infos_have_the_same_flat_keys_at_reset_and_step_one_dict_per_agent():
    env = parallel_env(EnvConfig(max_steps=80), seed=4)
    batched = BatchedSearchEnv(EnvConfig(max_steps=80), 1, seed=4)
    batched.reset()
    _, infos = env.reset()
    for i, info in enumerate(infos.values()):
        assert set(info) == INFO_KEYS
        assert all(info[f"reward_{c}"] == 0.0 for c in COMPONENTS)
        assert info["odor"] == batched.odor[0, i] and info["sensor"] == 0.0
        assert info["targets_found"] == 0
    rng = np.random.default_rng(1)
    while env.agents:
        acts = rng.integers(0, 3, (1, 3))
        _, rew, *_, infos = env.step(dict(zip(env.agents, acts[0].tolist(), strict=True)))
        _, b_rew, *_, b_info = batched.step(acts)
        assert len({id(info) for info in infos.values()}) == 3
        for i, info in enumerate(infos.values()):
            assert set(info) == INFO_KEYS
            assert all(type(v) in (float, int) for v in info.values())
            for c in COMPONENTS:
                assert info[f"reward_{c}"] == b_info["reward_components"][c][0]
            assert info["sensor"] == b_info["sensor"][0, i]
            assert info["odor"] == b_info["odor"][0, i]
            assert info["targets_found"] == batched.found[0].sum()
        total = sum(infos["agent_0"][f"reward_{c}"] for c in COMPONENTS)
        assert total == pytest.approx(rew["agent_0"], abs=1e-12) and rew["agent_0"] == b_rew[0]
        infos["agent_0"]["sensor"] = -1.0  # a client writing into one agent's dict
        assert infos["agent_1"]["sensor"] != -1.0
    assert batched.found[0].sum() > 0  # the episode found something, so the counts moved


def test_max_cycles_is_t_max():
    env = parallel_env(EnvConfig(max_steps=400), max_cycles=7)
    assert env.config.max_steps == 7
    env.reset(seed=0)
    steps = 0
    while env.agents:
        *_, trunc, _ = env.step({a: 0 for a in env.agents})
        steps += 1
    assert steps == 7 and all(trunc.values())


@pytest.mark.parametrize("bad", [0, 1.5, True, "7", 1_000_001])
def test_bad_max_cycles_names_the_field_and_the_range(bad):
    with pytest.raises(
        ValueError, match=r"^parallel_env\.max_cycles = .* is invalid: allowed None or an integer"
    ):
        parallel_env(max_cycles=bad)


def test_pettingzoo_max_cycles_test_passes():
    max_cycles_test(pettingzoo_env)  # its parallel_env and its AEC env


def test_pettingzoo_seed_tests_pass_over_a_whole_episode():
    # parallel_seed_test stops after its first step (its `any(terminations1)` reads the dict's
    # keys), so the AEC seed_test and the loop below cover the whole episode of 60 cycles.
    parallel_seed_test(lambda: parallel_env(EnvConfig(max_steps=60)))
    seed_test(lambda: pettingzoo_env.env(EnvConfig(max_steps=60)), num_cycles=100)
    envs = [parallel_env(EnvConfig(max_steps=60)) for _ in range(2)]
    outs = [e.reset(seed=42) for e in envs]
    assert data_equivalence(*outs)
    for e in envs:
        e.action_space("agent_0").seed(42)
    cycles = 0
    while envs[0].agents:
        acts = [{a: e.action_space(a).sample() for a in e.agents} for e in envs]
        assert data_equivalence(*acts)
        outs = [e.step(a) for e, a in zip(envs, acts, strict=True)]
        assert data_equivalence(*outs) and data_equivalence(envs[0].state(), envs[1].state())
        cycles += 1
    assert cycles == 60 and not envs[1].agents


@pytest.fixture
def agg():
    """pyplot on Agg, the backend of a machine without a display."""
    before = plt.get_backend()
    plt.switch_backend("agg")
    yield
    plt.switch_backend(before)


def test_pettingzoo_render_test_passes(agg):
    with pytest.warns(RuntimeWarning, match="opens no window"):
        render_test(lambda render_mode=None: pettingzoo_env.env(render_mode=render_mode))


def test_human_render_headless_warns_once_and_draws_nothing(agg):
    assert not viewer.can_show()
    env = parallel_env(render_mode="human")
    env.reset()
    figures = plt.get_fignums()
    with pytest.warns(RuntimeWarning) as caught:
        assert env.render() is None
        env.step({a: 1 for a in env.agents})
        assert env.render() is None
    assert [str(w.message) for w in caught] == [
        "render_mode 'human' draws nothing: matplotlib's backend 'agg' opens no window "
        "(no display?); use 'rgb_array' for frames"
    ]
    assert plt.get_fignums() == figures
    env.close()


def test_can_show_follows_the_backend(monkeypatch):
    monkeypatch.setattr(viewer.plt, "get_backend", lambda: "TkAgg")
    assert viewer.can_show()
    monkeypatch.setattr(viewer.plt, "get_backend", lambda: "pdf")
    assert not viewer.can_show()


def test_human_render_draws_each_frame_in_one_window(agg, monkeypatch):
    monkeypatch.setattr(viewer, "can_show", lambda: True)  # a display, as far as render knows
    env = parallel_env(render_mode="human", seed=1)
    env.reset()
    before = set(plt.get_fignums())
    assert env.render() is None
    for _ in range(3):
        env.step({a: 0 for a in env.agents})
        assert env.render() is None
    opened = set(plt.get_fignums()) - before
    assert len(opened) == 1
    (ax,) = plt.figure(opened.pop()).axes
    assert ax.get_title() == "t = 3"
    assert len(ax.lines) == 3  # one trail per agent
    env.close()
    assert set(plt.get_fignums()) == before
