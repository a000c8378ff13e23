"""Stage 2 of the readings study: the factorial grid of docs/readings_study.md, that it shares
stage 1's runs where a cell is a stage-1 reading, and the choice of the cells crossed with S3
and S4."""

from __future__ import annotations

import pytest

from mtsearch.experiments import joint_readings as jr
from mtsearch.experiments import readings_study as rs
from mtsearch.experiments import sensitivity as sens
from mtsearch.experiments.grids import PAPER
from mtsearch.paper import load_paper

PAPER_ROW = load_paper().tables["table3"].row({"omega2": 0.95}).values


def _specs(name, study):
    return [s.key for s in sens.reading_cell(PAPER, name, "screen", study=study).specs]


def test_the_factorial_has_36_distinct_cells_in_the_plans_order():
    names = [r.name for r in jr.FACTORIAL]
    assert len(names) == len(set(names)) == 2 * 2 * 3 * 3
    assert names[0] == "argmax+greedy+raw+clip" and names[1] == "argmax+greedy+raw+once"
    assert names[-1] == "sample+sampled+standardised+reflect"
    specs = jr.screen_specs(PAPER)
    assert len({s.key for s in specs}) == len(specs) == 36 * 3
    assert {s.seed for s in specs} == {0, 1, 2}
    assert {s.algo_config["episodes"] for s in specs} == {2_000}


@pytest.mark.parametrize(
    ("stage1", "cell"),
    [
        ("default", "argmax+greedy+raw+clip"),
        ("s1-onpolicy", "sample+greedy+raw+clip"),
        ("s2-eval-sample", "argmax+sampled+raw+clip"),
        ("s5-centred", "argmax+greedy+centred+clip"),
        ("s6-once", "argmax+greedy+raw+once"),
        ("s6-reflect", "argmax+greedy+raw+reflect"),
    ],
)
def test_a_cell_stage_1_ran_is_the_same_runs(stage1, cell):
    assert _specs(cell, jr.STUDY) == _specs(stage1, rs.STUDY)


def test_a_joint_cell_sets_every_factor():
    spec = sens.reading_cell(PAPER, "sample+sampled+standardised+reflect", "screen", study=jr.STUDY)
    cfg, env = spec.specs[0].algo_config, spec.specs[0].env
    assert cfg["preference_action"] == "sample" and cfg["log_prob"] == "behaviour"
    assert cfg["eval_action"] == "sample" and cfg["returns"] == "standardised"
    assert env.boundary == "reflect"


def _rec(reading, succ):
    where = {**sens.TABLE3, "reading": reading, "stage": "screen"}
    t = PAPER_ROW["avg_tgt"]
    return {"where": where, "paper": {"succ": {"per_seed": succ}, "avg_tgt": {"per_seed": [t]}}}


def test_the_cells_crossed_with_s3_and_s4_are_the_nearest_ties_to_the_earlier():
    s = PAPER_ROW["succ"]
    names = [r.name for r in jr.FACTORIAL]
    # D = (s - succ) / 100: the later cells nearer, two pairs tied.
    recs = [_rec(n, [s - 50 + i]) for i, n in enumerate(names)]
    recs[35] = _rec(names[35], [s - 50 + 34])  # ties with cell 34, comes later
    recs.append(_rec("s1-logp", [s]))  # a stage-1 reading: not a factorial cell
    assert jr.nearest(recs) == tuple(names[i] for i in (34, 35, 33, 32, 31, 30))
