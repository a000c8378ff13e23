"""ε-greedy multi-agent controller: K runs × E envs play one episode, one numba call for
the agents' forward and choice per step (acting.act_step) beside the envs' step."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch
from numba import njit

from mtsearch.algos.marl.acting import act_step, acting_weights, exploration
from mtsearch.algos.marl.agent import Params, RNNAgent


def epsilon_at(start: float, finish: float, anneal_time: int, t_env: np.ndarray) -> np.ndarray:
    """PyMARL's linear schedule: start → finish over anneal_time env steps, then flat."""
    frac = np.minimum(np.asarray(t_env, dtype=np.float64) / anneal_time, 1.0)
    return start + (finish - start) * frac


def env_gamma(env) -> float:
    gamma = getattr(env, "gamma", None)
    return float(env.config.gamma if gamma is None else gamma)


class Controller:
    """Builds the agent inputs (obs, one-hot id, one-hot last action) and keeps the GRU state."""

    def __init__(
        self,
        agent: RNNAgent,
        n_runs: int,
        obs_dim: int,
        device: torch.device | str,
    ) -> None:
        self.agent = agent
        self.n_runs = n_runs
        self.obs_dim = obs_dim
        self.device = device
        self.ids = torch.eye(agent.n_agents, device=device)

    def inputs(self, obs: torch.Tensor, last_actions: torch.Tensor) -> torch.Tensor:
        """obs [..., N, D], last_actions [..., N] (−1 = none yet) → [..., N, D + N + A]."""
        onehot = torch.nn.functional.one_hot(last_actions.clamp(min=0), self.agent.n_actions)
        onehot = onehot.to(obs.dtype) * (last_actions >= 0)[..., None].to(obs.dtype)
        ids = self.ids.expand(*obs.shape[:-1], self.agent.n_agents)
        return torch.cat([obs, ids, onehot], dim=-1)

    def head_input(self, noise: torch.Tensor, noise_dim: int) -> torch.Tensor:
        """MAVEN hypernet input per agent: one-hot z ⊕ one-hot id, noise [...] → [..., N, ·]."""
        z = torch.nn.functional.one_hot(noise, noise_dim).to(torch.float32)
        n = self.agent.n_agents
        z = z[..., None, :].expand(*noise.shape, n, noise_dim)
        ids = self.ids.expand(*noise.shape, n, n)
        return torch.cat([z, ids], dim=-1)

    @torch.no_grad()
    def rollout(
        self,
        params: Params,
        envs: Sequence,
        epsilon: np.ndarray,
        rngs: Sequence[np.random.Generator],
        noise: np.ndarray | None = None,
        noise_dim: int = 0,
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Play one episode in each of the K × E envs (envs: E objects of K envs, run k at k).

        Each run explores with probability epsilon[k] from one block of draws of rngs[k] per
        episode (acting.exploration, [T_max, E, N]: uniforms, then random actions), whatever
        the episode's length. The agents act on the CPU whatever the device: parameters
        off the CPU are copied once per episode (acting.acting_weights).
        Returns the padded episodes [K, E, ...] for the buffer and per-episode records.
        """
        k, e = self.n_runs, len(envs)
        n, a_dim = self.agent.n_agents, self.agent.n_actions
        t_max = envs[0].max_steps
        start = time.perf_counter()
        obs0 = np.stack([env.reset() for env in envs], axis=1)
        s_dim = envs[0].state_dim
        ep = {
            "obs": np.zeros((k, e, t_max + 1, n, self.obs_dim), np.float32),
            "state": np.zeros((k, e, t_max + 1, s_dim), np.float32),
            "actions": np.zeros((k, e, t_max, n), np.int64),
            "reward": np.zeros((k, e, t_max), np.float32),
            "terminated": np.zeros((k, e, t_max), np.float32),
            "mask": np.zeros((k, e, t_max), np.float32),
            "noise": np.zeros((k, e), np.int64) if noise is None else noise,
        }
        ep["obs"][:, :, 0] = obs0
        ep["state"][:, :, 0] = np.stack([env.state() for env in envs], axis=1)
        total = np.zeros((k, e))
        live = np.ones((k, e), dtype=bool)
        head_w = None
        if noise_dim:
            z = torch.as_tensor(ep["noise"], device=self.device)
            head_w = self.agent.head_weights(params, self.head_input(z, noise_dim))
            head_w = head_w.reshape(k, e * n, a_dim, self.agent.hidden_dim)
        weights = acting_weights(self.agent, params, e * n, head_w)
        explore_u, explore_a = exploration(rngs, epsilon, (t_max, e, n), a_dim)
        epsilon = np.asarray(epsilon, dtype=np.float64)
        h = np.zeros((k, e * n, self.agent.hidden_dim), np.float32)
        q = np.empty((k, e * n, a_dim), np.float32)
        last = np.full((k, e, n), -1, dtype=np.int64)
        for t in range(t_max):
            if t:
                last = ep["actions"][:, :, t - 1]
            acts = ep["actions"][:, :, t]
            act_step(
                ep["obs"][:, :, t],
                last,
                h,
                *weights,
                epsilon,
                explore_u[:, t],
                explore_a[:, t],
                q,
                acts,
            )
            for j, env in enumerate(envs):
                o, r, term, trunc, _ = env.step(acts[:, j])
                record_step(
                    t,
                    j,
                    o,
                    r,
                    term,
                    trunc,
                    env.state(),
                    live,
                    total,
                    ep["obs"],
                    ep["state"],
                    ep["reward"],
                    ep["terminated"],
                    ep["mask"],
                )
            if not live.any():
                break
        wall_ms = (time.perf_counter() - start) * 1000.0 / (k * e)
        records = {
            "reward": total,
            "length": ep["mask"].sum(-1),
            "wall_ms": np.full((k, e), wall_ms),
        }
        if hasattr(envs[0], "optimum"):
            records["targets_found"] = (total >= envs[0].optimum - 1e-6).astype(np.int64)
        if hasattr(envs[0], "found"):
            records["targets_found"] = np.stack([env.found.sum(-1) for env in envs], axis=1)
            steps = np.stack([env.found_step for env in envs], axis=1).astype(np.float64)
            hit = steps >= 0
            with np.errstate(invalid="ignore"):
                # Mean discovery step of the found targets; NaN when none was found.
                records["discovery_step"] = np.where(hit, steps, 0.0).sum(-1) / hit.sum(-1)
        return ep, records


@njit(cache=True)
def record_step(
    t,
    j,
    obs,
    reward,
    term,
    trunc,
    state,
    live,
    total,
    ep_obs,
    ep_state,
    ep_reward,
    ep_term,
    ep_mask,
):
    """Env object j's step t into the padded episodes [K, E, ...]: mask = live before the
    step; reward (also summed into total) and terminated only while live; obs and state of
    t + 1 always (the final observation is the bootstrap's). live [K, E] is updated in place."""
    for k in range(live.shape[0]):
        if live[k, j]:
            ep_mask[k, j, t] = 1.0
            ep_reward[k, j, t] = reward[k]
            total[k, j] += reward[k]
            ep_term[k, j, t] = term[k]
            live[k, j] = not (term[k] or trunc[k])
        for i in range(obs.shape[1]):
            for c in range(obs.shape[2]):
                ep_obs[k, j, t + 1, i, c] = obs[k, i, c]
        for c in range(state.shape[1]):
            ep_state[k, j, t + 1, c] = state[k, c]
