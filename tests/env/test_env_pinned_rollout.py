"""A pinned rollout: the env's numbers must not change unless a reading changes on purpose.

Table 3 configuration (distributed, 3 agents, 15 targets), 8 envs, 1 000 steps of seeded
random actions, each finished env reset at once with reset(mask); the sha256 covers every
observation, reward and done flag. The hash was computed by the code it guards: a change of
it means the environment's numbers changed (or the platform's libm did).
"""

import hashlib

import numpy as np

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv

PINNED = "926b49685ded10e565f7a470d1ec424d79cc78fd994a58d797446be504fcf2cc"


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


def test_pinned_rollout_of_the_table_3_config():
    assert rollout_hash(EnvConfig()) == PINNED
