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
from mtsearch.env import COMPONENTS, BatchedSearchEnv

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


# What the hash above leaves out: the global state(), the info of step() (reward components,
# sensor, odor), found_step, step_into, set_state's refresh, the final RNG states, and the
# threaded step, which must give the same numbers as one thread.
PINNED_STATE = {
    "clip": "6155fde4333cecd3a5b7cc36220fec0494cb51f285a554f209101b8a61188bec",
    "once": "67c61fc79a55f22ed663d1e48eecce843cac3d4a3f8451e98617b76d1cde47d2",
    "reflect": "edb05482d9f4abece89809454cf5365a4371a03c5ae12549457453412241655e",
}


def state_rollout_hash(config: EnvConfig, threads: int, num_envs: int = 8, steps: int = 1000):
    env = BatchedSearchEnv(config, num_envs, seed=2024, threads=threads)
    rng = np.random.default_rng(23)
    env.reset()
    digest = hashlib.sha256(env.state().tobytes())
    obs = np.empty((num_envs, 3, env.observation_dim))
    reward = np.empty(num_envs)
    for k in range(steps):
        actions = rng.integers(0, config.n_actions, (num_envs, 3))
        if k % 2:
            env.step_into(actions, obs, reward)
            arrays = (obs, reward)
        else:
            _, reward_k, _, _, info = env.step(actions)
            comps = np.stack([info["reward_components"][c] for c in COMPONENTS], axis=1)
            arrays = (reward_k, comps, info["sensor"], info["odor"])
        for arr in (*arrays, env.state(), env.found_step, env.t, env.done, env.contact):
            digest.update(arr.tobytes())
        if k == 500:
            heading = env.heading + 0.25
            digest.update(env.set_state(heading=heading, contact=~env.contact).tobytes())
        done = env.done.copy()
        if done.any():
            env.reset(done)
            digest.update(env.state().tobytes())
    digest.update(env.get_rng_state().tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("boundary", sorted(PINNED_STATE))
def test_pinned_state_info_and_threads(boundary, threads):
    assert state_rollout_hash(EnvConfig(boundary=boundary), threads) == PINNED_STATE[boundary]
