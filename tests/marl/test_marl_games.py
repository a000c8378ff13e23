"""The baselines on published games, each over 5 seeds trained as one population.

Expected outcomes (derived by hand under uniform exploration, ε = 1 throughout):
- two-step (QMIX paper): 2B's payoff [[0, 1], [1, 8]] is monotonic, so QMIX can represent it
  and prefers 2B (return 8). VDN's best additive fit of 2B values (1, 1) at 4.5 + 4.5 − 2.25
  = 6.75 < 7, so VDN takes 2A (return 7). IQL's agent 1 values 2B at E_{a2}[payoff] = 4.5 < 7:
  also 7.
- matrix game (QTRAN paper): the additive fit of [[8, −12, −12], [−12, 0, 0], [−12, 0, 0]]
  has row means −5.33, −4, −4, so VDN never picks action 0; QMIX's monotonic fit does no
  better; QTRAN's joint Q with L_opt / L_nopt recovers the optimum 8.
"""

from __future__ import annotations

import numpy as np
import pytest

from mtsearch.algos.registry import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec

SEEDS = range(5)


def greedy_returns(algo: str, game: str, episodes: int, **extra) -> np.ndarray:
    cfg = dict(
        game=game,
        episodes=episodes,
        epsilon_finish=1.0,  # uniform exploration all along
        buffer_size=500,
        envs_per_run=8,
        checkpoints=2,
        final_episodes=1,
        **extra,
    )
    specs = [RunSpec(algo, EnvConfig(), cfg, seed=s) for s in SEEDS]
    results = list(get_algorithm(algo).train(specs))
    return np.array([r.final_episodes["reward"][0] for r in results])


def test_qmix_reaches_the_optimum_of_the_two_step_game():
    returns = greedy_returns("qmix", "two-step", 800)
    assert (returns == 8.0).sum() >= 4, returns  # observed 5/5


def test_vdn_settles_at_seven_on_the_two_step_game():
    returns = greedy_returns("vdn", "two-step", 800)
    assert (returns == 7.0).sum() >= 4, returns  # observed 5/5


def test_iql_settles_at_seven_on_the_two_step_game():
    returns = greedy_returns("iql", "two-step", 800)
    assert (returns == 7.0).sum() >= 4, returns  # observed 5/5


def test_maven_learns_the_two_step_game():
    returns = greedy_returns("maven", "two-step", 1000)
    assert (returns == 8.0).sum() >= 4, returns  # observed 5/5


def test_qtran_finds_the_optimum_of_the_matrix_game():
    returns = greedy_returns("qtran", "matrix-qtran", 1600)
    assert (returns == 8.0).sum() >= 4, returns  # observed 5/5


@pytest.mark.parametrize("algo", ["vdn", "qmix"])
def test_vdn_and_qmix_miss_the_optimum_of_the_matrix_game(algo):
    returns = greedy_returns(algo, "matrix-qtran", 600)
    assert (returns < 8.0).sum() >= 4, returns  # observed 5/5 at 0
