"""BatchedSearchEnv's contract: shapes, views, streams, populations, no auto-reset, errors."""

import re

import numpy as np
import pytest

from mtsearch import EnvConfig
from mtsearch.env import COMPONENTS, BatchedSearchEnv, observation_dim, state_dim


def test_shapes_and_dims():
    cfg = EnvConfig(n_agents=4, n_targets=6)
    env = BatchedSearchEnv(cfg, 5, seed=0)
    assert observation_dim(4) == env.observation_dim == 2 * 4 + 6
    assert state_dim(4, 6) == env.state_dim == 4 * 4 + 3 * 6 + 1
    obs = env.reset()
    assert obs.shape == (5, 4, 14) and obs.dtype == np.float64
    obs, reward, term, trunc, info = env.step(np.zeros((5, 4), np.int64))
    assert reward.shape == term.shape == trunc.shape == (5,)
    comps = info["reward_components"]
    assert list(comps) == list(COMPONENTS) and len(comps) == len(COMPONENTS)
    assert all(comps[k].shape == (5,) for k in comps) and "odor" in comps and "x" not in comps
    np.testing.assert_array_equal(sum(comps.values()), reward)
    with pytest.raises(TypeError):
        comps["odor"] = reward  # read-only: the step's record
    with pytest.raises(KeyError):
        comps["x"]
    assert info["sensor"].shape == info["odor"].shape == (5, 4)
    assert env.state().shape == (5, 35)
    assert env.agent_pos.shape == (5, 4, 2) and env.target_pos.shape == (5, 6, 2)
    assert env.found.shape == env.found_step.shape == (5, 6)
    assert env.heading.shape == (5, 4) and env.t.shape == env.done.shape == (5,)


def test_observation_and_state_layout():
    env = BatchedSearchEnv(EnvConfig(n_agents=2, n_targets=2, max_steps=10), 1, seed=0)
    env.reset()
    obs = env.set_state(
        agent_pos=np.array([[10.0, 20.0], [40.0, 80.0]]),
        heading=np.array([0.0, np.pi / 2]),
        target_pos=np.array([[5.0, 5.0], [95.0, 50.0]]),
        found=np.array([True, False]),
        t=4,
    )
    expect0 = [0.1, 0.2, 1.0, 0.0, 0.3, 0.6, 0.0, 0.0, 0.5, 0.4]
    np.testing.assert_allclose(obs[0, 0], expect0, atol=1e-15)
    np.testing.assert_allclose(obs[0, 1, :6], [0.4, 0.8, 0.0, 1.0, -0.3, -0.6], atol=1e-15)
    state = [0.1, 0.2, 1.0, 0.0, 0.4, 0.8, 0.0, 1.0, 0.05, 0.05, 1.0, 0.95, 0.5, 0.0, 0.4]
    np.testing.assert_allclose(env.state()[0], state, atol=1e-15)


def test_views_are_read_only():
    env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
    env.reset()
    for name in ("agent_pos", "heading", "target_pos", "found", "found_step", "t", "done"):
        with pytest.raises(ValueError):
            getattr(env, name)[...] = 0


def test_returned_arrays_are_copies():
    env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
    first = env.reset()
    keep = first.copy()
    env.step(np.ones((2, 3), np.int64))
    np.testing.assert_array_equal(first, keep)


def test_episode_b_is_the_same_whatever_the_batch_size():
    cfg = EnvConfig()
    a = BatchedSearchEnv(cfg, 2, seed=9)
    b = BatchedSearchEnv(cfg, 7, seed=9)
    acts = np.random.default_rng(1).integers(0, 3, (30, 7, 3))
    np.testing.assert_array_equal(a.reset(), b.reset()[:2])
    for k in range(30):
        oa = a.step(acts[k, :2])[0]
        ob = b.step(acts[k])[0]
        np.testing.assert_array_equal(oa, ob[:2])


def test_stream_offsets_and_seed_sequences():
    cfg = EnvConfig()
    ref = BatchedSearchEnv(cfg, 12, seed=7)
    ref.reset()
    shifted = BatchedSearchEnv(cfg, 2, seed=7, stream=10)
    shifted.reset()
    np.testing.assert_array_equal(shifted.target_pos, ref.target_pos[10:12])
    pop = BatchedSearchEnv(cfg, seed=[5, 6], num_envs=2)
    pop.reset()
    for b, s in enumerate([5, 6]):
        alone = BatchedSearchEnv(cfg, 1, seed=s)
        alone.reset()
        np.testing.assert_array_equal(pop.target_pos[b], alone.target_pos[0])


def test_population_of_configs_steps_like_each_alone():
    configs = [
        EnvConfig(start="centralized", target_mode=0, deter=True),
        EnvConfig(find_reward=7.0, detection_radius=20.0, odor_edges=(20.0, 22.0, 24.0, 26.0)),
        EnvConfig(target_mode=1, movement_cost=-2.0),
    ]
    seeds = [1, 2, 3]
    pop = BatchedSearchEnv(configs, seed=seeds)
    alone = [BatchedSearchEnv(c, 1, seed=s) for c, s in zip(configs, seeds, strict=True)]
    pop_obs = pop.reset()
    for b, env in enumerate(alone):
        np.testing.assert_array_equal(pop_obs[b], env.reset()[0])
    rng = np.random.default_rng(3)
    for _ in range(60):
        acts = rng.integers(0, 3, (3, 3))
        o_pop, r_pop, *_ = pop.step(acts)
        for b, env in enumerate(alone):
            o_one, r_one, *_ = env.step(acts[b : b + 1])
            np.testing.assert_array_equal(o_pop[b], o_one[0])
            assert r_pop[b] == r_one[0]


@pytest.mark.parametrize("threads", [1, 2])
def test_population_of_boundary_rules_steps_like_each_alone(threads):
    # A batch with a rule other than "clip" steps all its envs in the rules' loop: its "clip"
    # envs must still give the numbers of a batch of "clip" envs alone.
    rules = ["clip", "once", "reflect", "clip", "reflect", "once"]
    configs = [EnvConfig(boundary=r, max_steps=120) for r in rules]
    pop = BatchedSearchEnv(configs, seed=list(range(6)), threads=threads)
    alone = [BatchedSearchEnv(c, 1, seed=b) for b, c in enumerate(configs)]
    pop.reset()
    for env in alone:
        env.reset()
    rng = np.random.default_rng(5)
    paid = np.zeros(6)
    for _ in range(120):
        acts = rng.integers(0, 3, (6, 3))
        o_pop, r_pop, *_, info = pop.step(acts)
        paid += info["reward_components"]["boundary"]
        for b, env in enumerate(alone):
            o_one, r_one, *_ = env.step(acts[b : b + 1])
            np.testing.assert_array_equal(o_pop[b], o_one[0])
            assert r_pop[b] == r_one[0]
            np.testing.assert_array_equal(pop.heading[b], env.heading[0])
            np.testing.assert_array_equal(pop.contact[b], env.contact[0])
    assert (paid < 0).all()  # every env met the boundary


def test_no_auto_reset_and_masked_reset():
    env = BatchedSearchEnv(EnvConfig(max_steps=3), 3, seed=0)
    env.reset()
    for _ in range(3):
        _, _, _, trunc, _ = env.step(np.zeros((3, 3), np.int64))
    assert trunc.all() and env.done.all()
    pos = env.agent_pos.copy()
    obs, reward, term, trunc, _ = env.step(np.ones((3, 3), np.int64))
    assert (reward == 0).all() and trunc.all() and not term.any()
    np.testing.assert_array_equal(env.agent_pos, pos)
    env.reset(np.array([False, True, False]))
    assert env.done.tolist() == [True, False, True]
    assert env.t.tolist() == [3, 0, 3]
    np.testing.assert_array_equal(env.agent_pos[[0, 2]], pos[[0, 2]])


def test_done_envs_keep_their_state_beside_running_ones():
    # The move loop runs over every env at once; a finished env's lanes must keep their values.
    env = BatchedSearchEnv(EnvConfig(max_steps=3), 9, seed=0)
    env.reset()
    for _ in range(3):
        env.step(np.zeros((9, 3), np.int64))
    running = np.arange(9) % 3 == 1
    env.reset(running)
    pos, heading, state = env.agent_pos.copy(), env.heading.copy(), env.state()
    _, reward, *_ = env.step(np.ones((9, 3), np.int64))
    np.testing.assert_array_equal(env.agent_pos[~running], pos[~running])
    np.testing.assert_array_equal(env.heading[~running], heading[~running])
    np.testing.assert_array_equal(env.state()[~running], state[~running])
    assert (reward[~running] == 0).all()
    assert (env.heading[running] != heading[running]).all()
    assert (env.agent_pos[running] != pos[running]).any(axis=-1).all()


def test_masked_reset_continues_each_stream():
    # Resetting env 1 alone twice gives its 2nd and 3rd episodes, as full resets would.
    cfg = EnvConfig(target_mode=1)
    full = BatchedSearchEnv(cfg, 2, seed=4)
    layouts = []
    for _ in range(3):
        full.reset()
        layouts.append(full.target_pos[1].copy())
    part = BatchedSearchEnv(cfg, 2, seed=4)
    part.reset()
    for k in (1, 2):
        part.reset(np.array([False, True]))
        np.testing.assert_array_equal(part.target_pos[1], layouts[k])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": None}, "num_envs"),
        ({"num_envs": 2, "seed": -1}, "seed"),
        ({"num_envs": 2, "seed": 1.5}, "seed"),
        ({"num_envs": 2, "seed": [1, 2, 3]}, "seed"),
        ({"num_envs": 2, "seed": [1, -2]}, "seed[1]"),
        ({"num_envs": 2, "stream": -1}, "stream"),
    ],
)
def test_bad_constructor_arguments(kwargs, field):
    with pytest.raises(ValueError, match=rf"^BatchedSearchEnv\.{re.escape(field)} = .*allowed"):
        BatchedSearchEnv(EnvConfig(), **kwargs)


@pytest.mark.parametrize("name", ["n_agents", "n_targets", "max_steps"])
def test_population_must_agree_on_sizes(name):
    other = EnvConfig(**{name: 5})
    with pytest.raises(ValueError, match=rf"config\[1\]\.{name}"):
        BatchedSearchEnv([EnvConfig(), other])


@pytest.mark.parametrize(
    "actions",
    [
        np.zeros((2, 2), np.int64),
        np.full((2, 3), 3),
        np.full((2, 3), -1),
        np.zeros((2, 3), np.float64),
    ],
)
def test_bad_actions(actions):
    env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"BatchedSearchEnv\.step\.actions .*\[0, 2\]"):
        env.step(actions)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"agent_pos": np.full((3, 2), 101.0)}, "agent_pos"),
        ({"agent_pos": np.zeros((4, 2))}, "agent_pos"),
        ({"target_pos": np.full((15, 2), -1.0)}, "target_pos"),
        ({"heading": np.array([0.0, np.nan, 0.0])}, "heading"),
        ({"found": np.zeros(15)}, "found"),
        ({"t": 400}, "t"),
        ({"t": -1}, "t"),
        ({"contact": np.zeros(3)}, "contact"),
        ({"contact": np.zeros((1, 4), bool)}, "contact"),
    ],
)
def test_bad_set_state(kwargs, field):
    env = BatchedSearchEnv(EnvConfig(), 1, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=rf"BatchedSearchEnv\.set_state\.{field} = "):
        env.set_state(**kwargs)


def _snapshot(env):
    views = ("agent_pos", "heading", "contact", "target_pos", "found", "found_step", "t", "done")
    return {
        **{name: getattr(env, name).copy() for name in views},
        "obs": env.observe(),
        "state": env.state(),
        "rng": env.get_rng_state(),
    }


_GOOD = {
    "agent_pos": np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]]),
    "heading": np.array([0.5, 1.0, 1.5]),
    "target_pos": np.full((15, 2), 50.0),
    "found": np.arange(15) % 2 == 0,
    "t": 7,
    "contact": np.array([True, False, True]),
}


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("agent_pos", np.full((3, 2), 101.0)),
        ("heading", np.array([0.0, np.inf, 0.0])),
        ("target_pos", np.full((15, 2), -1.0)),
        ("found", np.zeros(15)),
        ("t", 400),
        ("contact", np.zeros(3)),
    ],
)
def test_set_state_is_all_or_nothing(field, bad):
    # Every other argument is valid and would change the env: none of them may be written.
    env = BatchedSearchEnv(EnvConfig(boundary="once"), 1, seed=0)
    env.reset()
    env.step(np.ones((1, 3), np.int64))
    before = _snapshot(env)
    with pytest.raises(ValueError, match=rf"BatchedSearchEnv\.set_state\.{field} = "):
        env.set_state(**{**_GOOD, field: bad})
    after = _snapshot(env)
    for name, value in before.items():
        np.testing.assert_array_equal(after[name], value, err_msg=name)


def test_failed_set_state_does_not_start_the_env():
    env = BatchedSearchEnv(EnvConfig(), 1, seed=0)
    rng = env.get_rng_state()
    with pytest.raises(ValueError, match=r"set_state\.t = "):
        env.set_state(agent_pos=_GOOD["agent_pos"], t=-1)
    np.testing.assert_array_equal(env.get_rng_state(), rng)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((1, 3), np.int64))


def test_out_of_area_message_gives_the_real_bounds():
    env = BatchedSearchEnv(EnvConfig(width=120.0, height=80.5), 1, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"points inside the area \[0, 120\] x \[0, 80\.5\]$"):
        env.set_state(agent_pos=np.full((3, 2), 90.0))
    # Envs of a batch may differ in area: the message names the first env with a point out.
    small = EnvConfig(width=50.0, height=60.0)
    env = BatchedSearchEnv([EnvConfig(), small], seed=0)
    env.reset()
    with pytest.raises(
        ValueError, match=r"points inside each env's area \(env 1: \[0, 50\] x \[0, 60\]\)"
    ):
        env.set_state(target_pos=np.full((15, 2), 55.0))


def test_bad_reset_mask_and_step_before_reset():
    env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((2, 3), np.int64))
    with pytest.raises(ValueError, match=r"reset\.mask"):
        env.reset(np.array([True, False]))  # first reset must cover all
    env.reset()
    with pytest.raises(ValueError, match=r"reset\.mask"):
        env.reset(np.array([1, 0]))


def test_threads_give_the_same_numbers():
    cfg = EnvConfig(max_steps=50)
    one = BatchedSearchEnv(cfg, 37, seed=2)
    many = BatchedSearchEnv(cfg, 37, seed=2, threads=4)
    np.testing.assert_array_equal(one.reset(), many.reset())
    rng = np.random.default_rng(0)
    for _ in range(50):
        acts = rng.integers(0, 3, (37, 3))
        a = one.step(acts)
        b = many.step(acts)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    assert many.done.all()
    with pytest.raises(ValueError, match=r"BatchedSearchEnv\.threads"):
        BatchedSearchEnv(cfg, 2, threads=0)


@pytest.mark.parametrize("threads", [1, 2])
def test_step_into_matches_step(threads):
    cfg = EnvConfig(max_steps=40)
    ref, lean = (BatchedSearchEnv(cfg, 4, seed=7, threads=threads) for _ in range(2))
    obs_ref, obs = ref.reset(), lean.reset()
    reward = np.empty(4)
    rng = np.random.default_rng(0)
    for _ in range(45):
        acts = rng.integers(0, 3, (4, 3))
        obs_ref, r_ref, term, trunc, _ = ref.step(acts)
        lean.step_into(acts, obs, reward)
        np.testing.assert_array_equal(obs, obs_ref)
        np.testing.assert_array_equal(reward, r_ref)
        np.testing.assert_array_equal(lean.terminated, term)
        np.testing.assert_array_equal(lean.truncated, trunc)
    assert lean.done.all()


def test_step_into_rejects_bad_outputs():
    env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
    obs, reward = env.reset(), np.empty(2)
    acts = np.zeros((2, 3), np.int64)
    with pytest.raises(ValueError, match=r"step_into\.obs"):
        env.step_into(acts, obs.astype(np.float32), reward)
    with pytest.raises(ValueError, match=r"step_into\.reward"):
        env.step_into(acts, obs, np.empty(3))
    with pytest.raises(ValueError, match=r"step\.actions"):
        env.step_into(np.full((2, 3), 9), obs, reward)
