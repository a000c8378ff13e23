"""Sensitivity of Table 3 to the readings of SPEC §1-3 (issue 6), in two stages.

(a) Screening: the Table 3 configuration (distributed, 3 x 15, ω₂ = 0.95) under the default
reading and under each alternative of `READINGS`, at a small budget; each alternative is scored
by its paper-protocol shift of succ and avg_tgt against the default, with a bootstrap CI of the
difference. (b) The two alternatives that shift most are rerun at the profile's full budget
beside the default (which is then the Table 3 run itself), and their shifts are reported.

The selection reads stage (a) from the run store, so it is the same on every machine and
after every restart. Outputs: <results_dir>/sensitivity/metrics.json.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mtsearch.algos.registry import get_algorithm
from mtsearch.experiments import bands
from mtsearch.experiments.executor import Trainer, run_specs, train_population
from mtsearch.experiments.grids import (
    REINFORCE,
    SENSITIVITY,
    Cell,
    Profile,
    find_cell,
    get_profile,
    section_cells,
    unique_specs,
)
from mtsearch.metrics import summarize_runs
from mtsearch.paper import load_paper
from mtsearch.runs import RunSpec, RunStore
from mtsearch.validation import check_int
from mtsearch.version import code_version

SECTION = SENSITIVITY
TABLE3 = {"algo": REINFORCE, "start": "distributed", "n_agents": 3, "n_targets": 15, "omega2": 0.95}
DEFAULT = "default"
SCREEN_METRICS = ("succ", "avg_tgt")
FULL_METRICS = ("succ", "avg_tgt", "rate_tgt", "J_star", "avg_time_steps")
N_SELECTED = 2
STAGES = ("screen", "full")


@dataclass(frozen=True)
class Reading:
    """One alternative reading of the SPEC: config-field overrides of the Table 3 runs; with
    `reference` set, the overrides apply to that heuristic's Table 5 runs instead."""

    name: str
    flips: str  # which SPEC reading it replaces, in one line
    env: dict[str, Any] = field(default_factory=dict)  # EnvConfig overrides
    algo: dict[str, Any] = field(default_factory=dict)  # ReinforceConfig overrides
    reference: str | None = None  # a heuristic of Table 5 ("random"), scored beside, not ranked
    seed_offset: int = 0  # other seeds than the cell's own (then scored beside, not ranked)


READINGS = (
    Reading(
        "targets-uniform",
        "SPEC §1 target placement: every episode uniform (mode 1) instead of a ½/½ mix of "
        "jittered mode 0 and mode 1",
        env={"target_mode": 1},
    ),
    Reading(
        "targets-fixed-base",
        "SPEC §1 target placement: the run's mode-0 base layout kept every episode (deter=True) "
        "instead of the mode 0 / mode 1 mix",
        env={"target_mode": 0, "deter": True},
    ),
    Reading(
        "eps-floor",
        "SPEC §2 ε schedule: linear 0.5 → 0.05 (a floor, as PyMARL's) instead of 0.5 → 0",
        algo={"eps_end": 0.05},
    ),
    Reading(
        "eps-zero",
        "SPEC §2 ε schedule: ε = 0 throughout (Algorithm 2's ε = 0 branch, a = argmax p) "
        "instead of 0.5 → 0",
        algo={"eps_start": 0.0, "eps_end": 0.0},
    ),
    Reading(
        "no-presence-penalty",
        "SPEC §1 step 7: no presence penalty (ρ = 0) instead of ρ·R_p = −5·t/T_max on the "
        "last step",
        env={"presence_penalty": 0.0},
    ),
)
READING_NAMES = tuple(r.name for r in READINGS)


@dataclass(frozen=True)
class Budget:
    episodes: int
    seeds: int


# Screening is a ranking only; the full stage is the profile's own Table 3 budget (SPEC §5).
SCREEN_BUDGET = {"paper": Budget(2_000, 3), "quick": Budget(10, 2)}


def full_budget(profile: Profile) -> Budget:
    return Budget(profile.episodes, profile.n_seeds("5.2.1"))


@dataclass(frozen=True)
class Study:
    """A two-stage study of Table 3 under alternative readings: its section, its readings."""

    section: str
    readings: tuple[Reading, ...]
    # The stage (b) readings from stage (a)'s cell records (as `_records` builds them).
    select: Callable[[Sequence[Mapping[str, Any]]], tuple[str, ...]]
    full_references: tuple[str, ...] = ()  # references also run at stage (b), never selected
    # Its metrics.json data from the run store (profile, store, seeds), and its report section.
    build: Callable[[Profile, RunStore, int | None], dict[str, Any]] = lambda *_: {}
    markdown: Callable[[Mapping[str, Any] | None], str] = lambda data: ""
    # Stages after (b), each one's specs as far as the store tells them (a stage is known once
    # the one before it is stored), in order.
    later: Callable[[Profile, RunStore, int | None], list[list[RunSpec]]] = lambda *_: []

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.readings)

    @property
    def ranked(self) -> tuple[str, ...]:
        """The readings that compete for the full budget (references are only scored)."""
        return tuple(r.name for r in self.readings if r.reference is None and r.seed_offset == 0)


def _select_largest_shifts(records: Sequence[Mapping[str, Any]]) -> tuple[str, ...]:
    return select_top(shifts(records, "screen"))


STUDY = Study(
    SECTION,
    READINGS,
    _select_largest_shifts,
    build=lambda profile, store, seeds: build_data(profile, store, seeds),
    markdown=lambda data: sensitivity_markdown(data),
)


def reading(name: str, study: Study = STUDY) -> Reading:
    if name == DEFAULT:
        return Reading(DEFAULT, "SPEC §1-3 as written")
    for r in study.readings:
        if r.name == name:
            return r
    allowed = ", ".join((DEFAULT, *study.names))
    raise ValueError(f"{study.section}.reading = {name!r} is invalid: allowed {allowed}")


def _budget(profile: Profile, stage: str, seeds: int | None, study: Study = STUDY) -> Budget:
    if seeds is not None:
        check_int(study.section, "seeds", seeds, 1, 1000)
    b = SCREEN_BUDGET[profile.name] if stage == "screen" else full_budget(profile)
    return Budget(b.episodes, b.seeds if seeds is None else seeds)


def study_header(study: Study, profile: Profile, seeds: int | None) -> dict[str, Any]:
    """What every study's metrics.json opens with: section, profile, code version, each
    stage's budget and the readings."""
    budget = {}
    for stage in STAGES:
        b = _budget(profile, stage, seeds, study)
        budget[stage] = {"episodes": b.episodes, "seeds": b.seeds, "max_steps": profile.max_steps}
    return {
        "section": study.section,
        "profile": profile.name,
        "code_version": code_version(),
        "budget": budget,
        "readings": [dataclasses.asdict(reading(n, study)) for n in (DEFAULT, *study.names)],
    }


def reading_cell(
    profile: Profile, name: str, stage: str, seeds: int | None = None, study: Study = STUDY
) -> Cell:
    """The Table 3 runs of one stage under one reading (the default reading: name 'default')."""
    if stage not in STAGES:
        allowed = ", ".join(STAGES)
        raise ValueError(f"{study.section}.stage = {stage!r} is invalid: allowed {allowed}")
    r = reading(name, study)
    b = _budget(profile, stage, seeds, study)
    if r.reference is not None:
        where = {**TABLE3, "algo": r.reference}
        del where["omega2"]
        base = find_cell(section_cells("5.4", profile, b.seeds), where)
        specs = tuple(
            RunSpec(
                s.algo, dataclasses.replace(s.env, **r.env), s.algo_config, s.seed + r.seed_offset
            )
            for s in base.specs
        )
        return Cell(study.section, {**where, "reading": name, "stage": stage}, specs, True)
    base = find_cell(section_cells("5.2.1", profile, b.seeds), TABLE3)
    specs = []
    for s in base.specs:
        algo_config = {**s.algo_config, "episodes": b.episodes, **r.algo}
        # Validate here, so a bad override fails when the grid is built, not in a worker.
        get_algorithm(REINFORCE).config_cls.from_dict(dict(algo_config))
        env = dataclasses.replace(s.env, **r.env)
        specs.append(RunSpec(s.algo, env, algo_config, s.seed + r.seed_offset))
    return Cell(study.section, {**TABLE3, "reading": name, "stage": stage}, tuple(specs))


def screening_cells(profile: Profile, seeds: int | None = None, study: Study = STUDY) -> list[Cell]:
    """Stage (a): the default reading and every alternative, at the screening budget."""
    names = (DEFAULT, *study.names)
    return [reading_cell(profile, n, "screen", seeds, study) for n in names]


def full_cells(
    profile: Profile, selected: Sequence[str], seeds: int | None = None, study: Study = STUDY
) -> list[Cell]:
    """Stage (b): the default reading (the Table 3 runs), the selected alternatives and the
    study's references at that budget."""
    names = (DEFAULT, *selected, *study.full_references)
    return [reading_cell(profile, n, "full", seeds, study) for n in names]


# --- scoring and selection ---------------------------------------------------------------


@dataclass(frozen=True)
class Shift:
    """An alternative's paper-protocol shift against the default: metric -> (Δ, lo, hi)."""

    reading: str
    deltas: dict[str, tuple[float, float, float]]
    score: float  # largest |Δ| on a common scale: succ / 100, avg_tgt / N_T


def _stat(record: Mapping[str, Any], metric: str) -> Mapping[str, Any] | None:
    return record.get("paper", {}).get(metric)


def _per_seed(stat: Mapping[str, Any] | None) -> list[float]:
    if stat is None:
        return []
    return [v for v in stat.get("per_seed", []) if v is not None and math.isfinite(v)]


def shifts(
    records: Sequence[Mapping[str, Any]], stage: str, metrics: Sequence[str] = SCREEN_METRICS
) -> list[Shift]:
    """Shift of every alternative of `stage` against that stage's default, in READINGS order.

    `records` are cell records as in metrics.json ("where" with "reading" and "stage", and the
    paper protocol's statistics); an alternative without a default or without values is left out.
    """
    of_stage = {r["where"]["reading"]: r for r in records if r["where"].get("stage") == stage}
    base = of_stage.get(DEFAULT)
    if base is None:
        return []
    n_targets = int(base["where"]["n_targets"])
    scale = {"succ": 100.0, "rate_tgt": 100.0, "avg_tgt": float(n_targets)}
    out = []
    for name in READING_NAMES:
        rec = of_stage.get(name)
        if rec is None:
            continue
        deltas = {}
        for m in metrics:
            alt, ref = _per_seed(_stat(rec, m)), _per_seed(_stat(base, m))
            if alt and ref:
                deltas[m] = bands.difference_ci(alt, ref)
        scored = [abs(deltas[m][0]) / scale[m] for m in SCREEN_METRICS if m in deltas]
        if scored:
            out.append(Shift(name, deltas, max(scored)))
    return out


def select_top(found: Sequence[Shift], k: int = N_SELECTED) -> tuple[str, ...]:
    """The k readings that move the results most; ties go to the earlier reading of READINGS."""
    order = sorted(found, key=lambda s: (-s.score, READING_NAMES.index(s.reading)))
    return tuple(s.reading for s in order[:k])


def _records(cells: Sequence[Cell], store: RunStore) -> list[dict[str, Any]]:
    out = []
    for c in cells:
        runs = [store.load(s) for s in c.specs]
        out.append(
            {
                "id": c.id,
                "where": c.where,
                "seeds": list(c.seeds),
                "runs": [s.name for s in c.specs],
                "reference": c.reference,
                "paper": summarize_runs(runs, "paper"),
                "final": summarize_runs(runs, "final"),
            }
        )
    return out


def select_from_store(
    profile: Profile, store: RunStore, seeds: int | None = None, study: Study = STUDY
) -> tuple[str, ...] | None:
    """Stage (b)'s readings from the stored stage (a) runs; None while any of them is missing."""
    cells = screening_cells(profile, seeds, study)
    if not all(store.has(s) for c in cells for s in c.specs):
        return None
    return study.select(_records(cells, store))


def planned_specs(
    profile: Profile, store: RunStore, seeds: int | None = None, study: Study = STUDY
) -> list[RunSpec]:
    """Every run the section needs as far as it is known now (stage (b) once (a) is stored)."""
    specs = [s for c in screening_cells(profile, seeds, study) for s in c.specs]
    selected = select_from_store(profile, store, seeds, study)
    if selected is not None:
        specs += [s for c in full_cells(profile, selected, seeds, study) for s in c.specs]
    specs += [s for stage in study.later(profile, store, seeds) for s in stage]
    return unique_specs(specs)


def train_sensitivity(
    profile: Profile,
    store: RunStore,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    seeds: int | None = None,
    on_selected: Callable[[list[RunSpec]], None] | None = None,
    trainer: Trainer = train_population,
    study: Study = STUDY,
) -> tuple[tuple[str, ...], list[RunSpec]]:
    """Train stage (a), select from the store, train stage (b), then the study's later stages
    one by one; returns (selected, trained).

    `on_selected` sees each stage's specs after (a) before they train (e.g. to extend a
    progress bar)."""
    screen = [s for c in screening_cells(profile, seeds, study) for s in c.specs]
    trained = run_specs(screen, store, workers, scheduler, device, progress, trainer)
    selected = select_from_store(profile, store, seeds, study)
    full = unique_specs(s for c in full_cells(profile, selected, seeds, study) for s in c.specs)
    stage, done = full, 0
    while True:
        if on_selected is not None:
            on_selected(stage)
        trained += run_specs(stage, store, workers, scheduler, device, progress, trainer)
        later = study.later(profile, store, seeds)
        if done == len(later):
            return selected, trained
        stage, done = later[done], done + 1


# --- the section's outputs -------------------------------------------------------------


@dataclass
class StudyResult:
    """What a study's run wrote: its metrics.json data, under <results_dir>/<section>/."""

    study: Study
    profile: str
    results_dir: Path
    data: dict[str, Any]
    train_s: float = 0.0

    @property
    def out_dir(self) -> Path:
        return self.results_dir / self.study.section

    def markdown(self) -> str:
        return self.study.markdown(self.data)


def run_study(
    study: Study,
    profile: str = "quick",
    results_dir: str | Path | None = None,
    seeds: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    trainer: Trainer = train_population,
) -> StudyResult:
    """Train what the store lacks for both stages, then write <section>/metrics.json."""
    from mtsearch.experiments.section import default_results_dir, write_json

    prof = get_profile(profile)
    results_dir = Path(results_dir) if results_dir is not None else default_results_dir(profile)
    store = RunStore(results_dir / "runs")
    start = time.perf_counter()
    train_sensitivity(
        prof, store, workers, scheduler, device, progress, seeds, trainer=trainer, study=study
    )
    train_s = time.perf_counter() - start
    res = StudyResult(study, profile, results_dir, study.build(prof, store, seeds), train_s)
    write_json(res.out_dir / "metrics.json", res.data)
    return res


def _shift_record(s: Shift) -> dict[str, Any]:
    return {
        "reading": s.reading,
        "score": s.score,
        "deltas": {m: {"delta": d, "lo": lo, "hi": hi} for m, (d, lo, hi) in s.deltas.items()},
    }


def _band_checks(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Would Table 3's ω₂ = 0.95 row still be in band under each reading of stage (b)?"""
    row = load_paper().tables["table3"].row({"omega2": 0.95})
    out = []
    for rec in records:
        if rec["where"].get("stage") != "full" or rec.get("reference"):
            continue
        for metric in ("succ", "avg_tgt"):
            c = bands.check_value(row, metric, _stat(rec, metric), "5.2.1")
            out.append(
                {
                    "reading": rec["where"]["reading"],
                    "metric": metric,
                    "verdict": c.verdict,
                    "detail": c.detail,
                }
            )
    return out


def build_data(profile: Profile, store: RunStore, seeds: int | None = None) -> dict[str, Any]:
    """metrics.json of the section from the stored runs (stage (b) left empty until stored)."""
    screen = _records(screening_cells(profile, seeds), store)
    selected = select_top(shifts(screen, "screen"))
    full_c = full_cells(profile, selected, seeds)
    have_full = all(store.has(s) for c in full_c for s in c.specs)
    full = _records(full_c, store) if have_full else []
    return {
        **study_header(STUDY, profile, seeds),
        "cells": screen + full,
        "screen": {"shifts": [_shift_record(s) for s in shifts(screen, "screen")]},
        "selected": list(selected),
        "full": {"shifts": [_shift_record(s) for s in shifts(full, "full", FULL_METRICS)]},
        "table3_band": _band_checks(full),
    }


# Train what the store lacks for both stages, then write sensitivity/metrics.json.
run_sensitivity = functools.partial(run_study, STUDY)


def sensitivity_summary(data: Mapping[str, Any] | None) -> str:
    """One line for the report's summary: which readings were selected, and if run in full."""
    if data is None:
        return "Sensitivity to SPEC's readings: no runs under this profile; cannot be judged."
    selected = ", ".join(data.get("selected", [])) or "none yet"
    state = "shifts at full budget reported" if data["full"]["shifts"] else "full budget not run"
    return (
        "Sensitivity to SPEC's readings, not a paper claim: the two readings that move Table 3 "
        f"most in screening are {selected}; {state} (see the Sensitivity section)."
    )


def load_study(study: Study, results_dir: str | Path, profile: str) -> dict[str, Any] | None:
    """A study's metrics.json under `results_dir`, None if absent or of another profile."""
    path = Path(results_dir) / study.section / "metrics.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    return data if data.get("profile") == profile else None


load_sensitivity = functools.partial(load_study, STUDY)


# --- markdown ------------------------------------------------------------------------------

DIGITS = {"succ": 1, "rate_tgt": 1, "avg_tgt": 2, "J_star": 2, "avg_time_steps": 1}


def _fmt_delta(d: Mapping[str, float] | None, metric: str) -> str:
    if d is None:
        return "—"
    n = DIGITS.get(metric, 2)
    return f"{d['delta']:+.{n}f} [{d['lo']:+.{n}f}, {d['hi']:+.{n}f}]"


def _moves(d: Mapping[str, float] | None) -> str:
    if d is None:
        return ""
    return "moves" if d["lo"] > 0 or d["hi"] < 0 else "within noise"


def _shift_table(
    shift_recs: Sequence[Mapping[str, Any]],
    metrics: Sequence[str],
    flips: Mapping[str, str] | None = None,
) -> str:
    """One row per alternative; `flips` adds the SPEC reading each one replaces."""
    named = ["reading", "flips"] if flips else ["reading"]
    header = [*named, *(f"Δ {m} [95 % CI]" for m in metrics), "score"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for s in shift_recs:
        cols = [
            f"{_fmt_delta(s['deltas'].get(m), m)} {_moves(s['deltas'].get(m))}".strip()
            for m in metrics
        ]
        name = [s["reading"], flips[s["reading"]]] if flips else [s["reading"]]
        row = [*name, *cols, f"{s['score']:.3f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def sensitivity_markdown(data: Mapping[str, Any] | None) -> str:
    """The report section: screening shifts, the two selected, and their full-budget shifts."""
    if data is None:
        return (
            "No sensitivity runs under this profile: the shift of Table 3 under the alternative "
            "readings cannot be judged yet.\n"
        )
    flips = {r["name"]: r["flips"] for r in data["readings"]}
    sb, fb = data["budget"]["screen"], data["budget"]["full"]
    parts = [
        "Table 3 configuration (distributed, 3 × 15, ω₂ = 0.95), paper protocol. Δ = "
        "alternative − default reading, mean over seeds with a 95 % bootstrap CI of the "
        "difference; 'moves' when that CI excludes 0. Score = the larger of |Δ succ| / 100 "
        "and |Δ avg_tgt| / N_T."
    ]
    parts.append(
        f"**(a) Screening** ({sb['episodes']} episodes × {sb['seeds']} seeds per reading, "
        f"T_max = {sb['max_steps']}; a ranking, not a result)"
    )
    screen = data["screen"]["shifts"]
    if screen:
        parts.append(_shift_table(screen, SCREEN_METRICS, flips))
    else:
        parts.append("No screening runs stored: the selection cannot be made yet.")
    selected = data.get("selected", [])
    if selected:
        parts.append(
            "Selected for the full budget (largest scores; ties to the earlier reading): "
            + ", ".join(f"**{s}**" for s in selected)
            + "."
        )
    parts.append(
        f"**(b) Full budget** ({fb['episodes']} episodes × {fb['seeds']} seeds; the default "
        "reading is the Table 3 run itself)"
    )
    full = data["full"]["shifts"]
    if full:
        parts.append(_shift_table(full, FULL_METRICS))
        band = data.get("table3_band", [])
        if band:
            lines = [
                "| reading | metric | Table 3 ω₂ = 0.95 under it | detail |",
                "|---|---|---|---|",
            ]
            lines += [
                f"| {b['reading']} | {b['metric']} | {b['verdict']} | {b['detail']} |" for b in band
            ]
            parts.append("Would the paper's Table 3 row be reproduced under each reading?")
            parts.append("\n".join(lines))
    else:
        parts.append(
            "Full-budget runs of the selected readings are not stored yet: their shift cannot "
            "be judged."
        )
    return "\n\n".join(parts) + "\n"
