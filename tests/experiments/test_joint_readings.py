"""Stage 2 of the readings study: the factorial grid of docs/readings_study.md, that it shares
stage 1's runs where a cell is a stage-1 reading, the stages the store unlocks one by one, and
the factorial analysis on a known answer."""

from __future__ import annotations

import pytest
from exp_fakes import fake_result

from mtsearch.experiments import joint_readings as jr
from mtsearch.experiments import readings_study as rs
from mtsearch.experiments import sensitivity as sens
from mtsearch.experiments.grids import PAPER, QUICK
from mtsearch.paper import load_paper
from mtsearch.runs import RunStore

PAPER_ROW = load_paper().tables["table3"].row({"omega2": 0.95}).values
NAMES = [r.name for r in jr.FACTORIAL]


def _keys(cell):
    return [s.key for s in cell.specs]


def test_the_factorial_has_36_distinct_cells_in_the_plans_order():
    assert len(NAMES) == len(set(NAMES)) == 2 * 2 * 3 * 3
    assert NAMES[:2] == ["argmax+greedy+raw+clip", "argmax+greedy+raw+once"]
    assert NAMES[-1] == "sample+sampled+standardised+reflect"
    specs = [s for r in jr.FACTORIAL for s in jr.cell(PAPER, r, "screen").specs]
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
    joint = jr.cell(PAPER, jr.FACTORIAL[NAMES.index(cell)], "screen")
    assert _keys(joint) == _keys(sens.reading_cell(PAPER, stage1, "screen", study=rs.STUDY))


def test_a_joint_cell_sets_every_factor():
    spec = jr.cell(PAPER, jr.FACTORIAL[-1], "screen").specs[0]
    cfg = spec.algo_config
    assert cfg["preference_action"] == "sample" and cfg["log_prob"] == "behaviour"
    assert cfg["eval_action"] == "sample" and cfg["returns"] == "standardised"
    assert spec.env.boundary == "reflect"
    crossed = jr.crossed_reading(jr.FACTORIAL[-1], "s3s4")
    assert crossed.algo["eps_schedule"] == "decay" and crossed.algo["grad_clip"] is None
    assert crossed.env == {"boundary": "reflect"}


def _rec(reading, succ, avg_tgt=None):
    where = {**sens.TABLE3, "reading": reading, "stage": "screen"}
    tgt = [PAPER_ROW["avg_tgt"]] * len(succ) if avg_tgt is None else avg_tgt
    return {"where": where, "paper": {"succ": {"per_seed": succ}, "avg_tgt": {"per_seed": tgt}}}


def test_the_cells_crossed_with_s3_and_s4_are_the_nearest_ties_to_the_earlier():
    s = PAPER_ROW["succ"]
    # D = (s - succ) / 100: the later cells nearer, two pairs tied.
    recs = [_rec(n, [s - 50 + i]) for i, n in enumerate(NAMES)]
    recs[35] = _rec(NAMES[35], [s - 50 + 34])  # ties with cell 34, comes later
    recs.append(_rec("s1-logp", [s]))  # a stage-1 reading: not a factorial cell
    assert jr.nearest(recs) == tuple(NAMES[i] for i in (34, 35, 33, 32, 31, 30))


def test_effects_of_an_additive_model_with_one_interaction():
    # succ = 10, +20 at reflect, +5 at centred, +8 more where both; equal on every seed.
    recs = []
    for levels in jr.factorial_levels():
        reflect, centred = levels["S6"] == "reflect", levels["S5"] == "centred"
        succ = 10 + 20 * reflect + 5 * centred + 8 * (reflect and centred)
        recs.append(_rec(jr.cell_name(levels), [succ] * 3))
    effects = {e["effect"]: e for e in jr.factorial_effects(recs, n_boot=200)}
    assert len(effects) == 6 + 13  # six main effects, thirteen interaction contrasts
    assert effects["S6 reflect"]["succ"]["value"] == pytest.approx(20 + 8 / 3)
    assert effects["S5 centred"]["succ"]["value"] == pytest.approx(5 + 8 / 3)
    assert effects["S5 centred × S6 reflect"]["succ"]["value"] == pytest.approx(8)
    for name in ("S1 sample", "S2 sampled", "S5 standardised × S6 reflect", "S1 sample × S6 once"):
        assert effects[name]["succ"]["value"] == pytest.approx(0, abs=1e-9)
    e = effects["S6 reflect"]["succ"]
    assert e["lo"] == pytest.approx(e["value"]) and e["hi"] == pytest.approx(e["value"])
    # D of a cell is |succ − paper| / 100 here (avg_tgt on the paper's value).
    d = {
        n: abs(r["paper"]["succ"]["per_seed"][0] - PAPER_ROW["succ"]) / 100
        for n, r in zip(NAMES, recs, strict=True)
    }
    base = [n for n in NAMES if "reflect" not in n]
    top = [n for n in NAMES if "reflect" in n]
    want = sum(d[n] for n in top) / 12 - sum(d[n] for n in base if n.endswith("clip")) / 12
    assert effects["S6 reflect"]["D"]["value"] == pytest.approx(want)


def test_seed_noise_widens_the_intervals():
    recs = [_rec(n, [10.0, 30.0, 20.0]) for n in NAMES]
    effects = jr.factorial_effects(recs, n_boot=500)
    main = effects[0]["succ"]
    assert main["lo"] < main["value"] < main["hi"]


def test_the_stages_unlock_one_by_one_and_confirm_on_fresh_seeds(tmp_path):
    store = RunStore(tmp_path / "runs")

    def save(cells):
        for c in cells:
            for s in c.specs:
                reflect = s.env.boundary == "reflect"
                rate = 0.4 + 0.4 * reflect + 0.1 * (s.algo_config.get("returns", "raw") != "raw")
                store.save(fake_result(s, rate if s.algo != "random" else 0.3))

    assert len(jr.later_stages(QUICK, store)) == 1
    st = jr.stages(QUICK, store)
    assert st.crossed is None and len(st.factorial) == 36
    save(st.factorial)
    st = jr.stages(QUICK, store)
    assert len(st.parents) == 6 and set(st.parents) <= set(NAMES)
    assert [c.where["reading"] for c in st.crossed][:3] == [
        f"{st.parents[0]}+{x}" for x in ("s3", "s4", "s3s4")
    ]
    assert st.confirm is None and len(jr.later_stages(QUICK, store)) == 2
    save(st.crossed)
    st = jr.stages(QUICK, store)
    assert len(st.selected) == 3
    names = [c.where["reading"] for c in st.confirm]
    assert names[:4] == [*(f"{s}@fresh" for s in st.selected), f"{NAMES[0]}@fresh"]
    assert {s.seed for c in st.confirm for s in c.specs} == {100, 101}
    assert all(c.where["stage"] == "full" for c in st.confirm)
    refs = [c for c in st.confirm if c.reference]
    chosen = {sel.split("+")[3] for sel in st.selected}
    assert {c.specs[0].env.boundary for c in refs} == chosen
    assert all(s.algo == "random" for c in refs for s in c.specs)
    save(st.confirm)
    data = jr.build(QUICK, store)
    assert len(data["effects"]) == 19 and data["fresh_seeds"] == [100, 101]
    assert [r["reading"] for r in data["confirm"]] == names
    assert {b["reading"] for b in data["table3_band"]} == set(names[:4])
    assert data["second_reading"] in (None, *names[:3])
    held = jr.held(data)
    assert [h["reading"] for h in held] == list(st.selected)
    assert all(h["random_walk"] is not None and h["confirmed"] is not None for h in held)
    text = jr.markdown(data)
    assert "Factorial screen" in text and "Confirmed at the full budget" in text
    assert "Did the screen hold on fresh seeds" in text


def _summary_data(joint):
    return {
        "full": [{}],
        "reached": [],
        "budget": {"screen": {"episodes": 2000, "seeds": 3}},
        "joint": joint,
    }


def test_the_headline_line_follows_stage_2():
    row = {"reading": "argmax+greedy+centred+reflect", "score": 0.15, "succ": 54.2}
    far = {"reading": "argmax+greedy+raw+clip", "score": 0.63, "succ": 6.5}
    screened = rs.readings_summary(_summary_data({"factorial": [far, row], "confirm": []}))
    assert "argmax+greedy+centred+reflect, screens at succ 54.2 %" in screened
    assert "(2000 episodes × 3 seeds)" in screened and "the verdict is open" in screened
    fresh = {**row, "reading": "argmax+greedy+centred+reflect@fresh", "succ": 44.3}
    walk = {**row, "reading": "random-reflect@fresh", "succ": 34.9}
    confirmed = {
        "factorial": [far, row],
        "crossed": [],
        "selected": [row["reading"]],
        "confirm": [fresh, walk],
        "fresh_seeds": [100, 101],
        "second_reading": None,
    }
    line = rs.readings_summary(_summary_data(confirmed))
    assert "none of the three confirmed on fresh seeds reaches it" in line
    assert (
        "has succ 44.3 % (screened at 54.2 %), the random walk under the same edge 34.9 %" in line
    )
    reached = {**confirmed, "second_reading": "argmax+greedy+centred+reflect@fresh"}
    assert "reaches it on fresh seeds" in rs.readings_summary(_summary_data(reached))
    assert "not stored yet" in rs.readings_summary(_summary_data({}))


@pytest.mark.slow
def test_the_committed_factorial_is_rebuilt_from_the_stored_runs():
    """results/readings/metrics.json's stage 2 equals what the stored runs give again."""
    import json

    from mtsearch.checkout import REPO_ROOT

    results = REPO_ROOT / "results"
    committed = json.loads((results / "readings" / "metrics.json").read_text())["joint"]
    if not committed.get("factorial"):
        pytest.skip("no stage 2 runs committed")
    store = RunStore(results / "runs")
    rebuilt = jr.build(PAPER, store)
    for part in ("factorial", "crossed", "confirm", "parents", "selected", "second_reading"):
        assert rebuilt[part] == committed[part], part
    assert json.loads(json.dumps(rebuilt["effects"])) == committed["effects"]
    names = [r["reading"] for r in rebuilt["factorial"]]
    assert names == NAMES and all(r["score"] is not None for r in rebuilt["factorial"])
