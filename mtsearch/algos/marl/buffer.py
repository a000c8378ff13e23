"""Episode replay buffer: preallocated tensors on the learner's device, one ring per run."""

from __future__ import annotations

import numpy as np
import torch

from mtsearch.algos.marl.mixers import Batch


class EpisodeBuffer:
    """K rings of `capacity` episodes, padded to max_steps; runs insert and sample in lockstep.

    obs/state keep max_steps + 1 slots so the last step of a time-limit ending can bootstrap.
    """

    def __init__(
        self,
        n_runs: int,
        capacity: int,
        max_steps: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        k, c, t = n_runs, capacity, max_steps
        f32 = dict(dtype=torch.float32, device=device)
        self.obs = torch.zeros(k, c, t + 1, n_agents, obs_dim, **f32)
        self.state = torch.zeros(k, c, t + 1, state_dim, **f32)
        self.actions = torch.zeros(k, c, t, n_agents, dtype=torch.int64, device=device)
        self.reward = torch.zeros(k, c, t, **f32)
        self.terminated = torch.zeros(k, c, t, **f32)
        self.mask = torch.zeros(k, c, t, **f32)
        self.noise = torch.zeros(k, c, dtype=torch.int64, device=device)
        self.lengths = np.zeros(c, dtype=np.int64)  # longest episode of slot c over the runs
        self.n_runs, self.capacity, self.device = k, c, device
        self.size = 0
        self._next = 0

    def insert(self, episodes: dict[str, np.ndarray]) -> None:
        """Store E episodes per run: arrays [K, E, ...] (obs [K, E, T+1, N, D], noise [K, E])."""
        e = episodes["reward"].shape[1]
        slots = (self._next + np.arange(e)) % self.capacity
        idx = torch.as_tensor(slots, device=self.device)
        for name in ("obs", "state", "actions", "reward", "terminated", "mask", "noise"):
            dst = getattr(self, name)
            dst[:, idx] = torch.as_tensor(episodes[name], device=self.device).to(dst.dtype)
        self.lengths[slots] = episodes["mask"].sum(-1).max(0).astype(np.int64)
        self._next = int((self._next + e) % self.capacity)
        self.size = min(self.size + e, self.capacity)

    def can_sample(self, batch_size: int) -> bool:
        return self.size >= batch_size

    def sample(self, rngs: list[np.random.Generator], batch_size: int) -> Batch:
        """Each run draws its own batch (no replacement); time is cut to the longest episode."""
        picks = np.stack([g.choice(self.size, batch_size, replace=False) for g in rngs])
        t = max(int(self.lengths[picks].max()), 1)
        idx = torch.as_tensor(picks, device=self.device)
        run = torch.arange(self.n_runs, device=self.device)[:, None]
        return Batch(
            obs=self.obs[run, idx, : t + 1],
            state=self.state[run, idx, : t + 1],
            actions=self.actions[run, idx, :t],
            reward=self.reward[run, idx, :t],
            terminated=self.terminated[run, idx, :t],
            mask=self.mask[run, idx, :t],
            noise=self.noise[run, idx],
        )
