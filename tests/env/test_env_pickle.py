"""Pickled and copied envs continue bit for bit (SuperSuit and process pools copy envs)."""

import copy
import pickle

import cloudpickle
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

from mtsearch import EnvConfig
from mtsearch.env import COMPONENTS, BatchedSearchEnv, parallel_env
from mtsearch.env.types import EnvState

COPIES = {
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
    "cloudpickle": lambda env: cloudpickle.loads(cloudpickle.dumps(env)),
    "deepcopy": copy.deepcopy,
}


def _batched_step(env, actions):
    """Everything one step of a batched env shows, plus its state afterwards."""
    obs, reward, term, trunc, info = env.step(actions)
    comps = np.stack([info["reward_components"][c] for c in COMPONENTS], axis=1)
    done = term | trunc
    reset = env.reset(done) if done.any() else None
    return obs, reward, term, trunc, comps, info["sensor"], info["odor"], reset, env.state()


def _assert_records_equal(a, b):
    for name, x, y in zip(EnvState._fields, a.record(), b.record(), strict=True):
        np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("threads", [1, 2])
def test_batched_copy_mid_episode_continues_bit_for_bit(how, threads):
    # Short episodes, each finished env reset at once: the copy must carry the RNG states
    # into its later episodes too; the "once" rule keeps the contact flags in the state.
    cfg = EnvConfig(max_steps=30, boundary="once")
    env = BatchedSearchEnv(cfg, 4, seed=11, threads=threads)
    env.reset()
    rng = np.random.default_rng(5)
    for _ in range(17):
        _batched_step(env, rng.integers(0, 3, (4, 3)))
    twin = COPIES[how](env)
    assert twin.threads == threads and twin._record is not env._record
    _assert_records_equal(env, twin)
    for _ in range(100):
        actions = rng.integers(0, 3, (4, 3))
        for x, y in zip(_batched_step(env, actions), _batched_step(twin, actions), strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(env.contact, twin.contact)
    _assert_records_equal(env, twin)
    assert twin.t.max() > 0 and env.get_rng_state().tobytes() == twin.get_rng_state().tobytes()


@pytest.mark.parametrize("how", sorted(COPIES))
def test_batched_copy_is_independent_and_its_views_follow_its_own_state(how):
    env = BatchedSearchEnv(EnvConfig(), 2, seed=3)
    fresh = COPIES[how](env)  # before the first reset
    env.reset()
    fresh.reset()
    _assert_records_equal(env, fresh)
    for _ in range(5):
        env.step(np.zeros((2, 3), dtype=np.int64))
    twin = COPIES[how](env)
    pos, t = env.agent_pos.copy(), env.t.copy()
    twin.step(np.full((2, 3), 2))
    np.testing.assert_array_equal(env.agent_pos, pos)  # the original did not move
    np.testing.assert_array_equal(env.t, t)
    assert (twin.t == t + 1).all()
    assert not np.array_equal(twin.agent_pos, pos)  # the copy's views see its own steps
    twin.set_state(heading=np.zeros(3))
    np.testing.assert_array_equal(twin.heading, np.zeros((2, 3)))
    assert (env.heading != 0).any()
    obs, reward = np.empty((2, 3, twin.observation_dim)), np.empty(2)
    twin.step_into(np.ones((2, 3), dtype=np.int64), obs, reward)
    np.testing.assert_array_equal(obs, twin.observe())


@pytest.mark.parametrize("how", sorted(COPIES))
def test_parallel_env_copy_mid_episode_continues_bit_for_bit(how):
    env = parallel_env(EnvConfig(max_steps=40), seed=9, render_mode="rgb_array")
    env.reset()
    rng = np.random.default_rng(2)

    def act(e):
        return {a: int(rng.integers(3)) for a in e.agents}

    for _ in range(25):
        env.step(act(env))
    twin = COPIES[how](env)
    np.testing.assert_array_equal(twin.render(), env.render())  # the trails came along
    # Past the episode's end: reset() without a seed goes on with each env's own stream.
    for _ in range(60):
        if not env.agents:
            assert data_equivalence(env.reset(), twin.reset())
        actions = act(env)
        assert data_equivalence(env.step(actions), twin.step(actions))
        assert data_equivalence(env.state(), twin.state())
    assert twin.batched.t[0] == env.batched.t[0] > 0


def test_parallel_env_with_a_window_pickles():
    env = parallel_env(render_mode="human")
    env.reset()
    twin = pickle.loads(pickle.dumps(env))
    assert twin.render_mode == "human" and twin._window is not env._window
    assert data_equivalence(twin.reset(seed=1), env.reset(seed=1))
