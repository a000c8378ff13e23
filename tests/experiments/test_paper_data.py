"""mtsearch/data/paper.json: loader validation, SPEC §3's J* check, claims on the paper's values."""

from __future__ import annotations

import copy
import json

import pytest

from mtsearch.experiments.bands import claim_holds_on_paper
from mtsearch.metrics import j_star
from mtsearch.paper import DEFAULT_PATH, PaperDataError, load_paper, parse_paper

RAW = json.loads(DEFAULT_PATH.read_text())
PAPER = load_paper()
ROWS = [(t.id, r) for t in PAPER.tables.values() for r in t.rows]


def test_tables_have_the_papers_row_counts():
    counts = {tid: len(t.rows) for tid, t in PAPER.tables.items()}
    assert counts == {"table2": 5, "table3": 5, "table4": 12, "table5": 6}


def test_spot_values_match_the_paper_text():
    # Values quoted in the running text of §5.2.1 and §5.4, independent of the tables.
    t2 = PAPER.tables["table2"].row({"omega2": 0.90}).values
    assert (t2["succ"], t2["J_star"]) == (32.94, 8.26)
    t3 = PAPER.tables["table3"].row({"omega2": 0.95}).values
    assert (t3["succ"], t3["avg_tgt"], t3["J_star"]) == (69.41, 13.77, 9.10)
    assert PAPER.tables["table5"].row({"algo": "qmix"}).values["rate_tgt"] == 85.77


@pytest.mark.parametrize("tid,row", ROWS, ids=[f"{t}-{r.label}" for t, r in ROWS])
def test_j_star_recomputed_from_avg_tgt_and_avg_rew(tid, row):
    v = row.values
    recomputed = j_star(v["avg_tgt"], v["avg_rew"] / 100.0, PAPER.omega1)
    off = abs(recomputed - v["J_star"])
    if tid == "table3" and row.where["omega2"] == 0.85:
        # SPEC §3: the one row the Eq. 10 reading misses, by about 0.07.
        assert off == pytest.approx(0.07, abs=0.01)
    else:
        assert off <= 0.01 + 1e-9


def test_success_rates_are_multiples_of_one_over_51_runs():
    # SPEC §3: each run scored at 51 checkpoints; the 3-run table (4) still holds a 5-run row.
    for t in PAPER.tables.values():
        for r in t.rows:
            counts = [51 * n for n in (3, 5)]
            assert any(
                abs(r.values["succ"] / 100 * c - round(r.values["succ"] / 100 * c)) < 0.02
                for c in counts
            ), (t.id, r.label)


def test_rate_tgt_is_avg_tgt_over_n_targets():
    for tid in ("table4", "table5"):
        for r in PAPER.tables[tid].rows:
            expected = 100 * r.values["avg_tgt"] / r.where["n_targets"]
            assert r.values["rate_tgt"] == pytest.approx(expected, abs=0.6), r.label


@pytest.mark.parametrize("claim", [c for c in PAPER.claims if c.checkable], ids=lambda c: c.id)
def test_claims_hold_on_the_papers_own_numbers(claim):
    held = claim_holds_on_paper(claim, PAPER)
    if held is None:
        assert claim.scope.startswith("fig"), "a table claim must be checkable on its table"
    else:
        assert held


def test_claim_pairs_expand_best_and_ranking():
    best = PAPER.claim("5.2.1-best-distributed-succ")
    assert len(best.pairs) == 4
    assert all(a["omega2"] == 0.95 and b["omega2"] != 0.95 for a, b in best.pairs)
    ranking = PAPER.claim("5.4-ranking-succ")
    assert len(ranking.pairs) == 15  # 6 algorithms, every ordered pair once
    worst = PAPER.claim("5.4-maven-last-avg-tgt")
    assert all(b["algo"] == "maven" for _, b in worst.pairs)


def _broken(mutate):
    data = copy.deepcopy(RAW)
    mutate(data)
    return data


@pytest.mark.parametrize(
    "mutate,message",
    [
        (lambda d: d.pop("claims"), "missing key 'claims'"),
        (lambda d: d["tables"]["table2"]["rows"][0].update(succ="x"), "table2.rows[0].succ"),
        (lambda d: d["tables"]["table2"]["rows"][0].update(succ=140.0), "percentage"),
        (lambda d: d["tables"]["table4"]["rows"][0].update(avg_tgt=3.0), "[0, N_T]"),
        (lambda d: d["tables"]["table2"]["rows"][1].update(omega2=0.80), "same cell"),
        (lambda d: d["tables"]["table2"]["rows"][0].pop("J_star"), "missing ['J_star']"),
        (lambda d: d["tables"]["table2"].update(section="9.9"), "section '9.9'"),
        (lambda d: d["claims"][0].update(kind="vibes"), "kind 'vibes'"),
        (lambda d: d["claims"][0].update(scope="table9"), "scope 'table9'"),
        (lambda d: d["claims"][0]["rows"].append({"omega2": 0.5}), "exactly one row"),
        (lambda d: d["claims"][1].update(id=d["claims"][0]["id"]), "duplicate id"),
        (lambda d: d["claims"][0].update(metric="speed"), "metric 'speed'"),
        (lambda d: d["tables"]["table5"]["rows"][0]["where"].update(lr=1.0), "selector field"),
        (lambda d: d["figures"]["fig13"].update(snapshots=[20, -1]), "fig13.snapshots"),
    ],
)
def test_malformed_data_names_the_entry(mutate, message):
    with pytest.raises(PaperDataError) as err:
        parse_paper(_broken(mutate), "paper.json")
    assert message in str(err.value)
    assert str(err.value).startswith("paper.json: ")


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(PaperDataError, match="not found"):
        load_paper(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(PaperDataError, match="not valid JSON"):
        load_paper(bad)
