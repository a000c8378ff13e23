"""Algorithm name → implementation, resolved lazily so importing the registry stays cheap."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from mtsearch.algos.configs import resolve
from mtsearch.validation import fail

# Each name's config class is in configs.CONFIGS, under the same name.
ALGORITHMS: dict[str, str] = {
    "reinforce-ap": "mtsearch.algos.reinforce:REINFORCE_AP",
    "reinforce": "mtsearch.algos.reinforce:REINFORCE",
    "iql": "mtsearch.algos.marl.iql:ALGORITHM",
    "vdn": "mtsearch.algos.marl.vdn:ALGORITHM",
    "qmix": "mtsearch.algos.marl.qmix:ALGORITHM",
    "qtran": "mtsearch.algos.marl.qtran:ALGORITHM",
    "maven": "mtsearch.algos.marl.maven:ALGORITHM",
    "mappo": "mtsearch.algos.mappo:ALGORITHM",
    "random": "mtsearch.algos.heuristics:RANDOM",
    "sweep": "mtsearch.algos.heuristics:SWEEP",
    "sweep-cover": "mtsearch.algos.heuristics:SWEEP_COVER",
    "sweep-cycle": "mtsearch.algos.heuristics:SWEEP_CYCLE",
}


def get_algorithm(name: str) -> Any:
    """The algorithm object registered under `name` (see docs/architecture.md)."""
    return resolve(ALGORITHMS, name)


def population_specs(algorithm: Any, specs: Iterable[Any]) -> list[Any]:
    """`specs` as a list, checked to be one non-empty population of `algorithm` (its train())."""
    specs = list(specs)
    if not specs:
        fail(algorithm.name, "specs", specs, "a non-empty list of RunSpec")
    for s in specs:
        if s.algo != algorithm.name:
            fail(algorithm.name, "spec.algo", s.algo, repr(algorithm.name))
    if len({algorithm.population_key(s) for s in specs}) != 1:
        fail(algorithm.name, "specs", [s.name for s in specs], "runs with one population_key")
    return specs
