"""The readings study's score: how far a cell of Table 3's configuration lies from the paper's
ω₂ = 0.95 row (docs/readings_study.md)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.experiments.sensitivity import SCREEN_METRICS, _per_seed, _stat
from mtsearch.paper import load_paper


def paper_row():
    """Table 3's ω₂ = 0.95 row, the one every reading is scored against."""
    return load_paper().tables["table3"].row({"omega2": 0.95})


def score(succ, avg_tgt, n_targets: float):
    """D = max(|succ − paper| / 100, |avg_tgt − paper| / N_T), elementwise over arrays too."""
    row = paper_row().values
    return np.maximum(
        np.abs(succ - row["succ"]) / 100.0, np.abs(avg_tgt - row["avg_tgt"]) / n_targets
    )


def distance(record: Mapping[str, Any]) -> float | None:
    """The plan's score D of one cell record (paper protocol, mean over seeds); None without
    values."""
    means = []
    for metric in SCREEN_METRICS:
        values = _per_seed(_stat(record, metric))
        if not values:
            return None
        means.append(float(np.mean(values)))
    return float(score(*means, float(record["where"]["n_targets"])))


def mean(record: Mapping[str, Any], metric: str) -> float | None:
    """A record's pooled mean of `metric` (paper protocol); None if absent or not finite."""
    stat = _stat(record, metric)
    value = None if stat is None else stat.get("mean")
    return float(value) if value is not None and math.isfinite(value) else None


def score_row(record: Mapping[str, Any], metrics: Sequence[str]) -> dict[str, Any]:
    """One table row of a cell: its reading, D, whether a reference, and `metrics`' means."""
    return {
        "reading": record["where"]["reading"],
        "score": distance(record),
        "reference": record["reference"],
        **{m: mean(record, m) for m in metrics},
    }


DIGITS = {"succ": 1, "rate_tgt": 1, "avg_tgt": 2, "avg_rew": 0, "J_star": 2}


def fmt(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def fmt_metric(value: float | None, metric: str) -> str:
    return fmt(value, DIGITS.get(metric, 2))
