"""The two-step game of the QMIX paper (Rashid et al. 2018, §6.1, Fig. 4).

State 1: agent 1's action picks the next game (0 → 2A, 1 → 2B), reward 0. State 2A pays 7
whatever the agents do; 2B pays [[0, 1], [1, 8]]. The optimal return is 8; a value
factorisation that cannot represent 2B's payoff (VDN) prefers the safe 7.
"""

from __future__ import annotations

import numpy as np

from mtsearch.games.base import BatchedGame

PAYOFF_2A = np.full((2, 2), 7.0)
PAYOFF_2B = np.array([[0.0, 1.0], [1.0, 8.0]])


class TwoStepGame(BatchedGame):
    name = "two-step"
    n_agents = 2
    n_actions = 2
    max_steps = 2
    gamma = 0.99  # the QMIX paper's γ for this game
    optimum = 8.0
    observation_dim = 3  # one-hot of the state 1, 2A, 2B
    state_dim = 3

    def _transition(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        first = self._cell == 0
        payoff = np.where(self._cell == 1, PAYOFF_2A[a[:, 0], a[:, 1]], PAYOFF_2B[a[:, 0], a[:, 1]])
        reward = np.where(first, 0.0, payoff)
        next_cell = np.where(first, 1 + a[:, 0], self._cell)
        return reward, next_cell

    def state(self) -> np.ndarray:
        return np.eye(3)[self._cell]
