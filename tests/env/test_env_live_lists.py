"""The kernels' bookkeeping (shared config rows, padded live lists of unfound targets) checked
against the plain-Python reference, which has neither."""

import numpy as np
import pytest
from env_helpers import assert_step_equal

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.env.reference import ReferenceEnv


def test_repeated_configs_share_a_row_and_step_like_the_reference():
    a = EnvConfig(max_steps=80)
    b = EnvConfig(max_steps=80, odor_values=(-1.0, 2.0, 0.5), detection_radius=9.0)
    configs = [a, b, a, b, a]
    seeds = [4, 5, 6, 7, 8]
    env = BatchedSearchEnv(configs, seed=seeds)
    assert len(env._params) == 2  # one row per distinct config
    refs = [ReferenceEnv(c, s, 0) for c, s in zip(configs, seeds, strict=True)]
    obs = env.reset()
    for k, r in enumerate(refs):
        np.testing.assert_allclose(obs[k], r.reset(), rtol=0, atol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(80):
        assert_step_equal(env, refs, rng.integers(0, 3, (5, 3)))


@pytest.mark.parametrize("n_targets", [1, 8, 9, 20])
def test_finds_across_padding_blocks_match_the_reference(n_targets):
    # Targets crowd round the agents so many are found, including the last of a block of 8.
    cfg = EnvConfig(n_targets=n_targets, max_steps=60, detection_prob=0.6, false_alarm_prob=0.3)
    env = BatchedSearchEnv(cfg, 3, seed=2, stream=9)
    refs = [ReferenceEnv(cfg, 2, 9 + k) for k in range(3)]
    env.reset()
    for r in refs:
        r.reset()
    rng = np.random.default_rng(n_targets)
    agents = np.array([[40.0, 40.0], [50.0, 45.0], [60.0, 40.0]])
    for episode in range(2):
        targets = rng.uniform(25.0, 75.0, (3, n_targets, 2))
        found = rng.random((3, n_targets)) < 0.2 * episode
        state = {"agent_pos": agents, "heading": np.zeros(3), "t": 0}
        obs = env.set_state(target_pos=targets, found=found, **state)
        for k, r in enumerate(refs):
            r_obs = r.set_state(target_pos=targets[k], found=found[k], **state)
            np.testing.assert_allclose(obs[k], r_obs, rtol=0, atol=1e-12)
        for _ in range(60):
            assert_step_equal(env, refs, rng.integers(0, 3, (3, 3)))
        assert env.found.sum() > 0
