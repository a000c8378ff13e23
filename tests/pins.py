"""Pinned results of one small population per trainer family, in two parts.

- The **episode outcomes** (every action, position, reward, target found, metric and
  checkpoint of the runs): the same on every x86-64 CPU, so one pin serves them all.
- The **exact bits** (weights and the learner's float diagnostics as well): the same for the
  same seed on one machine, and across machines whose libraries pick the same kernels
  (`mtsearch.numerics.cpu_family`); pinned for the families they were computed on.

`python -m tests.pins` prints both digests of every case as JSON, for the CPU this process
computes as; the suite runs it under emulated CPUs (tests/algos/test_cpu_emulation.py).
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np
import pytest

from mtsearch.algos import get_algorithm
from mtsearch.algos.reinforce import CURVE_KEYS, ReinforceTrainer
from mtsearch.algos.reinforce_config import ReinforceConfig
from mtsearch.config import EnvConfig
from mtsearch.numerics import cpu_family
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
    # The precision pinned, not "auto": the pins' keys and bits are those computed in bf16.
    "mappo": {
        "episodes": 16,
        "rollout_threads": 4,
        "checkpoints": 3,
        "final_episodes": 2,
        "matmul_precision": "bfloat16",
    },
    "random": {"checkpoints": 3, "final_episodes": 2},
    "sweep-cover": {"checkpoints": 2, "final_episodes": 2},
}
# Curves the learner computes from its networks: they carry the CPU's rounding.
NETWORK_CURVES = frozenset(
    {
        "entropy",
        "grad_norm",
        "policy_loss",
        "value_loss",
        "actor_grad_norm",
        "critic_grad_norm",
        "loss",
        "td_error_abs",
        "q_taken_mean",
        "target_mean",
    }
)
# Curves added after the exact pins were computed: the Q learners' statistics, pinned in
# tests/marl/test_marl_stats.py.
ADDED_CURVES = ("grad_norm", "td_error_abs", "q_taken_mean", "target_mean")
Q_LEARNERS = ("qmix", "qtran", "maven", "iql")
TIMINGS = ("wall_ms", "avg_time_ms")


def population(algo: str) -> list:
    specs = [
        RunSpec(algo, ENV, CASES[algo], 3),
        RunSpec(algo, ENV.replace(start="centralized"), CASES[algo], 4),
    ]
    return list(get_algorithm(algo).train(specs))


def digests(algo: str, results: list) -> dict[str, str]:
    """{"exact": every stored array and metric, "outcomes": all but weights and NETWORK_CURVES},
    timings aside in both."""
    exact, outcomes = hashlib.sha256(), hashlib.sha256()
    for result in results:
        for h in (exact, outcomes):
            h.update(result.spec.key.encode())
        for group in GROUPS:
            values = getattr(result, group)
            for key in sorted(values):
                if key in TIMINGS or (
                    group == "curves" and algo in Q_LEARNERS and key in ADDED_CURVES
                ):
                    continue
                parts = (key.encode(), np.ascontiguousarray(values[key]).tobytes())
                exact.update(b"".join(parts))
                if group != "weights" and not (group == "curves" and key in NETWORK_CURVES):
                    outcomes.update(b"".join(parts))
        metrics = {
            p: {k: v for k, v in m.items() if k not in TIMINGS} for p, m in result.metrics.items()
        }
        encoded = json.dumps(metrics, sort_keys=True, default=float).encode()
        for h in (exact, outcomes):
            h.update(encoded)
    return {"exact": exact.hexdigest(), "outcomes": outcomes.hexdigest()}


READINGS_ENV = EnvConfig(max_steps=60)
READINGS_CASE = "readings-default"


def reinforce_population(seeds=(3, 4), omega2s=(0.95, 0.8), **readings) -> ReinforceTrainer:
    """The readings tests' population: 40 episodes of Table 3's task cut to 60 steps."""
    cfgs = [
        ReinforceConfig(episodes=40, checkpoints=5, final_episodes=3, omega2=w, **readings)
        for w in omega2s
    ]
    tr = ReinforceTrainer([READINGS_ENV] * len(cfgs), cfgs, list(seeds))
    tr.train()
    return tr


def trainer_digests(tr: ReinforceTrainer) -> dict[str, str]:
    """`digests` of a ReinforceTrainer's episode curves, checkpoints and parameters."""
    outcomes = hashlib.sha256()
    for key in CURVE_KEYS:
        if key not in TIMINGS:
            outcomes.update(np.ascontiguousarray(tr.curves[key]).tobytes())
    for key in sorted(tr.ckpt):
        if key not in TIMINGS:
            outcomes.update(np.ascontiguousarray(np.stack(tr.ckpt[key], 1)).tobytes())
    exact = outcomes.copy()
    for name in sorted(tr.stack.params):
        exact.update(tr.stack.params[name].detach().numpy().tobytes())
    return {"exact": exact.hexdigest(), "outcomes": outcomes.hexdigest()}


def check_exact(pins: dict[str, str], digest: str) -> None:
    """The exact bits against the pin of this CPU family; a skip that says so where none is."""
    family = cpu_family()
    if family not in pins:
        pytest.skip(
            f"no exact pin for CPU family {family!r} (pinned: {', '.join(sorted(pins))}); "
            "the outcome pin and the train-twice check cover this machine"
        )
    assert digest == pins[family], f"exact bits changed on {family}"


def main() -> int:
    out = {"cpu_family": cpu_family()}
    for name in sys.argv[1:] or [*sorted(CASES), READINGS_CASE]:
        if name == READINGS_CASE:
            out[name] = trainer_digests(reinforce_population())
        else:
            out[name] = digests(name, population(name))
    json.dump(out, sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
