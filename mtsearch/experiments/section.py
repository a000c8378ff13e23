"""One paper section end to end: train what the store lacks, summarize, check, write outputs.

Writes <results_dir>/<section>/metrics.json (cells with every protocol's statistics, and the
verdict of every table value and claim of the section) and <results_dir>/<section>/figures/.
The notebooks call `run_section` and display what it returns.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mtsearch.algos.partial import partial_tasks
from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments import bands, conciseness
from mtsearch.experiments.executor import partial_dir, run_specs, task_episodes
from mtsearch.experiments.grids import Cell, get_profile, of_algos, section_cells
from mtsearch.experiments.references import reference_check
from mtsearch.experiments.section_types import (
    CellResult,
    SectionResult,
    cell_records,
    check_record,
)
from mtsearch.metrics import summarize_runs
from mtsearch.paper import BANDED, Claim, Paper, load_paper, selector_matches
from mtsearch.runs import RunResult, RunStore
from mtsearch.version import code_version

PROTOCOL_NAMES = ("paper", "final", "train")


def default_results_dir(profile: str) -> Path:
    """results/ for the paper profile; results/quick/ so quick outputs never overwrite it."""
    get_profile(profile)
    return REPO_ROOT / "results" if profile == "paper" else REPO_ROOT / "results" / "quick"


def summarize_cell(runs: Sequence[RunResult]) -> dict[str, dict[str, Any]]:
    """Every protocol's statistics, and the recorded trajectories' (conciseness.GROUP)."""
    stats = {p: summarize_runs(list(runs), p) for p in PROTOCOL_NAMES}
    return {**stats, conciseness.GROUP: conciseness.trajectory_stats(runs)}


def training_progress(store: RunStore, cells: Sequence[Cell]) -> dict[str, list[dict[str, Any]]]:
    """Cell id -> the saved progress of each partial task holding some of its runs, so a
    report of a half-trained section says how far its cells are and how long they take."""
    saved = partial_tasks(partial_dir(store))
    out = {}
    for c in cells:
        keys = {s.key for s in c.specs}
        tasks = [
            {
                "runs": len(keys & set(t.members)),
                "episode": t.episode,
                "episodes": task_episodes(c.specs),
                "wall_s": t.wall_s,
            }
            for t in saved
            if keys & set(t.members)
        ]
        if tasks:
            out[c.id] = tasks
    return out


def trajectory_check(claim: Claim, cells: Sequence[CellResult]) -> bands.Check:
    """Figs 13-14: the best run's recorded greedy episode finds all targets (steps beside)."""
    sel = {"start": claim.extra["start"], "omega2": claim.extra["omega2"]}
    hits = [c for c in cells if selector_matches(sel, c.cell.where)]
    if len(hits) != 1:
        return bands.Check(
            claim.id,
            claim.kind,
            bands.CANNOT_JUDGE,
            claim.text,
            None,
            None,
            "no runs",
            claim.section,
        )
    traj = hits[0].best_run().trajectory
    found = np.asarray(traj["found_step"])
    steps = int(len(traj["reward"]))
    n_found = int((found >= 0).sum())
    all_found = n_found == found.size
    verdict = bands.REPRODUCED if all_found else bands.NOT_REPRODUCED
    detail = (
        f"best run's greedy episode: {n_found}/{found.size} targets in {steps} steps "
        f"(paper: all in {claim.extra['steps']} steps; steps are shown, not banded)"
    )
    return bands.Check(
        claim.id,
        claim.kind,
        verdict,
        claim.extra["steps"],
        [n_found, steps],
        None,
        detail,
        claim.section,
    )


def section_checks(section: str, cells: Sequence[CellResult], paper: Paper) -> list[bands.Check]:
    records = {section: cell_records(cells)}
    lookup = bands.make_lookup(records, "paper")
    out = []
    for table in paper.tables_of(section):
        for row in table.rows:
            for metric in table.columns:
                if metric in BANDED:
                    stat = lookup(section, row.where, metric)
                    out.append(bands.check_value(row, metric, stat, section))
    for claim in paper.claims_of(section):
        if claim.kind == "trajectory":
            out.append(trajectory_check(claim, cells))
        elif claim.id == conciseness.CLAIM_ID:
            out.append(
                conciseness.concise_check(claim, bands.make_lookup(records, conciseness.GROUP))
            )
        else:
            out.append(bands.check_claim(claim, lookup))
    if section == "5.4":
        out.append(reference_check(lookup))
    return out


def run_section(
    section: str,
    profile: str = "quick",
    results_dir: str | Path | None = None,
    seeds: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    figures: bool = True,
    algos: Sequence[str] | None = None,
) -> SectionResult:
    """Train the section's missing runs, then write its metrics.json and figures.

    With `algos`, only those algorithms' runs are trained; a cell whose runs are not all
    stored is left out (listed in `not_run`), so its rows and claims cannot be judged.
    """
    prof = get_profile(profile)
    results_dir = Path(results_dir) if results_dir is not None else default_results_dir(profile)
    store = RunStore(results_dir / "runs")
    cells = section_cells(section, prof, seeds)
    todo = of_algos((s for c in cells for s in c.specs), algos)
    start = time.perf_counter()
    run_specs(todo, store, workers, scheduler, device, progress)
    train_s = time.perf_counter() - start
    paper = load_paper()
    results, not_run = [], []
    for c in cells:
        if not all(store.has(s) for s in c.specs):
            not_run.append(c.id)
            continue
        runs = [store.load(s) for s in c.specs]
        results.append(CellResult(c, runs, summarize_cell(runs)))
    checks = section_checks(section, results, paper)
    training = training_progress(store, [c for c in cells if c.id in not_run])
    res = SectionResult(
        section,
        profile,
        results_dir,
        results,
        paper,
        checks,
        train_s=train_s,
        not_run=not_run,
        training=training,
    )
    res.out_dir.mkdir(parents=True, exist_ok=True)
    if figures:
        from mtsearch.experiments.plots import section_figures

        res.figures = section_figures(res)
    write_metrics(res)
    return res


def write_metrics(res: SectionResult) -> Path:
    prof = get_profile(res.profile)
    body = {
        "section": res.section,
        "profile": res.profile,
        "budget": {"episodes": prof.episodes, "max_steps": prof.max_steps},
        "code_version": code_version(),
        "cells": cell_records(res.cells),
        "not_run": list(res.not_run),
        "training": res.training,
        "checks": [check_record(c) for c in res.checks],
        "figures": {k: str(p.relative_to(res.out_dir)) for k, p in res.figures.items()},
    }
    return write_json(res.out_dir / "metrics.json", body)


def write_json(path: Path, body: Any) -> Path:
    """Atomic JSON write; non-finite floats become null."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_jsonable(body), indent=1, sort_keys=True) + "\n")
    tmp.replace(path)
    return path


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
