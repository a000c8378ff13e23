"""ε-greedy multi-agent controller: one batched agent forward per step for K runs × E envs."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch

from mtsearch.algos.marl.agent import Params, RNNAgent


def epsilon_at(start: float, finish: float, anneal_time: int, t_env: np.ndarray) -> np.ndarray:
    """PyMARL's linear schedule: start → finish over anneal_time env steps, then flat."""
    frac = np.minimum(np.asarray(t_env, dtype=np.float64) / anneal_time, 1.0)
    return start + (finish - start) * frac


def epsilon_greedy(
    q: np.ndarray, epsilon: np.ndarray, rngs: Sequence[np.random.Generator]
) -> np.ndarray:
    """q [K, E, N, A]; run k explores with probability epsilon[k], drawing from rngs[k]."""
    greedy = q.argmax(-1)
    if not np.any(epsilon > 0):
        return greedy
    out = np.empty_like(greedy)
    n_actions = q.shape[-1]
    for k, g in enumerate(rngs):
        explore = g.random(greedy[k].shape) < epsilon[k]
        random = g.integers(0, n_actions, size=greedy[k].shape)
        out[k] = np.where(explore, random, greedy[k])
    return out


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
        h = torch.zeros(k, e * n, self.agent.hidden_dim, device=self.device)
        last = torch.full((k, e, n), -1, dtype=torch.int64, device=self.device)
        head_w = None
        if noise_dim:
            z = torch.as_tensor(ep["noise"], device=self.device)
            head_w = self.agent.head_weights(params, self.head_input(z, noise_dim))
            head_w = head_w.reshape(k, e * n, a_dim, self.agent.hidden_dim)
        obs = obs0
        for t in range(t_max):
            x = self.inputs(torch.as_tensor(obs, dtype=torch.float32, device=self.device), last)
            q, h = self.agent.step(params, x.reshape(k, e * n, -1), h, head_w)
            actions = epsilon_greedy(q.reshape(k, e, n, a_dim).cpu().numpy(), epsilon, rngs)
            ep["actions"][:, :, t] = actions
            ep["mask"][:, :, t] = live
            obs_list, term_list = [], []
            for j, env in enumerate(envs):
                o, r, term, trunc, _ = env.step(actions[:, j])
                obs_list.append(o)
                term_list.append(term)
                ep["reward"][:, j, t] = np.where(live[:, j], r, 0.0)
                total[:, j] += np.where(live[:, j], r, 0.0)
                done_now = np.asarray(term) | np.asarray(trunc)
                ep["terminated"][:, j, t] = live[:, j] & np.asarray(term)
                live[:, j] &= ~done_now
            obs = np.stack(obs_list, axis=1)
            ep["obs"][:, :, t + 1] = obs
            ep["state"][:, :, t + 1] = np.stack([env.state() for env in envs], axis=1)
            last = torch.as_tensor(actions, device=self.device)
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
