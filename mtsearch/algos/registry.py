"""Algorithm name → implementation, resolved lazily so importing the registry stays cheap."""

from __future__ import annotations

import importlib
from typing import Any

from mtsearch.validation import fail

ALGORITHMS: dict[str, str] = {
    "reinforce-ap": "mtsearch.algos.reinforce:REINFORCE_AP",
    "reinforce": "mtsearch.algos.reinforce:REINFORCE",
    "iql": "mtsearch.algos.marl.iql:ALGORITHM",
    "vdn": "mtsearch.algos.marl.vdn:ALGORITHM",
    "qmix": "mtsearch.algos.marl.qmix:ALGORITHM",
    "qtran": "mtsearch.algos.marl.qtran:ALGORITHM",
    "maven": "mtsearch.algos.marl.maven:ALGORITHM",
    "random": "mtsearch.algos.heuristics:RANDOM",
    "sweep": "mtsearch.algos.heuristics:SWEEP",
}


def get_algorithm(name: str) -> Any:
    """The algorithm object registered under `name` (see docs/architecture.md)."""
    if not isinstance(name, str) or name not in ALGORITHMS:
        fail("algorithm", "name", name, "one of " + ", ".join(repr(n) for n in ALGORITHMS))
    module, _, attr = ALGORITHMS[name].partition(":")
    return getattr(importlib.import_module(module), attr)
