"""What a section's run produced: its cells' runs and statistics, and its claims' checks.

Their own module, so the figure code (plots.py) and the section driver (section.py) both read
them without importing each other.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mtsearch.experiments import bands
from mtsearch.experiments.grids import Cell
from mtsearch.paper import Paper, selector_matches
from mtsearch.runs import RunResult


@dataclass
class CellResult:
    cell: Cell
    runs: list[RunResult]
    stats: dict[str, dict[str, dict[str, Any]]]  # protocol -> metric -> summarize_runs entry

    def best_run(self) -> RunResult:
        """The run with the best final protocol: succ, then avg_tgt, then avg_rew."""

        def score(r: RunResult) -> tuple:
            m = r.metrics.get("final", {})
            return tuple(_num(m.get(k)) for k in ("succ", "avg_tgt", "avg_rew"))

        return max(self.runs, key=score)


@dataclass
class SectionResult:
    section: str
    profile: str
    results_dir: Path
    cells: list[CellResult]
    paper: Paper
    checks: list[bands.Check]
    figures: dict[str, Path] = field(default_factory=dict)
    train_s: float = 0.0
    not_run: list[str] = field(default_factory=list)  # ids of cells with runs not yet stored
    training: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # training_progress

    def cell(self, selector: dict[str, Any]) -> CellResult:
        hits = [c for c in self.cells if selector_matches(selector, c.cell.where)]
        if len(hits) != 1:
            raise KeyError(f"{len(hits)} cells of {self.section} match {selector}")
        return hits[0]

    def lookup(self, protocol: str = "paper") -> bands.Lookup:
        return bands.make_lookup({self.section: cell_records(self.cells)}, protocol)

    @property
    def out_dir(self) -> Path:
        return self.results_dir / self.section

    def markdown(self) -> str:
        """The section's tables and claims, as REPORT.md shows them."""
        from mtsearch.experiments.tables import section_markdown

        checks = [check_record(c) for c in self.checks]
        cells = cell_records(self.cells)
        return section_markdown(
            self.section, cells, checks, self.paper, self.not_run, self.training
        )


def _num(v: Any) -> float:
    return -math.inf if v is None or not math.isfinite(float(v)) else float(v)


def cell_records(cells: Sequence[CellResult]) -> list[dict[str, Any]]:
    return [
        {
            "id": c.cell.id,
            "where": c.cell.where,
            "seeds": list(c.cell.seeds),
            "runs": [s.name for s in c.cell.specs],
            "reference": c.cell.reference,
            **c.stats,
        }
        for c in cells
    ]


def check_record(c: bands.Check) -> dict[str, Any]:
    return {
        "id": c.id,
        "kind": c.kind,
        "verdict": c.verdict,
        "paper": c.paper,
        "ours": c.ours,
        "ci": c.ci,
        "detail": c.detail,
    }
