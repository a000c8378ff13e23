"""The readings study's score: how far a cell of Table 3's configuration lies from the paper's
ω₂ = 0.95 row (docs/readings_study.md)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mtsearch.experiments.sensitivity import SCREEN_METRICS, _per_seed, _stat
from mtsearch.paper import load_paper


def paper_row():
    """Table 3's ω₂ = 0.95 row, the one every reading is scored against."""
    return load_paper().tables["table3"].row({"omega2": 0.95})


def distance(record: Mapping[str, Any]) -> float | None:
    """The plan's score D = max(|succ − paper| / 100, |avg_tgt − paper| / N_T) of one cell
    record (paper protocol, mean over seeds); None without values."""
    row = paper_row()
    n_targets = float(record["where"]["n_targets"])
    scale = {"succ": 100.0, "avg_tgt": n_targets}
    parts = []
    for metric in SCREEN_METRICS:
        values = _per_seed(_stat(record, metric))
        if not values:
            return None
        parts.append(abs(float(np.mean(values)) - row.values[metric]) / scale[metric])
    return max(parts)
