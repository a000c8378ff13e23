"""Section outputs, tables, figures and REPORT.md on fake runs (no training)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from exp_fakes import fake_result
from PIL import Image

from mtsearch.algos.partial import partial_path, save_partial
from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments import conciseness, references
from mtsearch.experiments.grids import QUICK, section_cells
from mtsearch.experiments.report import build_report, write_report
from mtsearch.experiments.section import run_section
from mtsearch.runs import RunStore

TIMINGS = {
    "5.2.1": {
        "train_s": 7200.0,
        "notebook_s": 12.5,
        "runs": 50,
        "runs_stored": 50,
        "run_wall_s": 14400.0,
        "workers": 2,
    },
    "5.4": {"train_s": 1800.0, "runs": 3, "in_progress": True},
    "3": {"notebook_s": 4.0, "total_s": 4.0},  # notebook only, written last: listed first
}


def _fill(results_dir, section, seeds=2):
    store = RunStore(results_dir / "runs")
    for cell in section_cells(section, QUICK, seeds):
        for spec in cell.specs:
            if not store.has(spec):
                store.save(fake_result(spec))
    return store


@pytest.fixture(scope="module")
def fake_results(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    out = {}
    for sec in ("5.2.1", "5.2.2", "5.3"):
        _fill(root, sec)
        out[sec] = run_section(sec, "quick", results_dir=root, workers=1)
    return root, out


def test_metrics_json_holds_pooled_paper_protocol(fake_results):
    root, out = fake_results
    data = json.loads((root / "5.2.1" / "metrics.json").read_text())
    assert data["profile"] == "quick" and data["section"] == "5.2.1"
    assert len(data["cells"]) == 10
    cell = next(
        c
        for c in data["cells"]
        if c["where"]["omega2"] == 0.9 and c["where"]["start"] == "centralized"
    )
    runs = [fake_result(s) for s in out["5.2.1"].cell(cell["where"]).cell.specs]
    found = np.concatenate([r.checkpoints["targets_found"] for r in runs])
    assert cell["paper"]["succ"]["mean"] == pytest.approx(100 * np.mean(found == 15))
    assert cell["paper"]["avg_tgt"]["mean"] == pytest.approx(found.mean())
    final = np.concatenate([r.final_episodes["targets_found"] for r in runs])
    assert cell["final"]["avg_tgt"]["mean"] == pytest.approx(final.mean())
    ids = {c["id"] for c in data["checks"]}
    assert "5.2.1-best-distributed-succ" in ids
    assert (
        sum(1 for c in data["checks"] if c["kind"] == "value") == 2 * 5 * 2
    )  # 2 tables x 5 rows x (succ, avg_tgt)


def test_figures_are_written(fake_results):
    root, out = fake_results
    figs = {**out["5.2.1"].figures, **out["5.2.2"].figures, **out["5.3"].figures}
    for fid in ("fig8", "fig9", "fig10", "fig11_nt15", "fig13", "fig14"):
        with Image.open(figs[fid]) as im:
            assert im.size[0] > 300
    with Image.open(figs["fig13_gif"]) as gif:
        assert gif.n_frames > 5


def test_table_lines_show_ours_paper_and_verdict(fake_results):
    root, out = fake_results
    md = out["5.2.1"].markdown()
    rec = json.loads((root / "5.2.1" / "metrics.json").read_text())
    cell = next(
        c
        for c in rec["cells"]
        if c["where"]["omega2"] == 0.8 and c["where"]["start"] == "centralized"
    )
    succ = cell["paper"]["succ"]
    line = next(
        ln for ln in md.splitlines() if ln.startswith("| omega2=0.8 | succ |") and "14.51" in ln
    )
    assert f"{succ['mean']:.1f} [{succ['lo_seeds']:.1f}, {succ['hi_seeds']:.1f}]" in line
    verdict = "reproduced" if abs(succ["mean"] - 14.51) <= 10 else "not reproduced"
    assert f"| {'✅' if verdict == 'reproduced' else '❌'} {verdict} |" in line
    assert "| omega2=0.8 | avg_rew | " in md and "no band" in md
    assert "avg_time (avg_time_steps)" in md
    assert "**Claims**" in md


def test_report_covers_every_section(fake_results, tmp_path):
    root, out = fake_results
    dev = tmp_path / "deviations.json"
    rec = {
        "claim": "5.2.1-best-distributed-succ",
        "paper": 69.41,
        "ours": 1.0,
        "ci": [0, 2],
        "reason": "fake reason",
        "evidence": "fake evidence",
    }
    dev.write_text(json.dumps([rec]))
    text = build_report(root, "quick", timings=TIMINGS, deviations_path=dev)
    assert "Not the paper's budget" in text
    for title in ("§5.2.1", "§5.2.2", "§5.2.3", "§5.3", "§5.4"):
        assert f"## {title}" in text
    assert "Not run under this profile" in text  # 5.2.3 and 5.4
    assert "| 5.2.3 | – | – | – | not run under this profile" in text
    assert "recorded deviation [D1](#deviation-reasons)" in text
    assert (
        "| 5.2.1-best-distributed-succ | 69.41 | 1.00 | [0, 2] | [D1](#deviation-reasons) |" in text
    )
    assert "- **D1** (1 check): fake reason *Evidence:* fake evidence" in text
    assert "![fig8](5.2.1/figures/fig8.png)" in text
    assert "| 5.2.1 | 50 of 50 | 2.00 | 12.5 | 4.00 | 2 |" in text
    assert "| 5.4 | 3 | 0.50 (incl. an unfinished call) | 0.0 | — | — |" in text
    rows = [ln.split(" | ")[0] for ln in text.split("## Wall time")[1].splitlines()]
    assert [r for r in rows if r in ("| 3", "| 5.2.1", "| 5.4")] == ["| 3", "| 5.2.1", "| 5.4"]
    assert "| 3 | — | — | 4.0 | — | — |" in text
    assert "not executed yet (`make reproduce SECTION=3`)" in text
    counts = [
        c["verdict"]
        for s in ("5.2.1", "5.2.2", "5.3")
        for c in json.loads((root / s / "metrics.json").read_text())["checks"]
    ]
    line = next(ln for ln in text.splitlines() if ln.startswith("| all |"))
    expected = [counts.count(v) for v in ("reproduced", "not reproduced", "cannot be judged")]
    assert line == f"| all | {expected[0]} | {expected[1]} | {expected[2]} |  |"


def test_each_deviation_reason_is_stated_once_and_cited_by_id(fake_results, tmp_path):
    root, _ = fake_results
    long_a, long_b = "reason A " + "a" * 800, "reason B " + "b" * 800
    recs = [
        ("5.2.1-best-distributed-succ", long_a, "runs of A"),
        ("5.2.1-best-distributed-jstar", long_b, "runs of B"),
        ("5.2.1-best-centralized-succ", long_a, "runs of A"),
        ("table2[x].succ", long_a, "runs of A"),
    ]
    dev = tmp_path / "deviations.json"
    dev.write_text(
        json.dumps(
            [
                {"claim": c, "paper": 1.0, "ours": 0.123456, "ci": [0.0, 0.2468], "reason": r}
                | {"evidence": e}
                for c, r, e in recs
            ]
        )
    )
    text = build_report(root, "quick", deviations_path=dev)
    assert text.count(long_a) == 1 and text.count(long_b) == 1
    assert text.count("runs of A") == 1 and text.count("runs of B") == 1
    assert f"- **D1** (3 checks): {long_a} *Evidence:* runs of A" in text
    assert f"- **D2** (1 check): {long_b} *Evidence:* runs of B" in text
    for claim, reason, _ in recs:
        rid = "D1" if reason == long_a else "D2"
        row = f"| {claim} | 1.00 | 0.12 | [0.00, 0.25] | [{rid}](#deviation-reasons) |"
        assert row in text.splitlines()
    # the section's claim tables cite the id after the check's own detail
    section = text.split("## §5.2.1")[1].split("\n## ")[0]
    assert section.count("recorded deviation [D1](#deviation-reasons)") == 2
    assert section.count("recorded deviation [D2](#deviation-reasons)") == 1


def test_report_and_notebooks_name_the_paper_not_our_tracker(fake_results, tmp_path):
    root, _ = fake_results
    # a record keeps the claim text of its last refresh; the report shows today's
    stale = "(ours, issue 6; the paper ran no references) old text"
    rec = {"claim": references.CLAIM_ID, "paper": stale, "ours": [1.0], "ci": [[0.0, 2.0]]}
    dev = tmp_path / "deviations.json"
    dev.write_text(json.dumps([rec | {"reason": "r", "evidence": "e"}]))
    text = build_report(root, "quick", deviations_path=dev)
    assert "## The paper's claims beyond its tables" in text
    assert f"| {references.CLAIM_ID} | {references.CLAIM_TEXT} | [1.00] |" in text
    assert re.findall(r".{0,40}issue #?\d.{0,40}", text, flags=re.IGNORECASE) == []
    for nb in sorted((REPO_ROOT / "notebooks").glob("*.ipynb")):
        for cell in json.loads(nb.read_text())["cells"]:
            if cell["cell_type"] == "markdown":
                said = "".join(cell["source"])
                assert not re.search(r"issue #?\d", said, flags=re.IGNORECASE), nb.name


def test_paper_profile_report_has_no_quick_warning(fake_results, tmp_path):
    path = write_report(tmp_path, "paper")
    text = path.read_text()
    assert "Not the paper's budget" not in text
    assert text.count("Not run under this profile") == 5


def test_rerun_trains_nothing_and_reads_the_store(fake_results):
    root, out = fake_results
    # every run is stored, so the default trainer (real training) is never called
    res = run_section("5.3", "quick", results_dir=root, figures=False)
    assert res.train_s < 5.0
    runs = res.cell({"start": "centralized"}).runs
    best = res.cell({"start": "centralized"}).best_run()
    score = [
        (
            np.mean(r.final_episodes["targets_found"] == 15),
            np.mean(r.final_episodes["targets_found"]),
        )
        for r in runs
    ]
    assert best.spec.seed == runs[int(np.argmax([s[0] * 1000 + s[1] for s in score]))].spec.seed


def test_partly_trained_section_is_marked_in_the_summary(tmp_path):
    store = RunStore(tmp_path / "runs")
    cells = section_cells("5.4", QUICK, 2)
    for cell in cells:
        if cell.where["algo"] in ("random", "sweep"):
            for spec in cell.specs:
                store.save(fake_result(spec))
    # one cell's runs half-trained: its partial file's header says how far and how long
    qmix = next(c for c in cells if c.where["algo"] == "qmix")
    members = [s.key for s in qmix.specs]
    episodes = int(qmix.specs[0].algo_config["episodes"])
    done, wall_s = episodes // 4, 5400.0
    meta = {"episode": done, "wall_s": wall_s}
    save_partial(partial_path(tmp_path / "runs" / "partial", members), "t", 1, members, meta, {})
    res = run_section("5.4", "quick", results_dir=tmp_path, seeds=2, algos=["random", "sweep"])
    assert len(res.cells) == 2 and len(res.not_run) == len(cells) - 2
    assert list(res.training) == [qmix.id]
    text = build_report(tmp_path, "quick")
    untrained = f"{len(cells) - 2} of {len(cells)} cells not trained yet"
    summary = f"| 5.4 | 0 | 0 | {len(res.checks)} | partly run: {untrained}"
    assert f"{summary} (1 of them in training) |" in text
    assert "**Not trained yet**" in text and "`make reproduce SECTION=5.4` trains them" in text
    left_h = wall_s / done * (episodes - done) / 3600
    assert (
        f"`{qmix.id}` (training: 2 runs at episode {done:,} of {episodes:,}, 1.5 h so far, "
        f"about {left_h:.1f} h more at that rate)"
    ) in text
    vdn = next(c for c in cells if c.where["algo"] == "vdn")
    assert f"`{vdn.id}` (no saved progress)" in text
    # Fig. 16's measure is a statistics group of every cell, shown per algorithm in §5.4
    data = json.loads((tmp_path / "5.4" / "metrics.json").read_text())
    for cell in data["cells"]:
        share = cell[conciseness.GROUP][conciseness.METRIC]
        assert len(share["per_seed"]) == 2 and 0.0 <= share["mean"] <= 1.0
    (check,) = [c for c in data["checks"] if c["id"] == conciseness.CLAIM_ID]
    assert check["verdict"] == "cannot be judged" and "no runs for" in check["detail"]
    assert "**How concise each trajectory is**" in text
    assert "| random | " in text and "| sweep | " in text
