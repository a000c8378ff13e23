"""Shared set-up for the environment tests: one env placed exactly with set_state."""

import numpy as np
import pytest

from mtsearch import EnvConfig
from mtsearch.env import COMPONENTS, BatchedSearchEnv

FAR = (2.0, 97.0)  # a target spot far (> 20) from every agent the tests place


def placed(agents, headings, targets=None, found=None, t=0, num_envs=1, seed=0, **config):
    """A reset env whose agents/targets are where the test says (targets default: FAR)."""
    n_targets = config.setdefault("n_targets", 1 if targets is None else len(targets))
    config.setdefault("n_agents", len(agents))
    cfg = EnvConfig(**config)
    env = BatchedSearchEnv(cfg, num_envs, seed=seed)
    env.reset()
    env.set_state(
        agent_pos=np.asarray(agents, dtype=float),
        heading=np.asarray(headings, dtype=float),
        target_pos=np.asarray(targets if targets is not None else [FAR] * n_targets, dtype=float),
        found=np.zeros(n_targets, bool) if found is None else np.asarray(found, bool),
        t=t,
    )
    return env


def step_same(env, actions):
    """Step every env with the same per-agent actions."""
    acts = np.broadcast_to(np.asarray(actions, dtype=np.int64), (env.num_envs, env.n_agents))
    return env.step(acts)


def assert_step_equal(env, refs, acts):
    """One batched step equals each reference env's step to 1e-12, component by component."""
    obs, reward, term, trunc, info = env.step(acts)
    for b, r in enumerate(refs):
        r_obs, r_reward, r_term, r_trunc, r_comp = r.step(acts[b])
        np.testing.assert_allclose(obs[b], r_obs, rtol=0, atol=1e-12)
        assert reward[b] == pytest.approx(r_reward, rel=0, abs=1e-12)
        assert (term[b], trunc[b]) == (r_term, r_trunc)
        for k in COMPONENTS:
            assert info["reward_components"][k][b] == pytest.approx(r_comp[k], abs=1e-12)
        np.testing.assert_allclose(info["sensor"][b], r.sensor, rtol=0, atol=0)
        np.testing.assert_allclose(info["odor"][b], r.odor, rtol=0, atol=1e-12)
        assert env.found_step[b].tolist() == r.found_step
