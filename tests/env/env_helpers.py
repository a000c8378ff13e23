"""Shared set-up for the environment tests: one env placed exactly with set_state."""

import numpy as np

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv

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
