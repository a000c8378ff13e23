"""A pinned rollout: the env's numbers must not change unless a reading changes on purpose.

Table 3 configuration (distributed, 3 agents, 15 targets), 8 envs, 1 000 steps of seeded
random actions, each finished env reset at once with reset(mask); the sha256 covers every
observation, reward and done flag. Each hash was computed by the code it guards ("clip" before
EnvConfig.boundary existed, so the default stays bit for bit what it was): a change of one
means the environment's numbers changed (or the platform's libm did).
"""

import hashlib

import numpy as np
import pytest

from mtsearch import EnvConfig
from mtsearch.config import BOUNDARY_RULES
from mtsearch.env import BatchedSearchEnv

# SPEC §2.1 S6: one hash per boundary rule.
PINNED = {
    "clip": "926b49685ded10e565f7a470d1ec424d79cc78fd994a58d797446be504fcf2cc",
    "once": "cf663ca5f6cac5658ace604276add15af614afaf77ad840572a6e2736ff3a13c",
    "reflect": "050ce828c08160e8a641bcdf293e8657506377099c31bcfd102cf6657ed4c5b5",
}


def rollout_hash(config: EnvConfig, num_envs: int = 8, steps: int = 1000) -> str:
    env = BatchedSearchEnv(config, num_envs, seed=2024)
    rng = np.random.default_rng(17)
    digest = hashlib.sha256(env.reset().tobytes())
    for _ in range(steps):
        obs, reward, term, trunc, _ = env.step(rng.integers(0, config.n_actions, (num_envs, 3)))
        for arr in (obs, reward, term, trunc):
            digest.update(arr.tobytes())
        done = term | trunc
        if done.any():
            digest.update(env.reset(done).tobytes())
    return digest.hexdigest()


def test_every_rule_is_pinned_and_the_default_is_clip():
    assert sorted(PINNED) == sorted(BOUNDARY_RULES)
    assert EnvConfig().boundary == "clip"


@pytest.mark.parametrize("boundary", sorted(PINNED))
def test_pinned_rollout_of_the_table_3_config(boundary):
    assert rollout_hash(EnvConfig(boundary=boundary)) == PINNED[boundary]
