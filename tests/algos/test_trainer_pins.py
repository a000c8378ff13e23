"""Pinned results of one small population per trainer family.

Each hash covers every stored array and metric of the population's RunResults (timings
aside) and was computed by the code before the trainers shared one base class: a change of
one means that family's numbers changed. Curves added after the pins (the Q learners'
statistics, pinned in tests/marl/test_marl_stats.py) are left out.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from mtsearch.algos import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec
from tests.resume_checks import GROUPS

ENV = EnvConfig(n_agents=2, n_targets=3, max_steps=20)
Q_BUDGET = dict(
    episodes=12,
    buffer_size=6,
    batch_size=3,
    checkpoints=3,
    final_episodes=2,
    target_update_interval=5,
    epsilon_anneal_time=100,
)
CASES = {
    "qmix": Q_BUDGET,
    "qtran": Q_BUDGET,
    "maven": {**Q_BUDGET, "envs_per_run": 2},
    "iql": {**Q_BUDGET, "game": "two-step"},
    "reinforce-ap": {"episodes": 12, "checkpoints": 3, "final_episodes": 2, "lr": 3e-3},
    "mappo": {"episodes": 16, "rollout_threads": 4, "checkpoints": 3, "final_episodes": 2},
    "random": {"checkpoints": 3, "final_episodes": 2},
    "sweep-cover": {"checkpoints": 2, "final_episodes": 2},
}
PINNED = {
    "iql": "450ede3a069bdbc3f68564967f2af54de90d3518a8f0424e881da421d212358a",
    "mappo": "99b31d2a723a0d018c06c015eee44e80a6fac802ad727b08f56e6db8936134aa",
    "maven": "f5aa56bd24ca2615ad15810ba94608d48098719a54bf02d734a817bab3cdefa4",
    "qmix": "fdc7e8e55a7627df8e2d941c0ad9a6f486658e20fb5b756051056efb2198f534",
    "qtran": "fc9e13cb9fef9302b0e2755c36e1ba0e3f6ad14ce606060d0473da1958c001d8",
    "random": "d1189d64c3d462c2d02f63b6d761e524c7dfd1071219eacf69a3ce758e5ef0b2",
    "reinforce-ap": "cf25978dff302833cd6cd62cf8cdee2700e04f612d9b8f2c05f7c6f990b444ad",
    "sweep-cover": "578ac586e378a9f85b654f0d64959b9c64cfabbf870b172937d60e2ef0d4a3f0",
}


ADDED_CURVES = ("grad_norm", "td_error_abs", "q_taken_mean", "target_mean")


def population_hash(algo: str) -> str:
    specs = [
        RunSpec(algo, ENV, CASES[algo], 3),
        RunSpec(algo, ENV.replace(start="centralized"), CASES[algo], 4),
    ]
    digest = hashlib.sha256()
    for result in get_algorithm(algo).train(specs):
        digest.update(result.spec.key.encode())
        for group in GROUPS:
            values = getattr(result, group)
            for key in sorted(values):
                if key != "wall_ms" and not (group == "curves" and _added(algo, key)):
                    digest.update(key.encode())
                    digest.update(np.ascontiguousarray(values[key]).tobytes())
        metrics = {
            p: {k: v for k, v in m.items() if k != "avg_time_ms"} for p, m in result.metrics.items()
        }
        digest.update(json.dumps(metrics, sort_keys=True, default=float).encode())
    return digest.hexdigest()


def _added(algo: str, key: str) -> bool:
    return key in ADDED_CURVES and algo in ("qmix", "qtran", "maven", "iql")


def test_every_case_is_pinned():
    assert sorted(PINNED) == sorted(CASES)


@pytest.mark.parametrize("algo", sorted(CASES))
def test_pinned_population(algo):
    assert population_hash(algo) == PINNED[algo]
