"""SPEC §7's study: its grid, its static cells (the stored Table 5 runs), the quick budget end to
end, and the REPORT sentences on hand-made metrics, each both ways."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mtsearch.algos.registry import get_algorithm
from mtsearch.checkout import REPO_ROOT
from mtsearch.config import EnvConfig
from mtsearch.experiments import beyond, beyond_report
from mtsearch.experiments.beyond import (
    CEILING,
    CONDITION_NAMES,
    CYCLE,
    LEARNERS,
    MOVING,
    OBSTACLES,
    ROW_NAMES,
    SELECTED_ROW,
    STATIC,
    WALK,
)
from mtsearch.experiments.grids import PAPER, QUICK, find_cell, section_cells
from mtsearch.experiments.report import build_report
from mtsearch.runs import RunStore

STORE = RunStore(REPO_ROOT / "results" / "runs")


def _cell(cells, condition, row):
    (hit,) = [c for c in cells if c.where["condition"] == condition and c.where["row"] == row]
    return hit


def test_grid_is_spec7s_conditions_times_the_rows_in_table5s_configuration():
    cells = beyond.beyond_cells(PAPER)
    assert len(cells) == len(CONDITION_NAMES) * len(ROW_NAMES) == 8 * 7
    assert CONDITION_NAMES == (
        "static",
        "walk-0.05",
        "walk-0.1",
        "walk-0.2",
        "drift",
        "evasive",
        "obstacles-4",
        "obstacles-8",
    )
    assert set(ROW_NAMES) == {
        "random",
        "sweep-cover",
        "sweep-cycle",
        "mappo",
        "reinforce-ap",
        "reinforce-ap/argmax+greedy+centred+reflect",
        "qmix",
    }
    for c in cells:
        env = c.specs[0].env
        assert (env.start, env.n_agents, env.n_targets) == ("distributed", 3, 15)
        assert env.max_steps == 400 and c.specs[0].algo_config.get("episodes", 10_000) == 10_000
        want = (100, 101, 102) if c.where["row"] == SELECTED_ROW else (0, 1, 2)
        assert c.seeds == want
        assert c.reference == (c.where["row"] not in LEARNERS)
    motions = {n: _cell(cells, n, "qmix").specs[0].env for n in CONDITION_NAMES}
    assert [motions[n].target_max_speed for n in WALK[1:]] == [0.05, 0.1, 0.2]
    assert {n: motions[n].target_motion for n in MOVING} == {
        "walk-0.05": "random_walk",
        "walk-0.1": "random_walk",
        "walk-0.2": "random_walk",
        "drift": "drift",
        "evasive": "evasive",
    }
    assert [motions[n].n_obstacles for n in OBSTACLES] == [4, 8]
    assert motions[STATIC] == EnvConfig(max_steps=400)
    assert len(beyond.planned_specs(PAPER)) == 56 * 3
    quick = beyond.beyond_cells(QUICK)
    assert all(len(c.specs) == 2 and c.specs[0].env.max_steps == 40 for c in quick)
    with pytest.raises(ValueError, match="beyond.seeds"):
        beyond.beyond_cells(QUICK, seeds=0)


def test_the_walk_speed_is_a_multiple_of_the_agents_speed():
    walk = dict(zip(CONDITION_NAMES, beyond.CONDITIONS, strict=True))["walk-0.05"]
    assert walk.env_config(EnvConfig(speed=2.0)).target_max_speed == pytest.approx(0.1)


def test_static_cells_at_the_paper_budget_are_the_stored_table5_runs():
    cells = beyond.beyond_cells(PAPER)
    table5 = section_cells("5.4", PAPER, 3)
    for row in ("random", CEILING, "mappo", "reinforce-ap", "qmix"):
        ours = _cell(cells, STATIC, row).specs
        stored = find_cell(table5, {"algo": row}).specs
        assert [s.key for s in ours] == [s.key for s in stored]
        assert all(STORE.has(s) for s in ours), row
    selected = _cell(cells, STATIC, SELECTED_ROW).specs
    assert all(STORE.has(s) for s in selected)  # the readings study's confirmation runs
    assert selected[0].env.boundary == "reflect"
    assert selected[0].algo_config["returns"] == "centred"
    cycle = _cell(cells, STATIC, CYCLE).specs
    assert [s.env for s in cycle] == [s.env for s in _cell(cells, STATIC, CEILING).specs]


def test_new_conditions_train_with_this_codes_defaults_static_keeps_the_stored_ones():
    cells = beyond.beyond_cells(PAPER)
    assert _cell(cells, STATIC, "qmix").specs[0].algo_config["numerics"] == 1
    assert _cell(cells, STATIC, "mappo").specs[0].algo_config["matmul_precision"] == "bfloat16"
    mappo_now = get_algorithm("mappo").config_cls().matmul_precision
    for name in CONDITION_NAMES[1:]:
        assert _cell(cells, name, "qmix").specs[0].algo_config["numerics"] == 2
        assert _cell(cells, name, "mappo").specs[0].algo_config["matmul_precision"] == mappo_now
        # the selected reading keeps its edge rule under every condition
        assert _cell(cells, name, SELECTED_ROW).specs[0].env.boundary == "reflect"


def test_the_selected_reading_is_the_readings_studys_first_confirmed_cell():
    data = json.loads((REPO_ROOT / "results" / "readings" / "metrics.json").read_text())
    assert data["joint"]["selected"][0] == beyond.SELECTED_READING.name


# --- the report's sentences on hand-made metrics -------------------------------------------


def _stat(mean, spread=1.0):
    seeds = [mean - spread, mean, mean + spread]
    return {"mean": mean, "lo": mean - 2, "hi": mean + 2, "per_seed": seeds}


def _data(values, drop=()):
    """values: (condition, row) -> (succ, rate_tgt); every other cell at (10, 50)."""
    cells = []
    for cond in CONDITION_NAMES:
        for row in ROW_NAMES:
            if (cond, row) in drop:
                continue
            succ, rate = values.get((cond, row), (10.0, 50.0))
            stats = {"succ": _stat(succ), "rate_tgt": _stat(rate)}
            cells.append({"where": {"condition": cond, "row": row}, "final": stats, "paper": stats})
    conditions = [dataclasses.asdict(c) for c in beyond.CONDITIONS]
    rows = [dataclasses.asdict(r) for r in beyond.ROWS]
    budget = {"episodes": 10_000, "max_steps": 400, "seeds": 3}
    return {
        "profile": "paper",
        "budget": budget,
        "conditions": conditions,
        "rows": rows,
        "cells": cells,
        "not_run": [],
    }


def test_ceiling_sentence_falls_or_stays():
    succ = dict(zip(WALK, (100.0, 90.0, 80.0, 60.0), strict=True))
    falling = beyond_report.ceiling_sentence(
        _data({(c, CEILING): (s, 90.0) for c, s in succ.items()})
    )
    slope = np.polyfit([0.0, 0.05, 0.1, 0.2], list(succ.values()), 1)[0] * 0.1
    assert "The static ceiling (sweep-cover) falls as targets move" in falling
    assert "100.0 % static, 90.0 % 0.05·V_R, 80.0 % 0.1·V_R, 60.0 % 0.2·V_R" in falling
    assert "-40.0 points [95 % CI" in falling and f"{slope:+.1f} points per 0.1·V_R" in falling
    flat = beyond_report.ceiling_sentence(_data({}))
    assert "does not move beyond the seeds' noise" in flat and "falls" not in flat
    missing = beyond_report.ceiling_sentence(_data({}, drop=[("walk-0.1", CEILING)]))
    assert "cannot be judged yet" in missing and "sweep-cover under walk-0.1" in missing


def test_degradation_sentence_names_the_learner_that_degrades_least():
    values = {(c, "mappo"): (10.0, 48.0) for c in MOVING}
    values.update({(c, "qmix"): (0.0, 30.0) for c in MOVING})
    text = beyond_report.degradation_sentence(_data(values), MOVING, "as targets move")
    # reinforce-ap rows stay at 50: they do not degrade; mappo −2, qmix −20
    assert text.startswith("As targets move, reinforce-ap degrades least (it does not degrade)")
    assert "qmix -20.0" in text and "mappo -2.0" in text
    assert "within the seeds' noise" in text  # the two reinforce rows are tied
    values.update({(c, r): (5.0, 40.0) for c in MOVING for r in LEARNERS if r != "mappo"})
    ranked = beyond_report.degradation_sentence(_data(values), MOVING, "as targets move")
    assert ranked.startswith("As targets move, mappo degrades least: its rate_tgt changes by -2.0")
    assert "ahead of" in ranked and "within the seeds' noise" not in ranked
    gone = beyond_report.degradation_sentence(
        _data({}, drop=[(STATIC, r) for r in LEARNERS]), OBSTACLES, "among obstacles"
    )
    assert "cannot be judged yet" in gone


def test_cycle_sentence_both_ways():
    beaten = beyond_report.cycle_sentence(_data({("evasive", "qmix"): (40.0, 80.0)}))
    assert "A learner beats the cyclic sweep (sweep-cycle) in 1 of the 32" in beaten
    assert "qmix under evasive (Δ succ +30.0 points" in beaten
    none = beyond_report.cycle_sentence(_data({(c, CYCLE): (60.0, 90.0) for c in CONDITION_NAMES}))
    assert none.startswith("No learner beats the cyclic sweep (sweep-cycle) in any of the 32")
    assert "the closest is" in none
    partial = beyond_report.cycle_sentence(_data({}, drop=[("drift", "mappo")]))
    assert "1 pair is not run yet" in partial


def test_section_says_plainly_when_the_study_has_not_run(tmp_path):
    text = beyond_report.beyond_markdown(None, "paper")
    assert "has not run at the paper budget yet" in text
    assert not any(ch.isdigit() for ch in text)
    report = build_report(tmp_path, "paper")
    assert "## Beyond the paper: moving targets and obstacles" in report
    assert "has not run at the paper budget yet" in report
    shown = beyond_report.beyond_markdown(_data({}))
    assert "**What a reader learns**" in shown and "Not the paper's budget" not in shown


# --- the quick budget, end to end ---------------------------------------------------------


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    root = tmp_path_factory.mktemp("beyond_quick")
    return beyond.run_beyond("quick", root, workers=1)


@pytest.mark.slow
def test_quick_budget_writes_every_cell_its_figures_and_findings(quick):
    data = json.loads((quick.out_dir / "metrics.json").read_text())
    assert data["profile"] == "quick" and data["budget"] == {
        "episodes": 20,
        "max_steps": 40,
        "seeds": 2,
    }
    got = {(c["where"]["condition"], c["where"]["row"]) for c in data["cells"]}
    assert got == {(c, r.name) for c in CONDITION_NAMES for r in beyond.ROWS}
    assert not data["not_run"]
    for c in data["cells"]:
        assert set(c) >= {"paper", "final", "train"} and len(c["seeds"]) == 2
        if c["where"]["condition"] in OBSTACLES:
            assert "avg_contacts" in c["final"]
        if c["where"]["condition"] == STATIC:
            assert "avg_contacts" not in c["final"]
    assert set(data["figures"]) == {"speed", "obstacles", "moving_gif"}
    for rel in data["figures"].values():
        assert (quick.out_dir / rel).stat().st_size > 1000
    text = quick.markdown()
    assert "Not the paper's budget" in text and "The static ceiling (sweep-cover)" in text
    assert "not trained yet" not in text
