"""SPEC §7: the numba kernels equal the plain-Python reference step by step for every target
motion, with and without obstacles: outputs, global state and every episode field of the
state record (target velocities, obstacles and contact counts included)."""

import numpy as np
import pytest
from env_helpers import assert_step_equal
from test_env_reference import assert_same_record

from mtsearch import EnvConfig
from mtsearch.config import TARGET_MOTIONS
from mtsearch.env import BatchedSearchEnv
from mtsearch.env.reference import ReferenceEnv

# Fast, noisy targets so that walls, obstacles and evasion all happen within a short episode.
FAST = {"target_max_speed": 0.8, "target_accel_ratio": 0.5, "evasion_speed": 0.9}


def _check_episodes(cfg, episodes, steps, seeds=(11, 12, 13), stream=5):
    """Whole episodes of random actions from reset, kernel and reference side by side."""
    env = BatchedSearchEnv([cfg] * len(seeds), seed=list(seeds), stream=stream)
    refs = [ReferenceEnv(cfg, s, stream) for s in seeds]
    rng = np.random.default_rng(3)
    blocked = 0
    for _ in range(episodes):
        obs = env.reset()
        for b, r in enumerate(refs):
            np.testing.assert_allclose(obs[b], r.reset(), rtol=0, atol=1e-12)
        for _ in range(steps):
            acts = rng.integers(0, cfg.n_actions, (len(seeds), cfg.n_agents))
            assert_step_equal(env, refs, acts)
            for b, r in enumerate(refs):
                assert_same_record(env.record(slice(b, b + 1)), r.record())
                np.testing.assert_allclose(env.state()[b], r.state(), rtol=0, atol=1e-12)
            if env.done.all():
                break
        blocked += int(env.contacts.sum())
    return blocked


@pytest.mark.parametrize("n_obstacles", [0, 4, 8])
@pytest.mark.parametrize("motion", TARGET_MOTIONS)
def test_kernel_equals_reference_for_every_motion_and_obstacles(motion, n_obstacles):
    cfg = EnvConfig(target_motion=motion, n_obstacles=n_obstacles, max_steps=150, **FAST)
    blocked = _check_episodes(cfg, episodes=2, steps=150)
    if n_obstacles:
        assert blocked > 0  # the rule under test was exercised


@pytest.mark.parametrize("boundary", ["once", "reflect"])
def test_kernel_equals_reference_with_obstacles_under_each_boundary_rule(boundary):
    cfg = EnvConfig(
        boundary=boundary, target_motion="random_walk", n_obstacles=8, max_steps=120, **FAST
    )
    _check_episodes(cfg, episodes=2, steps=120)


@pytest.mark.parametrize("target_mode", [0, 1, 2])
def test_kernel_equals_reference_for_every_target_layout_with_obstacles(target_mode):
    cfg = EnvConfig(target_mode=target_mode, target_motion="drift", n_obstacles=8, max_steps=40)
    _check_episodes(cfg, episodes=3, steps=40)


def test_crowded_agents_pushed_against_obstacles_match():
    """Centralized starts keep the agents within D_a of each other, so pushes meet obstacles."""
    cfg = EnvConfig(
        start="centralized", n_agents=5, target_motion="evasive", n_obstacles=6, max_steps=200
    )
    _check_episodes(cfg, episodes=2, steps=200)


def test_set_state_places_velocities_and_obstacles_in_both():
    cfg = EnvConfig(target_motion="random_walk", n_obstacles=2, n_targets=3, **FAST)
    env = BatchedSearchEnv(cfg, 1, seed=4)
    ref = ReferenceEnv(cfg, 4, 0)
    env.reset()
    ref.reset()
    state = {
        "agent_pos": np.array([[40.0, 41.0], [47.0, 41.0], [60.0, 60.0]]),
        "heading": np.array([1.0, 2.0, -2.0]),
        "target_pos": np.array([[50.0, 42.6], [0.3, 20.0], [80.0, 80.0]]),
        "target_vel": np.array([[0.0, 0.5], [-0.7, 0.0], [0.1, 0.1]]),
        "obstacles": np.array([[50.0, 50.0], [20.0, 80.0]]),
    }
    obs = env.set_state(**{k: v[None] for k, v in state.items()})
    np.testing.assert_allclose(obs[0], ref.set_state(**state), rtol=0, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert_step_equal(env, [ref], rng.integers(0, 3, (1, 3)))
        assert_same_record(env.record(), ref.record())
