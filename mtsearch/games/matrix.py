"""The one-step 3×3 matrix game of the QTRAN paper (Son et al. 2019, Table 1a).

Payoff [[8, −12, −12], [−12, 0, 0], [−12, 0, 0]]: the optimum (0, 0) pays 8, but under
uniform exploration an additive (VDN) or monotonic (QMIX) factorisation prefers actions 1/2.
"""

from __future__ import annotations

import numpy as np

from mtsearch.games.base import BatchedGame

PAYOFF = np.array([[8.0, -12.0, -12.0], [-12.0, 0.0, 0.0], [-12.0, 0.0, 0.0]])


class MatrixGame(BatchedGame):
    name = "matrix-qtran"
    n_agents = 2
    n_actions = 3
    max_steps = 1
    gamma = 0.99  # irrelevant: every episode is one terminal step
    optimum = 8.0
    observation_dim = 1
    state_dim = 1

    def _transition(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return PAYOFF[a[:, 0], a[:, 1]], self._cell

    def state(self) -> np.ndarray:
        return np.ones((self.num_envs, 1))
