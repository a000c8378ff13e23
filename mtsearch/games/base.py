"""Batched published games behind BatchedSearchEnv's interface (reset/step/state, no auto-reset)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

from mtsearch.validation import fail


class BatchedGame(ABC):
    """B copies of a small deterministic cooperative game; subclasses define the dynamics."""

    name = ""
    n_agents = 2
    n_actions = 2
    max_steps = 1
    gamma = 0.99
    observation_dim = 1
    state_dim = 1

    def __init__(self, num_envs: int, seed: int | Sequence[int] = 0, stream: int = 0) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer):
            fail(type(self).__name__, "num_envs", num_envs, "an integer in [1, 1000000]")
        if not 1 <= num_envs <= 1_000_000:
            fail(type(self).__name__, "num_envs", num_envs, "an integer in [1, 1000000]")
        if not isinstance(seed, int | np.integer) and len(seed) != num_envs:
            fail(type(self).__name__, "seed", seed, f"an integer or {num_envs} integers")
        # The games are deterministic: seeds are accepted for interface parity only.
        self.num_envs = int(num_envs)
        self._t = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=np.bool_)
        self._cell = np.zeros(self.num_envs, dtype=np.int64)

    @property
    def t(self) -> np.ndarray:
        return self._t.copy()

    @property
    def done(self) -> np.ndarray:
        return self._done.copy()

    def reset(self, mask: Any = None) -> np.ndarray:
        sel = np.ones(self.num_envs, dtype=np.bool_) if mask is None else np.asarray(mask, bool)
        self._t[sel] = 0
        self._done[sel] = False
        self._cell[sel] = 0
        return self.observe()

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        shape = (self.num_envs, self.n_agents)
        if a.shape != shape or not np.issubdtype(a.dtype, np.integer):
            fail(type(self).__name__, "actions", a.shape, f"an integer array of shape {shape}")
        if a.min() < 0 or a.max() >= self.n_actions:
            fail(type(self).__name__, "actions", a, f"integers in [0, {self.n_actions - 1}]")
        return a.astype(np.int64)

    def step(self, actions: Any):
        a = self._check_actions(actions)
        live = ~self._done
        reward, next_cell = self._transition(a)
        reward = np.where(live, reward, 0.0)
        self._cell = np.where(live, next_cell, self._cell)
        self._t = self._t + live
        terminated = live & (self._t >= self.max_steps)
        self._done = self._done | terminated
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        return self.observe(), reward, self._done.copy(), truncated, {}

    @abstractmethod
    def _transition(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(reward [B], next cell [B]) of the joint actions a [B, N] in the current cells."""

    @abstractmethod
    def state(self) -> np.ndarray:
        """Global state [B, state_dim]."""

    def observe(self) -> np.ndarray:
        """Every agent sees the full state (both games are fully observable)."""
        s = self.state()
        return np.repeat(s[:, None, :], self.n_agents, axis=1)
