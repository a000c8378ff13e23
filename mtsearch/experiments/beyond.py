"""SPEC §7's study: each algorithm of Table 5's configuration when targets move and obstacles
stand in the way (the future work of the paper's §6).

Conditions × rows, in Table 5's configuration (distributed start, 3 agents × 15 targets). The
static, obstacle-free condition is the stored Table 5 runs themselves (their first seeds), so
it is never retrained; every other condition is those runs' configs with SPEC §7's fields set,
trained by this code (Q numerics 2, MAPPO's precision from the CPU). Outputs:
<results_dir>/beyond/metrics.json and figures/.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mtsearch.experiments import joint_readings
from mtsearch.experiments.executor import Trainer, run_specs, train_population
from mtsearch.experiments.grids import (
    BEYOND,
    REINFORCE,
    Cell,
    Profile,
    find_cell,
    get_profile,
    of_algos,
    section_cells,
    unique_specs,
)
from mtsearch.experiments.section_types import CellResult, cell_records
from mtsearch.runs import RunSpec, RunStore
from mtsearch.validation import check_int
from mtsearch.version import code_version

SECTION = BEYOND
TABLE5 = {"start": "distributed", "n_agents": 3, "n_targets": 15}
SEEDS = {"paper": 3, "quick": 2}  # runs per cell (SPEC §7: 3 seeds per learner cell)
STATIC = "static"


@dataclass(frozen=True)
class Condition:
    """One task of SPEC §7's grid: EnvConfig overrides, speeds as multiples of V_R."""

    name: str
    what: str
    env: dict[str, Any] = field(default_factory=dict)
    walk_speed: float | None = None  # v_max / V_R of the random walk (0: static), figure axis

    def env_config(self, base):
        """`base` with this condition's fields; the walk's v_max scales with base's V_R."""
        over = dict(self.env)
        if over.get("target_motion") == "random_walk":
            over["target_max_speed"] = self.walk_speed * base.speed
        return dataclasses.replace(base, **over)


WALK_SPEEDS = (0.05, 0.1, 0.2)
CONDITIONS = (
    Condition(STATIC, "the paper's task: static targets, no obstacles", walk_speed=0.0),
    *(
        Condition(
            f"walk-{v:g}",
            f"random walk, v_max = {v:g}·V_R",
            {"target_motion": "random_walk"},
            walk_speed=v,
        )
        for v in WALK_SPEEDS
    ),
    Condition("drift", "drift with a current of 0.1·V_R heading east", {"target_motion": "drift"}),
    Condition(
        "evasive", "random walk, fleeing at 0.5·V_R within R_e = 25", {"target_motion": "evasive"}
    ),
    Condition("obstacles-4", "static targets, N_O = 4 obstacles", {"n_obstacles": 4}),
    Condition("obstacles-8", "static targets, N_O = 8 obstacles", {"n_obstacles": 8}),
)
CONDITION_NAMES = tuple(c.name for c in CONDITIONS)
MOVING = tuple(c.name for c in CONDITIONS if c.env.get("target_motion"))
OBSTACLES = tuple(c.name for c in CONDITIONS if c.env.get("n_obstacles"))
WALK = tuple(c.name for c in CONDITIONS if c.walk_speed is not None)  # static first

# The readings study's confirmed cell (results/readings/metrics.json, joint "selected"),
# by its factor levels; its runs are the confirmation's, on the fresh seeds.
SELECTED_LEVELS = {"S1": "argmax", "S2": "greedy", "S5": "centred", "S6": "reflect"}
SELECTED_READING = joint_readings.factorial_reading(SELECTED_LEVELS)


@dataclass(frozen=True)
class Row:
    """One algorithm of the study (an algorithm under one reading is its own row)."""

    name: str
    algo: str
    learner: bool
    what: str


CEILING, CYCLE = "sweep-cover", "sweep-cycle"
SELECTED_ROW = f"{REINFORCE}/{SELECTED_READING.name}"
ROWS = (
    Row("random", "random", False, "uniform random yaw actions"),
    Row(CEILING, CEILING, False, "one covering sweep of the area: the static task's ceiling"),
    Row(CYCLE, CYCLE, False, "the covering sweep repeated until T_max"),
    Row("mappo", "mappo", True, "MAPPO, SPEC §4's defaults"),
    Row(REINFORCE, REINFORCE, True, "improved REINFORCE under SPEC's reading"),
    Row(
        SELECTED_ROW,
        REINFORCE,
        True,
        f"improved REINFORCE under the readings study's confirmed cell ({SELECTED_READING.flips})",
    ),
    Row("qmix", "qmix", True, "QMIX, SPEC §4's defaults"),
)
ROW_NAMES = tuple(r.name for r in ROWS)
# Stated wherever the study's numbers are shown: its static row is another code's runs.
QMIX_NOTE = (
    "QMIX's static row is Table 5's stored runs (Q numerics 1, the code they were trained with, "
    "so nothing is retrained) and MAPPO's its bfloat16 runs; their other conditions are new runs "
    "of this code (numerics 2, which computes the same update in another order and is the only "
    "one that still trains; MAPPO's precision from the CPU)."
)
LEARNERS = tuple(r.name for r in ROWS if r.learner)


def n_seeds(profile: Profile, seeds: int | None = None) -> int:
    if seeds is not None:
        check_int(SECTION, "seeds", seeds, 1, 1000)
        return seeds
    return SEEDS[profile.name]


def static_specs(profile: Profile, row: Row, seeds: int | None = None) -> tuple[RunSpec, ...]:
    """The row's runs of the paper's task: Table 5's stored cell where it has one, the readings
    study's confirmation runs for the selected reading, and sweep-cover's configs for the cycle."""
    n = n_seeds(profile, seeds)
    if row.name == SELECTED_ROW:
        return joint_readings.cell(profile, joint_readings.fresh(SELECTED_READING), "full", n).specs
    algo = CEILING if row.algo == CYCLE else row.algo
    table5 = find_cell(section_cells("5.4", profile, n), {**TABLE5, "algo": algo})
    return tuple(dataclasses.replace(s, algo=row.algo) for s in table5.specs)


def condition_specs(
    profile: Profile, row: Row, condition: Condition, seeds: int | None = None
) -> tuple[RunSpec, ...]:
    """The row's runs of one condition: its static runs with the condition's env fields and,
    being new runs, this code's defaults for the fields the profile holds at stored values."""
    base = static_specs(profile, row, seeds)
    if condition.name == STATIC:
        return base
    out = []
    for s in base:
        algo_config = {k: v for k, v in s.algo_config.items() if k not in profile.stored_as}
        out.append(RunSpec(s.algo, condition.env_config(s.env), algo_config, s.seed))
    return tuple(out)


def beyond_cells(profile: Profile, seeds: int | None = None) -> list[Cell]:
    """Every (condition, row) cell, conditions in SPEC §7's order, rows in ROWS order."""
    return [
        Cell(
            SECTION,
            {**TABLE5, "condition": c.name, "row": r.name, "algo": r.algo},
            condition_specs(profile, r, c, seeds),
            reference=not r.learner,
        )
        for c in CONDITIONS
        for r in ROWS
    ]


def planned_specs(profile: Profile, seeds: int | None = None) -> list[RunSpec]:
    return unique_specs(s for c in beyond_cells(profile, seeds) for s in c.specs)


def train_beyond(
    profile: Profile,
    store: RunStore,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    seeds: int | None = None,
    trainer: Trainer = train_population,
    algos: Sequence[str] | None = None,
) -> list[RunSpec]:
    """Train the study's missing runs (of `algos` only, if given), one call per number of
    obstacles; returns those trained.

    The algorithms' population keys leave N_O out, but one batched env needs a single N_O
    (its observation size), so runs that differ in it must never share a population."""
    specs = of_algos(planned_specs(profile, seeds), algos)
    trained = []
    for n_o in sorted({s.env.n_obstacles for s in specs}):
        group = [s for s in specs if s.env.n_obstacles == n_o]
        trained += run_specs(group, store, workers, scheduler, device, progress, trainer)
    return trained


# --- the section's outputs -------------------------------------------------------------


@dataclass
class BeyondResult:
    """What the study wrote: its metrics.json data and its cells' runs."""

    profile: str
    results_dir: Path
    data: dict[str, Any]
    cells: list[CellResult]
    train_s: float = 0.0

    @property
    def out_dir(self) -> Path:
        return self.results_dir / SECTION

    def markdown(self) -> str:
        from mtsearch.experiments.beyond_report import beyond_markdown

        return beyond_markdown(self.data)


def stored_cells(profile: Profile, store: RunStore, seeds: int | None = None):
    """(cells whose runs are all stored, with their statistics; ids of the others)."""
    from mtsearch.experiments.section import summarize_cell

    done, not_run = [], []
    for c in beyond_cells(profile, seeds):
        if all(store.has(s) for s in c.specs):
            runs = [store.load(s) for s in c.specs]
            done.append(CellResult(c, runs, summarize_cell(runs)))
        else:
            not_run.append(c.id)
    return done, not_run


def build_data(
    profile: Profile, cells: Sequence[CellResult], not_run: Sequence[str], seeds: int | None
) -> dict[str, Any]:
    return {
        "section": SECTION,
        "profile": profile.name,
        "code_version": code_version(),
        "budget": {
            "episodes": profile.episodes,
            "max_steps": profile.max_steps,
            "seeds": n_seeds(profile, seeds),
        },
        "conditions": [dataclasses.asdict(c) for c in CONDITIONS],
        "rows": [dataclasses.asdict(r) for r in ROWS],
        "cells": cell_records(cells),
        "not_run": list(not_run),
        "figures": {},
    }


def run_beyond(
    profile: str = "quick",
    results_dir: str | Path | None = None,
    seeds: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    trainer: Trainer = train_population,
    figures: bool = True,
    algos: Sequence[str] | None = None,
) -> BeyondResult:
    """Train what the store lacks, then write beyond/metrics.json and its figures.

    With `algos`, only those algorithms' runs are trained; a cell whose runs are not all
    stored is left out (listed in `not_run`), and so are the findings that need it."""
    from mtsearch.experiments.section import default_results_dir, write_json

    prof = get_profile(profile)
    results_dir = Path(results_dir) if results_dir is not None else default_results_dir(profile)
    store = RunStore(results_dir / "runs")
    start = time.perf_counter()
    train_beyond(prof, store, workers, scheduler, device, progress, seeds, trainer, algos)
    train_s = time.perf_counter() - start
    cells, not_run = stored_cells(prof, store, seeds)
    res = BeyondResult(
        profile, results_dir, build_data(prof, cells, not_run, seeds), cells, train_s
    )
    if figures:
        from mtsearch.experiments.beyond_plots import beyond_figures

        figs = beyond_figures(cells, res.out_dir / "figures")
        res.data["figures"] = {k: str(p.relative_to(res.out_dir)) for k, p in figs.items()}
    write_json(res.out_dir / "metrics.json", res.data)
    return res


def load_beyond(results_dir: str | Path, profile: str) -> dict[str, Any] | None:
    """beyond/metrics.json under `results_dir`, None if absent or of another profile."""
    path = Path(results_dir) / SECTION / "metrics.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    return data if data.get("profile") == profile else None


def records_by(data: Mapping[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """(condition, row) -> the cell's record in metrics.json."""
    return {(c["where"]["condition"], c["where"]["row"]): c for c in data.get("cells", [])}
