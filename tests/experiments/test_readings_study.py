"""The pre-registered readings study: its grid, its score against the paper's Table 3 row, the
selection of the three nearest readings, and its outputs."""

from __future__ import annotations

import json
import random

import pytest
from exp_fakes import fake_result

from mtsearch.experiments import readings_study as rs
from mtsearch.experiments import sensitivity as sens
from mtsearch.experiments.grids import PAPER, QUICK, find_cell, section_cells, sections_of
from mtsearch.experiments.readings_score import distance
from mtsearch.paper import load_paper
from mtsearch.runs import RunStore

PAPER_ROW = load_paper().tables["table3"].row({"omega2": 0.95}).values


def test_paper_screening_grid():
    cells = sens.screening_cells(PAPER, study=rs.STUDY)
    names = [c.where["reading"] for c in cells]
    assert names == ["default", *rs.STUDY.names]
    assert {"s1-logp", "s1-onpolicy", "s6-once", "s6-reflect", "framework"} <= set(names)
    assert "default-fresh-seeds" not in rs.STUDY.ranked and "s1-logp" in rs.STUDY.ranked
    for c in cells:
        fresh = c.where["reading"] == "default-fresh-seeds"
        assert c.where["stage"] == "screen" and c.seeds == ((3, 4, 5) if fresh else (0, 1, 2))
        for s in c.specs:
            assert (s.env.start, s.env.n_agents, s.env.n_targets) == ("distributed", 3, 15)
            if c.reference:
                assert s.algo == "random"
            else:
                assert s.algo_config["episodes"] == 2_000 and s.algo_config["omega2"] == 0.95
    boundary = {c.where["reading"]: c.specs[0].env.boundary for c in cells}
    assert boundary["s6-reflect"] == boundary["random-reflect"] == "reflect"
    assert boundary["s6-once"] == boundary["random-once"] == "once"
    assert boundary["default"] == boundary["s1-logp"] == "clip"
    framework = find_cell(cells, {"reading": "framework"}).specs[0].algo_config
    assert framework["grad_clip"] is None and framework["log_prob"] == "behaviour"
    assert len({s.key for c in cells for s in c.specs}) == 3 * len(cells)


def test_reference_at_default_is_the_stored_table5_random_walk():
    ref = sens.reading_cell(PAPER, "random-clip", "full", study=rs.STUDY)
    t5 = find_cell(section_cells("5.4", PAPER), {"algo": "random"})
    assert [s.key for s in ref.specs] == [s.key for s in t5.specs]


def _rec(reading, succ, avg_tgt, stage="screen", reference=False):
    where = {**sens.TABLE3, "reading": reading, "stage": stage}
    return {
        "where": where,
        "reference": reference,
        "paper": {"succ": {"per_seed": succ}, "avg_tgt": {"per_seed": avg_tgt}},
    }


def test_distance_is_the_plans_score():
    s, t = PAPER_ROW["succ"], PAPER_ROW["avg_tgt"]
    assert distance(_rec("x", [s, s], [t, t])) == 0.0
    assert distance(_rec("x", [s - 20, s], [t, t])) == pytest.approx(0.10)
    assert distance(_rec("x", [s, s], [t - 3, t - 3])) == pytest.approx(3 / 15)
    assert distance(_rec("x", [], [t])) is None


def test_selection_takes_the_three_nearest_ranked_readings():
    s, t = PAPER_ROW["succ"], PAPER_ROW["avg_tgt"]
    recs = [
        _rec("default", [s - 60] * 3, [t - 2] * 3),
        _rec("s1-logp", [s - 50] * 3, [t] * 3),  # 0.50
        _rec("s2-eval-sample", [s - 10] * 3, [t] * 3),  # 0.10
        _rec("s3-decay", [s - 40] * 3, [t] * 3),  # 0.40
        _rec("s5-centred", [s - 40] * 3, [t] * 3),  # 0.40, later than s3: loses the tie
        _rec("s6-reflect", [s - 30] * 3, [t] * 3),  # 0.30
        _rec("random-reflect", [s] * 3, [t] * 3, reference=True),  # 0: a reference, not ranked
        _rec("s1-onpolicy", [s] * 3, [t] * 3, stage="full"),  # another stage: ignored
    ]
    assert rs.select_nearest(recs) == ("s2-eval-sample", "s6-reflect", "s3-decay")
    random.Random(5).shuffle(recs)
    assert rs.select_nearest(recs) == ("s2-eval-sample", "s6-reflect", "s3-decay")


RATE = {"clip": 0.5, "once": 0.93, "reflect": 0.98}


def boundary_trainer(specs, device="cpu", progress=None):
    """Targets found at a rate set by the boundary reading; the algorithm readings are equal."""
    for s in specs:
        yield fake_result(s, RATE[s.env.boundary] - (0.05 if s.algo == "random" else 0.0))


def test_study_trains_both_stages_once_and_writes_its_data(tmp_path):
    res = rs.run_readings("quick", results_dir=tmp_path, trainer=boundary_trainer)
    data = res.data
    assert set(data["selected"][:2]) == {"s6-reflect", "s6-once"}
    assert len(data["selected"]) == 3
    refs = ["random-clip", "random-once", "random-reflect"]
    assert [r["reading"] for r in data["full"]] == ["default", *data["selected"], *refs]
    assert all(r["reference"] for r in data["full"][4:])
    assert {b["reading"] for b in data["table3_band"]} == {"default", *data["selected"]}
    assert set(data["reached"]) <= set(data["selected"])
    store = RunStore(tmp_path / "runs")
    _, trained = sens.train_sensitivity(QUICK, store, trainer=boundary_trainer, study=rs.STUDY)
    assert trained == []
    saved = json.loads((tmp_path / "readings" / "metrics.json").read_text())
    assert saved["selected"] == data["selected"] and saved["profile"] == "quick"
    md = rs.readings_markdown(saved)
    assert "**Screen** (10 episodes × 2 seeds" in md and "**s6-reflect**" in md
    assert "Is the paper's row inside SPEC §6's band" in md
    assert "readings the paper leaves open" in rs.readings_summary(saved)
    assert rs.load_readings(tmp_path, "paper") is None


def test_section_is_runnable_and_bad_names_fail():
    assert "readings" in sections_of("all")
    with pytest.raises(ValueError, match="readings.reading = 'nope'"):
        sens.reading_cell(QUICK, "nope", "screen", study=rs.STUDY)
