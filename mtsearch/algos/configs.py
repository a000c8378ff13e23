"""Algorithm name → its config dataclass, without importing any trainer.

The run store decodes a run's `algo_config` through this table (`RunSpec` fills defaults and
validates), so it sits below the store: the config modules import no trainer, no torch. The
algorithm objects of `registry.py` read their `config_cls` from here too.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from mtsearch.validation import fail

# Same names, in the same order, as registry.ALGORITHMS.
CONFIGS: dict[str, str] = {
    "reinforce-ap": "mtsearch.algos.reinforce_config:ReinforceConfig",
    "reinforce": "mtsearch.algos.reinforce_config:PlainReinforceConfig",
    "iql": "mtsearch.algos.marl.config:QConfig",
    "vdn": "mtsearch.algos.marl.config:QConfig",
    "qmix": "mtsearch.algos.marl.config:QMixConfig",
    "qtran": "mtsearch.algos.marl.config:QTranConfig",
    "maven": "mtsearch.algos.marl.config:MavenConfig",
    "mappo": "mtsearch.algos.mappo_config:MappoConfig",
    "random": "mtsearch.algos.heuristics_config:HeuristicConfig",
    "sweep": "mtsearch.algos.heuristics_config:HeuristicConfig",
    "sweep-cover": "mtsearch.algos.heuristics_config:HeuristicConfig",
    "sweep-cycle": "mtsearch.algos.heuristics_config:HeuristicConfig",
}


def config_class(name: str) -> type:
    """The config dataclass of the algorithm registered under `name`."""
    return resolve(CONFIGS, name)


def resolve(table: Mapping[str, str], name: str) -> Any:
    """The object `table[name]` names ("module:attribute"), imported on first use; an unknown
    name fails listing the table's names."""
    if not isinstance(name, str) or name not in table:
        fail("algorithm", "name", name, "one of " + ", ".join(repr(n) for n in table))
    module, _, attr = table[name].partition(":")
    return getattr(importlib.import_module(module), attr)
