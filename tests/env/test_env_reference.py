"""The numba kernels equal the plain-Python reference to 1e-12 on random states: their
outputs, and every episode field of the one state record both build."""

import numpy as np
import pytest
from env_helpers import assert_step_equal

from mtsearch import EnvConfig
from mtsearch.config import BOUNDARY_RULES
from mtsearch.env import BatchedSearchEnv
from mtsearch.env import kernels as K
from mtsearch.env.reference import ReferenceEnv
from mtsearch.env.types import DERIVED_FIELDS, EPISODE_FIELDS, EnvState


def _random_state(rng, cfg):
    n, m = cfg.n_agents, cfg.n_targets
    # Agents in a small box so pairs collide and push; targets near them so they get found.
    centre = rng.uniform(3.0, 97.0, 2)
    agents = np.clip(centre + rng.uniform(-2.0, 2.0, (n, 2)), 0.0, 100.0)
    if rng.random() < 0.3:
        agents[0, 0] = rng.choice([0.0, 100.0])  # on the boundary
    if n > 1 and rng.random() < 0.2:
        agents[1] = agents[0]  # d = 0
    targets = np.clip(centre + rng.uniform(-25.0, 25.0, (m, 2)), 0.0, 100.0)
    return {
        "agent_pos": agents,
        "heading": rng.uniform(-4.0, 4.0, n),
        "target_pos": targets,
        "found": rng.random(m) < 0.3,
        "t": int(rng.integers(0, cfg.max_steps)),
        "contact": rng.random(n) < 0.5,
    }


CONFIGS = [
    EnvConfig(max_steps=60),
    EnvConfig(start="centralized", target_mode=1, n_agents=5, n_targets=7, max_steps=60),
    EnvConfig(
        target_mode=0,
        deter=True,
        n_agents=2,
        n_targets=4,
        detection_prob=0.5,
        false_alarm_prob=0.3,
        odor_values=(-1.0, 2.0, 4.0),
        reference_direction=(1.0, 1.0),
        max_steps=60,
        yaw_actions_deg=(0.0, 45.0, -45.0, 10.0),
    ),
    EnvConfig(target_mode=2, n_agents=1, n_targets=3, max_steps=60, presence_penalty=2.0),
]


def assert_same_record(kernel: EnvState, reference: EnvState) -> None:
    """Every episode field of the state record equal (floats to 1e-12, headings up to a turn
    of 2π); the reference keeps none of the kernels' caches."""
    assert set(EPISODE_FIELDS) | set(DERIVED_FIELDS) == set(EnvState._fields)
    for name in DERIVED_FIELDS:
        assert getattr(reference, name) is None, name
    for name in EPISODE_FIELDS:
        got, want = getattr(kernel, name), getattr(reference, name)
        assert got.shape == want.shape and got.dtype == want.dtype, name
        if name == "agents":
            turns = (got[K.A_PHI] - want[K.A_PHI]) / (2 * np.pi)
            np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)
            got, want = np.delete(got, K.A_PHI, axis=0), np.delete(want, K.A_PHI, axis=0)
        if got.dtype == np.float64:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(got, want, err_msg=name)


@pytest.mark.parametrize("boundary", BOUNDARY_RULES)
@pytest.mark.parametrize("cfg", CONFIGS, ids=range(len(CONFIGS)))
def test_kernel_equals_reference_on_random_states(cfg, boundary):
    cfg = cfg.replace(boundary=boundary)
    rng = np.random.default_rng(7)
    seeds = [11, 12, 13]
    env = BatchedSearchEnv([cfg] * 3, seed=seeds, stream=5)
    refs = [ReferenceEnv(cfg, s, 5) for s in seeds]
    for _episode in range(4):
        obs = env.reset()
        for b, r in enumerate(refs):
            np.testing.assert_allclose(obs[b], r.reset(), rtol=0, atol=1e-12)
            np.testing.assert_array_equal(env.target_pos[b], np.array(r.targets))
        states = [_random_state(rng, cfg) for _ in refs]
        batch = {k: np.stack([s[k] for s in states]) for k in states[0]}
        obs = env.set_state(**batch)
        for b, r in enumerate(refs):
            np.testing.assert_allclose(obs[b], r.set_state(**states[b]), rtol=0, atol=1e-12)
        for _step in range(40):
            acts = rng.integers(0, cfg.n_actions, (3, cfg.n_agents))
            assert_step_equal(env, refs, acts)
            for b, r in enumerate(refs):
                assert_same_record(env.record(slice(b, b + 1)), r.record())
                np.testing.assert_allclose(env.state()[b], r.state(), rtol=0, atol=1e-12)
                assert env.found_step[b].tolist() == r.found_step
                assert env.contact[b].tolist() == r.contact
                # The same heading, up to a turn of 2π.
                turns = (env.heading[b] - np.array(r.heading)) / (2 * np.pi)
                np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)


@pytest.mark.parametrize("boundary", BOUNDARY_RULES)
def test_reference_runs_a_whole_default_episode_like_the_kernel(boundary):
    cfg = EnvConfig(boundary=boundary)
    env = BatchedSearchEnv(cfg, 2, seed=3)
    refs = [ReferenceEnv(cfg, 3, b) for b in range(2)]
    env.reset()
    for r in refs:
        r.reset()
    rng = np.random.default_rng(0)
    total = np.zeros(2)
    r_total = [0.0, 0.0]
    for _ in range(cfg.max_steps):
        acts = rng.integers(0, 3, (2, 3))
        _, reward, term, trunc, _ = env.step(acts)
        total += reward
        for b, r in enumerate(refs):
            r_total[b] += r.step(acts[b])[1]
        if (term | trunc).all():
            break
    assert env.done.all()
    np.testing.assert_allclose(total, r_total, rtol=0, atol=1e-9)
    np.testing.assert_allclose(env.agent_pos, [r.pos for r in refs], rtol=0, atol=1e-12)
