"""The references (random, sweep) against every learner, and the headline claim index."""

from __future__ import annotations

from mtsearch.experiments import references
from mtsearch.experiments.bands import CANNOT_JUDGE, NOT_REPRODUCED, REPRODUCED, make_lookup
from mtsearch.experiments.report import HEADLINE_CLAIMS, headline_claims_markdown
from mtsearch.paper import load_paper

# per-seed paper-protocol values: REINFORCE best on succ / rate_tgt and fastest
VALUES = {
    "reinforce-ap": {"succ": [60, 62, 64], "rate_tgt": [90, 91, 92], "avg_time_steps": [50, 52]},
    "qmix": {"succ": [30, 32, 34], "rate_tgt": [80, 81, 82], "avg_time_steps": [90, 92]},
    "iql": {"succ": [20, 22, 24], "rate_tgt": [70, 71, 72], "avg_time_steps": [90, 92]},
    "vdn": {"succ": [20, 22, 24], "rate_tgt": [70, 71, 72], "avg_time_steps": [90, 92]},
    "qtran": {"succ": [20, 22, 24], "rate_tgt": [70, 71, 72], "avg_time_steps": [90, 92]},
    "maven": {"succ": [10, 12, 14], "rate_tgt": [60, 61, 62], "avg_time_steps": [90, 92]},
    "mappo": {"succ": [20, 22, 24], "rate_tgt": [70, 71, 72], "avg_time_steps": [90, 92]},
    "sweep": {"succ": [20, 22, 24], "rate_tgt": [85, 86, 87], "avg_time_steps": [200, 202]},
    "random": {"succ": [0, 1, 2], "rate_tgt": [10, 11, 12], "avg_time_steps": [400, 400]},
}


def _cells(values):
    return [
        {
            "where": {"algo": a, "start": "distributed", "n_agents": 3, "n_targets": 15},
            "paper": {m: {"mean": sum(v) / len(v), "per_seed": v} for m, v in per_metric.items()},
        }
        for a, per_metric in values.items()
    ]


def _check(values):
    return references.reference_check(make_lookup({"5.4": _cells(values)}))


def test_reference_claim_verdicts():
    assert _check(VALUES).verdict == REPRODUCED
    sweep_wins = {**VALUES, "sweep": {**VALUES["sweep"], "succ": [90, 92, 94]}}
    c = _check(sweep_wins)
    assert c.verdict == NOT_REPRODUCED and c.detail.startswith("succ: algo=reinforce-ap")
    no_sweep = {k: v for k, v in VALUES.items() if k != "sweep"}
    c = _check(no_sweep)
    assert c.verdict == CANNOT_JUDGE and "no runs for {'algo': 'sweep'}" in c.detail
    assert c.id == references.CLAIM_ID and c.section == "5.4"


def test_comparison_table_every_reference_against_every_learner():
    assert "cannot be judged: no runs of §5.4" in references.comparison_markdown(None)
    partial = _cells({k: v for k, v in VALUES.items() if k != "random"})
    md = references.comparison_markdown(partial)
    assert md.startswith("No runs yet for random.") and "| random |" not in md
    assert sum(ln.startswith("| sweep |") for ln in md.splitlines()) == 7
    refs_only = _cells({k: v for k, v in VALUES.items() if k in ("random", "sweep")})
    assert "cannot be judged: no runs for reinforce-ap" in references.comparison_markdown(refs_only)
    md = references.comparison_markdown(_cells(VALUES))
    rows = [ln for ln in md.splitlines()[2:]]
    assert len(rows) == 2 * 7  # 2 references x 7 learners
    # sweep - REINFORCE: succ 22 - 62 = -40, rate 86 - 91 = -5, steps 201 - 51 = +150
    line = next(r for r in rows if r.startswith("| sweep | reinforce-ap |"))
    succ, rate, steps = line.removesuffix(" |").split(" | ")[2:5]
    assert succ.startswith("-40.00 [") and succ.endswith("learner better")
    assert rate.startswith("-5.00 [") and rate.endswith("learner better")
    assert steps.startswith("+150.00 [") and steps.endswith("learner better")
    line = next(r for r in rows if r.startswith("| sweep | maven |"))
    assert "+10.00" in line and "reference better" in line


def test_headline_claim_index_names_real_claims():
    paper = load_paper()
    known = {c.id for c in paper.claims} | {references.CLAIM_ID}
    for _, section, ids in HEADLINE_CLAIMS:
        assert set(ids) <= known and all(i.startswith(section) for i in ids)
    checks = [
        {"id": "5.4-ranking-succ", "verdict": REPRODUCED},
        {"id": "5.4-reinforce-first-rate", "verdict": NOT_REPRODUCED},
        {"id": "5.4-qmix-second-succ", "verdict": REPRODUCED},
        {"id": "5.4-qmix-second-rate", "verdict": REPRODUCED},
    ]
    md = headline_claims_markdown(checks, {"5.4": {}})
    lines = {ln.split(" | ")[0]: ln for ln in md.splitlines()}
    assert (
        "❌ not reproduced" in lines["| improved REINFORCE first in Table 5 on succ and rate_tgt"]
    )
    assert "✅ reproduced" in lines["| QMIX second in Table 5"]
    assert "checks missing: 5.4-maven-last-avg-tgt" in lines["| MAVEN last in Table 5"]
    assert "❔ cannot be judged" in lines["| MAVEN last in Table 5"]
    assert "§5.2.1 not run under this profile" in lines["| ω₂ = 0.90 best centralized"]
