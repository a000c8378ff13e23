"""HeuristicConfig: the protocol sizes of the heuristic references, importable without them,
so the run store decodes a run's config cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from mtsearch.config_mixin import ConfigMixin
from mtsearch.validation import check_int


@dataclass(frozen=True)
class HeuristicConfig(ConfigMixin):
    checkpoints: int = 51  # paper protocol episodes (one per checkpoint stream)
    final_episodes: int = 500  # final protocol episodes

    def __post_init__(self) -> None:
        o = type(self).__name__
        check_int(o, "checkpoints", self.checkpoints, 1, 100_000)
        check_int(o, "final_episodes", self.final_episodes, 1)
