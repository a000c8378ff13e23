"""parallel_env: PettingZoo API, multi-step determinism, rgb_array rendering."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils import parallel_to_aec

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv, parallel_env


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


def test_same_episode_as_batched_env():
    env = parallel_env(seed=3)
    obs, _ = env.reset()
    batched = BatchedSearchEnv(EnvConfig(), 1, seed=3)
    np.testing.assert_array_equal(np.stack(list(obs.values())), batched.reset()[0])
    rng = np.random.default_rng(0)
    for _ in range(60):
        acts = rng.integers(0, 3, (1, 3))
        obs, rew, *_ = env.step(dict(zip(env.agents, acts[0].tolist(), strict=True)))
        b_obs, b_rew, *_ = batched.step(acts)
        # The same numbers but for the clip to the Box, which moves (cos φ, sin φ) by ulp.
        seen = np.stack(list(obs.values()))
        np.testing.assert_array_equal(seen, np.clip(b_obs[0], -1.0, 1.0))
        np.testing.assert_allclose(seen, b_obs[0], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(env.state(), np.clip(batched.state()[0], -1.0, 1.0))
        assert rew["agent_2"] == b_rew[0]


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
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="human")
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
    np.testing.assert_array_equal(np.stack(list(obs.values())), b_obs[0])
