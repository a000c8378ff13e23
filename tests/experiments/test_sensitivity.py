"""Sensitivity section: grids of both stages, data-driven top-two selection, outputs, report."""

from __future__ import annotations

import dataclasses
import json
import random

import pytest
from exp_fakes import fake_result

from mtsearch.algos.registry import get_algorithm
from mtsearch.experiments import sensitivity as sens
from mtsearch.experiments.grids import PAPER, QUICK, find_cell, section_cells, sections_of
from mtsearch.experiments.report import build_report
from mtsearch.runs import RunStore


def test_paper_screening_grid():
    cells = sens.screening_cells(PAPER)
    assert [c.where["reading"] for c in cells] == ["default", *sens.READING_NAMES]
    assert 4 <= len(sens.READINGS) <= 6
    assert sum(len(c.specs) for c in cells) == (1 + len(sens.READINGS)) * 3
    for c in cells:
        assert c.where["stage"] == "screen" and c.seeds == (0, 1, 2)
        for s in c.specs:
            assert s.algo_config["episodes"] == 2_000 and s.env.max_steps == 400
            assert (s.env.start, s.env.n_agents, s.env.n_targets) == ("distributed", 3, 15)
            assert s.algo_config["omega2"] == 0.95
    assert len({s.key for c in cells for s in c.specs}) == 6 * 3


def test_full_stage_default_is_the_table3_run():
    cells = sens.full_cells(PAPER, ("eps-zero", "targets-uniform"))
    assert [c.where["reading"] for c in cells] == ["default", "eps-zero", "targets-uniform"]
    assert all(len(c.specs) == 5 and c.specs[0].algo_config["episodes"] == 10_000 for c in cells)
    t3 = find_cell(section_cells("5.2.1", PAPER), {"start": "distributed", "omega2": 0.95})
    assert [s.key for s in cells[0].specs] == [s.key for s in t3.specs]
    assert [s.key for s in cells[1].specs] != [s.key for s in t3.specs]


@pytest.mark.parametrize("r", sens.READINGS, ids=sens.READING_NAMES)
def test_each_reading_changes_only_its_fields(r):
    base = sens.reading_cell(QUICK, "default", "screen").specs[0]
    alt = sens.reading_cell(QUICK, r.name, "screen").specs[0]
    env_diff = {
        k for k, v in dataclasses.asdict(alt.env).items() if v != dataclasses.asdict(base.env)[k]
    }
    cls = get_algorithm("reinforce-ap").config_cls
    base_cfg, alt_cfg = cls.from_dict(dict(base.algo_config)), cls.from_dict(dict(alt.algo_config))
    algo_diff = {
        k for k, v in dataclasses.asdict(alt_cfg).items() if dataclasses.asdict(base_cfg)[k] != v
    }
    assert env_diff == {k for k, v in r.env.items() if getattr(base.env, k) != v}
    assert algo_diff == {k for k, v in r.algo.items() if getattr(base_cfg, k) != v}
    assert env_diff or algo_diff


def test_quick_budgets_and_bad_values():
    screen = sens.screening_cells(QUICK)
    assert {s.algo_config["episodes"] for c in screen for s in c.specs} == {10}
    full = sens.full_cells(QUICK, ("eps-floor", "eps-zero"))
    assert {s.algo_config["episodes"] for c in full for s in c.specs} == {20}
    assert [c.seeds for c in sens.screening_cells(QUICK, seeds=1)][0] == (0,)
    with pytest.raises(ValueError, match="sensitivity.reading = 'eps-huge'"):
        sens.reading_cell(QUICK, "eps-huge", "screen")
    with pytest.raises(ValueError, match="sensitivity.stage"):
        sens.reading_cell(QUICK, "default", "middle")
    with pytest.raises(ValueError, match="seeds"):
        sens.screening_cells(QUICK, seeds=0)
    assert "sensitivity" in sections_of("all")
    assert sections_of("sensitivity") == ("sensitivity",)


def _rec(reading, succ, avg_tgt, stage="screen"):
    where = {**sens.TABLE3, "reading": reading, "stage": stage}
    return {
        "where": where,
        "paper": {"succ": {"per_seed": succ}, "avg_tgt": {"per_seed": avg_tgt}},
    }


def _fake_records():
    # default: succ 10 %, 5 targets. Shifts by hand (constant seeds, so the CI is a point):
    # targets-uniform Δsucc +30 -> 0.30; eps-zero Δavg_tgt +6 -> 6/15 = 0.40;
    # eps-floor Δsucc -10 -> 0.10; the rest 0.
    return [
        _rec("default", [10, 10, 10], [5, 5, 5]),
        _rec("targets-uniform", [40, 40, 40], [5, 5, 5]),
        _rec("targets-fixed-base", [10, 10, 10], [5, 5, 5]),
        _rec("eps-floor", [0, 0, 0], [5, 5, 5]),
        _rec("eps-zero", [10, 10, 10], [11, 11, 11]),
        _rec("no-presence-penalty", [10, 10, 10], [5, 5, 5]),
        _rec("eps-zero", [99, 99, 99], [0, 0, 0], stage="full"),  # another stage: ignored
    ]


def test_top_two_selection_on_fake_results():
    recs = _fake_records()
    found = sens.shifts(recs, "screen")
    score = {s.reading: s.score for s in found}
    assert score["eps-zero"] == pytest.approx(0.40)
    assert score["targets-uniform"] == pytest.approx(0.30)
    assert score["eps-floor"] == pytest.approx(0.10)
    d, lo, hi = {s.reading: s for s in found}["targets-uniform"].deltas["succ"]
    assert (d, lo, hi) == pytest.approx((30.0, 30.0, 30.0))
    assert sens.select_top(found) == ("eps-zero", "targets-uniform")
    random.Random(3).shuffle(recs)
    assert sens.select_top(sens.shifts(recs, "screen")) == ("eps-zero", "targets-uniform")


def test_ties_go_to_the_earlier_reading_and_missing_default_gives_nothing():
    recs = [
        _rec("default", [10, 10], [5, 5]),
        _rec("no-presence-penalty", [30, 30], [5, 5]),
        _rec("eps-floor", [30, 30], [5, 5]),
        _rec("targets-uniform", [10, 10], [5, 5]),
    ]
    assert sens.select_top(sens.shifts(recs, "screen")) == ("eps-floor", "no-presence-penalty")
    assert sens.shifts(recs[1:], "screen") == []


RATE = {"default": 0.5, "targets-uniform": 0.9, "no-presence-penalty": 0.4}


def _reading_of(spec):
    if spec.env.target_mode == 1:
        return "targets-uniform"
    if spec.env.presence_penalty == 0.0:
        return "no-presence-penalty"
    return "default"


def reading_trainer(specs, device="cpu", progress=None):
    """Targets found with rate 0.9 under uniform targets (Δavg_tgt ≈ +6 of 15), 0.4 without the
    presence penalty (≈ −1.5), 0.5 otherwise (the ε readings equal the default, same draws)."""
    for s in specs:
        yield fake_result(s, RATE[_reading_of(s)])


def test_selection_reads_the_store_and_the_stages_train_once(tmp_path):
    store = RunStore(tmp_path / "runs")
    assert sens.select_from_store(QUICK, store) is None
    first = sens.run_sensitivity("quick", results_dir=tmp_path, trainer=reading_trainer)
    assert first.data["selected"] == ["targets-uniform", "no-presence-penalty"]
    full = sens.full_cells(QUICK, ("targets-uniform", "no-presence-penalty"))
    assert all(store.has(s) for c in full for s in c.specs)
    unselected = sens.reading_cell(QUICK, "eps-zero", "full")
    assert not any(store.has(s) for s in unselected.specs)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 6 * 2 + 3 * 2
    assert sens.select_from_store(QUICK, store) == ("targets-uniform", "no-presence-penalty")
    assert len(sens.planned_specs(QUICK, store)) == 18
    _, trained = sens.train_sensitivity(QUICK, store, trainer=reading_trainer)
    assert trained == []
    data = json.loads((tmp_path / "sensitivity" / "metrics.json").read_text())
    assert data["profile"] == "quick" and data["selected"] == first.data["selected"]
    assert [s["reading"] for s in data["full"]["shifts"]] == [
        "targets-uniform",
        "no-presence-penalty",
    ]
    by = {s["reading"]: s for s in data["full"]["shifts"]}
    assert by["targets-uniform"]["deltas"]["avg_tgt"]["delta"] > 0
    assert by["no-presence-penalty"]["deltas"]["avg_tgt"]["delta"] < 0
    assert {b["reading"] for b in data["table3_band"]} == {
        "default",
        "targets-uniform",
        "no-presence-penalty",
    }
    md = first.markdown()
    assert "Selected for the full budget" in md and "**targets-uniform**" in md
    assert "**(b) Full budget** (20 episodes × 2 seeds" in md
    assert "moves" in md


def test_report_section_with_and_without_sensitivity(tmp_path):
    empty = build_report(tmp_path, "quick")
    assert "## Sensitivity to the readings of SPEC §1–3 (Table 3)" in empty
    assert "No sensitivity runs under this profile" in empty
    sens.run_sensitivity("quick", results_dir=tmp_path, trainer=reading_trainer)
    text = build_report(tmp_path, "quick")
    assert "No sensitivity runs under this profile" not in text
    assert (
        "readings that move Table 3 most in screening are targets-uniform, no-presence-penalty"
        in text
    )
    assert "| targets-uniform | SPEC §1 target placement" in text
    # quick sensitivity runs never show up in a paper-profile report
    assert "No sensitivity runs under this profile" in build_report(tmp_path, "paper")
