"""SPEC §6 bands, ordering and threshold claims, deviations, and tests/test_paper_bands.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments import bands
from mtsearch.experiments.bands import (
    CANNOT_JUDGE,
    NOT_REPRODUCED,
    REPRODUCED,
    band,
    check_claim,
    check_value,
    difference_ci,
    load_deviations,
    make_lookup,
)
from mtsearch.paper import load_paper

PAPER = load_paper()


def _stat(mean, lo=None, hi=None, per_seed=None):
    return {
        "mean": mean,
        "lo_seeds": mean if lo is None else lo,
        "hi_seeds": mean if hi is None else hi,
        "per_seed": per_seed if per_seed is not None else [mean, mean],
    }


def test_band_widens_a_narrow_ci_to_the_spec_minimum():
    assert band(_stat(50.0, 48.0, 52.0), "succ", 15) == (40.0, 60.0)
    assert band(_stat(50.0, 48.0, 52.0), "rate_tgt", 15) == (40.0, 60.0)
    assert band(_stat(12.0, 11.9, 12.1), "avg_tgt", 15) == pytest.approx((10.5, 13.5))
    assert band(_stat(1.0), "avg_tgt", 3) == pytest.approx((0.7, 1.3))


def test_band_keeps_a_wide_ci():
    assert band(_stat(50.0, 30.0, 75.0), "succ", 15) == (30.0, 75.0)
    with pytest.raises(ValueError, match="avg_rew"):
        band(_stat(1.0), "avg_rew", 15)


def test_value_check_inside_and_outside():
    row = PAPER.tables["table3"].row({"omega2": 0.95})  # succ 69.41
    assert check_value(row, "succ", _stat(60.0), "5.2.1").verdict == REPRODUCED  # band [50, 70]
    out = check_value(row, "succ", _stat(59.0), "5.2.1")  # band [49, 69]
    assert out.verdict == NOT_REPRODUCED and out.ci == [49.0, 69.0]
    assert check_value(row, "succ", None, "5.2.1").verdict == CANNOT_JUDGE
    assert check_value(row, "succ", {"mean": None}, "5.2.1").verdict == CANNOT_JUDGE
    assert out.id == "table3[algo=reinforce-ap,n_agents=3,n_targets=15,omega2=0.95].succ"


def test_difference_ci_of_constant_groups_is_exact():
    d, lo, hi = difference_ci([5.0, 5.0, 5.0], [3.0, 3.0])
    assert (d, lo, hi) == (2.0, 2.0, 2.0)
    # a = {0, 4}: resampled means 0, 2, 4 -> differences -2.5, -0.5, 1.5
    d, lo, hi = difference_ci([0.0, 4.0], [2.5, 2.5])
    assert d == -0.5 and lo == -2.5 and hi == 1.5


def _lookup(values):
    """values: omega2 -> per-seed list, for table3 (distributed) cells of §5.2.1."""
    cells = [
        {
            "where": {
                "algo": "reinforce-ap",
                "start": "distributed",
                "n_agents": 3,
                "n_targets": 15,
                "omega2": w,
            },
            "paper": {
                m: _stat(sum(v) / len(v), min(v), max(v), v) for m in ("succ", "avg_tgt", "J_star")
            },
        }
        for w, v in values.items()
    ]
    return make_lookup({"5.2.1": cells})


def test_best_claim_three_verdicts():
    claim = PAPER.claim("5.2.1-best-distributed-succ")  # 0.95 beats 0.80, 0.85, 0.90, 1.00
    others = {0.80: [10.0, 10.0], 0.85: [20.0, 20.0], 0.90: [30.0, 30.0], 1.00: [40.0, 40.0]}
    assert check_claim(claim, _lookup({**others, 0.95: [50.0, 50.0]})).verdict == REPRODUCED
    lost = check_claim(claim, _lookup({**others, 0.95: [35.0, 35.0]}))
    assert lost.verdict == NOT_REPRODUCED and "omega2=1.0" in lost.detail
    unsure = check_claim(claim, _lookup({**others, 0.95: [20.0, 58.0]}))  # mean 39 < 40
    assert unsure.verdict == CANNOT_JUDGE


def test_missing_cell_cannot_be_judged():
    claim = PAPER.claim("5.2.1-best-distributed-succ")
    res = check_claim(claim, _lookup({0.95: [50.0, 50.0]}))
    assert res.verdict == CANNOT_JUDGE and "no runs" in res.detail
    res = check_claim(claim, _lookup({0.95: [50.0, 50.0], 1.00: [40.0, 40.0]}))
    assert res.verdict == CANNOT_JUDGE and "no runs" in res.detail  # holds so far
    # one pair already against the paper refutes the whole ordering, runs missing or not
    res = check_claim(claim, _lookup({0.95: [35.0, 35.0], 1.00: [40.0, 40.0]}))
    assert res.verdict == NOT_REPRODUCED and "3 more not run yet" in res.detail
    assert res.ours == [-5.0]


def test_pair_with_a_key_only_one_side_has():
    claim = PAPER.claim("5.4-maven-last-avg-tgt")  # REINFORCE's selector alone has omega2
    per_seed = {"reinforce-ap": [8.0, 8.0], "maven": [9.0, 9.0]}  # others [13, 14]
    cells = []
    for sel in {bands._name(s): s for pair in claim.pairs for s in pair}.values():
        v = per_seed.get(sel["algo"], [13.0, 14.0])
        cells.append({"where": dict(sel), "paper": {"avg_tgt": _stat(sum(v) / 2, *v, v)}})
    res = check_claim(claim, make_lookup({"5.4": cells}))
    assert res.verdict == NOT_REPRODUCED
    assert res.detail.startswith("algo=reinforce-ap,omega2=0.95 - algo=maven (at n_agents=3")


def test_threshold_claim():
    claim = PAPER.claim("5.2.3-at-15-succ-above-60")

    def lk(mean, agents=(3, 5)):
        cells = [
            {
                "where": {
                    "algo": "reinforce-ap",
                    "start": "distributed",
                    "omega2": 0.95,
                    "n_agents": n,
                    "n_targets": 15,
                },
                "paper": {"succ": _stat(mean)},
            }
            for n in agents
        ]
        return make_lookup({"5.2.3": cells})

    assert check_claim(claim, lk(65.0)).verdict == REPRODUCED
    assert check_claim(claim, lk(55.0)).verdict == CANNOT_JUDGE  # band [45, 65] reaches past 60
    assert check_claim(claim, lk(45.0)).verdict == NOT_REPRODUCED  # band [35, 55]
    half = check_claim(claim, lk(45.0, agents=(3,)))  # the 5-agent row not run yet
    assert half.verdict == NOT_REPRODUCED and "1 more not run yet" in half.detail
    assert check_claim(claim, lk(65.0, agents=(3,))).verdict == CANNOT_JUDGE


def test_qualitative_claims_cannot_be_judged_with_their_reason():
    res = check_claim(PAPER.claim("5.2.2-gap-widens"), make_lookup({}))
    assert res.verdict == CANNOT_JUDGE and "no numbers" in res.detail


def test_avg_time_claims_use_episode_length():
    assert bands.our_metric("avg_time") == "avg_time_steps"
    assert bands.our_metric("succ") == "succ"


def test_lookup_is_per_section_and_rejects_ambiguity():
    where = {
        "algo": "reinforce-ap",
        "start": "distributed",
        "n_agents": 3,
        "n_targets": 15,
        "omega2": 0.95,
    }
    lk = make_lookup(
        {
            "5.2.1": [{"where": where, "paper": {"succ": _stat(1.0)}}],
            "5.2.3": [{"where": where, "paper": {"succ": _stat(2.0)}}],
        }
    )
    assert lk("5.2.1", {"omega2": 0.95}, "succ")["mean"] == 1.0
    assert lk("5.2.3", {"omega2": 0.95}, "succ")["mean"] == 2.0
    assert lk("5.4", {"omega2": 0.95}, "succ") is None
    twice = make_lookup({"5.2.1": [{"where": where, "paper": {}}, {"where": where, "paper": {}}]})
    with pytest.raises(ValueError, match="matches 2 cells"):
        twice("5.2.1", {"omega2": 0.95}, "succ")


def test_deviations_file_validation(tmp_path):
    assert load_deviations(tmp_path / "none.json") == {}
    path = tmp_path / "d.json"
    rec = {"claim": "x", "paper": 1, "ours": 2, "ci": [1, 3], "reason": "r", "evidence": "e"}
    path.write_text(json.dumps([rec]))
    assert load_deviations(path)["x"]["reason"] == "r"
    for bad, msg in [
        ({k: v for k, v in rec.items() if k != "evidence"}, "lacks"),
        ({**rec, "reason": " "}, "needs a reason"),
        ({**rec, "extra": 1}, "unknown key"),
    ]:
        path.write_text(json.dumps([bad]))
        with pytest.raises(bands.DeviationsError, match=msg):
            load_deviations(path)
    path.write_text(json.dumps([rec, rec]))
    with pytest.raises(bands.DeviationsError, match="twice"):
        load_deviations(path)
    path.write_text("{}")
    with pytest.raises(bands.DeviationsError, match="list"):
        load_deviations(path)


def test_committed_deviations_file_is_valid():
    load_deviations(REPO_ROOT / "results" / "deviations.json")


# --- tests/test_paper_bands.py against a fabricated results folder ----------------------


def _fabricate(results_dir, shifts, profile="paper"):
    """§5.2.1 metrics.json whose cells sit on the paper's values, moved by `shifts`."""
    cells = []
    for tid in ("table2", "table3"):
        for row in PAPER.tables[tid].rows:
            stats = {}
            for m in ("succ", "avg_tgt", "J_star"):
                v = row.values[m] + shifts.get((tid, row.where["omega2"], m), 0.0)
                stats[m] = _stat(v)
            cells.append({"where": row.where, "paper": stats, "final": stats})
    (results_dir / "5.2.1").mkdir(parents=True)
    body = {"section": "5.2.1", "profile": profile, "cells": cells, "checks": []}
    (results_dir / "5.2.1" / "metrics.json").write_text(json.dumps(body))


def _outcomes(results_dir):
    xml = results_dir / "junit.xml"
    env = {**os.environ, "MTSEARCH_RESULTS_DIR": str(results_dir)}
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            f"--junitxml={xml}",
            str(REPO_ROOT / "tests" / "test_paper_bands.py"),
        ],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    out = {}
    for case in ET.parse(xml).getroot().iter("testcase"):
        name = case.get("name")
        kinds = [child.tag for child in case]
        if "skipped" in kinds:
            xfail = case.find("skipped").get("type") == "pytest.xfail"
            out[name] = "xfail" if xfail else "skipped"
        elif "failure" in kinds or "error" in kinds:
            out[name] = "failed"
        else:
            out[name] = "passed"
    return out


@pytest.mark.slow
def test_band_tests_pass_fail_and_strict_xfail(tmp_path):
    t2 = PAPER.tables["table2"]
    succ_080 = bands.value_check_id(t2.row({"omega2": 0.80}), "succ")
    succ_085 = bands.value_check_id(t2.row({"omega2": 0.85}), "succ")
    tgt_090 = bands.value_check_id(t2.row({"omega2": 0.90}), "avg_tgt")
    succ_095 = bands.value_check_id(t2.row({"omega2": 0.95}), "succ")
    _fabricate(tmp_path, {("table2", 0.80, "succ"): 50.0, ("table2", 0.90, "avg_tgt"): 5.0})
    rec = {"paper": 0, "ours": 0, "ci": [0, 0], "reason": "fabricated", "evidence": "this test"}
    (tmp_path / "deviations.json").write_text(
        json.dumps([{**rec, "claim": succ_080}, {**rec, "claim": succ_085}])
    )
    out = _outcomes(tmp_path)
    name = "test_paper_value_or_claim_within_our_band[{}]"
    assert out[name.format(succ_095)] == "passed"  # on the paper's value
    assert out[name.format(tgt_090)] == "failed"  # out of band, not recorded
    assert out[name.format(succ_080)] == "xfail"  # out of band, recorded
    assert out[name.format(succ_085)] == "failed"  # recorded but back in band: strict XPASS
    table4 = [k for k in out if "table4" in k]
    assert table4 and all(out[k] == "skipped" for k in table4)  # §5.2.3 has no results


@pytest.mark.slow
def test_band_tests_ignore_quick_profile_results(tmp_path):
    _fabricate(tmp_path, {}, profile="quick")
    out = _outcomes(tmp_path)
    values = [k for k in out if k.startswith("test_paper_value")]
    assert values and all(out[k] == "skipped" for k in values)
