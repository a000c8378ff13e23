"""Hypothesis properties over random configs, seeds and action sequences."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mtsearch import EnvConfig
from mtsearch.config import BOUNDARY_RULES
from mtsearch.env import COMPONENTS, BatchedSearchEnv, parallel_env

configs = st.builds(
    EnvConfig,
    width=st.floats(20.0, 150.0),
    height=st.floats(20.0, 150.0),
    n_agents=st.integers(1, 4),
    n_targets=st.integers(1, 6),
    detection_radius=st.floats(1.0, 30.0),
    speed=st.floats(0.5, 5.0),
    detection_prob=st.floats(0.0, 1.0),
    false_alarm_prob=st.floats(0.0, 1.0),
    start=st.sampled_from(["distributed", "centralized"]),
    start_y=st.floats(0.0, 20.0),
    initial_heading=st.floats(-10.0, 10.0),
    target_mode=st.sampled_from([0, 1, 2, "mix"]),
    deter=st.booleans(),
    max_steps=st.integers(1, 40),
    boundary=st.sampled_from(BOUNDARY_RULES),
)


@settings(max_examples=30, deadline=None)
@given(
    cfg=configs,
    seed=st.integers(0, 2**63 - 1),
    action_seed=st.integers(0, 2**32 - 1),
)
def test_invariants_of_random_episodes(cfg, seed, action_seed):
    env = BatchedSearchEnv(cfg, 2, seed=seed)
    env.reset()
    rng = np.random.default_rng(action_seed)
    n_found = env.found.sum(axis=1)
    for _ in range(cfg.max_steps + 2):
        was_done = env.done.copy()
        t_before = env.t.copy()
        obs, reward, term, trunc, info = env.step(rng.integers(0, 3, (2, cfg.n_agents)))
        pos = env.agent_pos
        # Agents never leave the area.
        assert (pos[..., 0] >= 0.0).all() and (pos[..., 0] <= cfg.width).all()
        assert (pos[..., 1] >= 0.0).all() and (pos[..., 1] <= cfg.height).all()
        assert ((env.heading >= -math.pi) & (env.heading < math.pi)).all()
        # The observed (cos φ, sin φ) is the heading's, reflected or not (SPEC §2.1 S6).
        np.testing.assert_allclose(obs[..., 2], np.cos(env.heading), rtol=0, atol=1e-9)
        np.testing.assert_allclose(obs[..., 3], np.sin(env.heading), rtol=0, atol=1e-9)
        # Found counts never fall; each found target knows its step.
        now = env.found.sum(axis=1)
        assert (now >= n_found).all()
        n_found = now
        assert ((env.found_step >= 0) == env.found).all()
        # Components sum to the reward.
        total = sum(info["reward_components"][k] for k in COMPONENTS)
        np.testing.assert_allclose(total, reward, rtol=0, atol=1e-9)
        # Time advances only in running envs; done envs stay done with zero reward.
        np.testing.assert_array_equal(env.t, t_before + ~was_done)
        assert (reward[was_done] == 0.0).all()
        assert not (term & trunc).any()
        np.testing.assert_array_equal(env.done, term | trunc)
    assert env.done.all()
    assert (env.t <= cfg.max_steps).all()


@settings(max_examples=30, deadline=None)
@given(
    cfg=configs,
    seed=st.integers(0, 2**63 - 1),
    action_seed=st.integers(0, 2**32 - 1),
)
def test_pettingzoo_observations_and_state_lie_in_their_spaces(cfg, seed, action_seed):
    env = parallel_env(cfg, seed=seed)
    obs, _ = env.reset()
    rng = np.random.default_rng(action_seed)
    while True:
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), (agent, o)
        assert env.state_space.contains(env.state())
        if not env.agents:
            break
        obs, *_ = env.step({a: int(rng.integers(cfg.n_actions)) for a in env.agents})
