"""README results block: paper vs ours from paper-profile metrics.json, between two markers."""

from __future__ import annotations

import json

import pytest

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments import readme
from mtsearch.experiments.readme import BEGIN, END, ReadmeError, replace_block
from mtsearch.experiments.reproduce import _update_readme

README = "# x\n\n## Results\n\n" + BEGIN + "\nold text\n" + END + "\n\nAfter the block.\n"


def _stat(mean, lo, hi):
    return {"mean": mean, "lo_seeds": lo, "hi_seeds": hi, "per_seed": [lo, hi]}


def _write_5_2_1(results_dir, profile="paper"):
    """Two cells of §5.2.1 and their verdicts, written as run_section would."""
    where = {"algo": "reinforce-ap", "n_agents": 3, "n_targets": 15}
    cells = [
        {
            "where": {**where, "start": "centralized", "omega2": 0.9},
            "paper": {"succ": _stat(30.0, 25.0, 35.0), "avg_tgt": _stat(12.5, 12.0, 13.0)},
        },
        {
            "where": {**where, "start": "distributed", "omega2": 0.95},
            "paper": {"succ": _stat(20.0, 15.0, 25.0), "avg_tgt": _stat(13.0, 12.5, 13.5)},
        },
    ]
    checks = [
        {"id": "table2[algo=reinforce-ap,n_agents=3,n_targets=15,omega2=0.9].succ"},
        {"id": "table2[algo=reinforce-ap,n_agents=3,n_targets=15,omega2=0.9].avg_tgt"},
        {"id": "table3[algo=reinforce-ap,n_agents=3,n_targets=15,omega2=0.95].succ"},
        {"id": "table3[algo=reinforce-ap,n_agents=3,n_targets=15,omega2=0.95].avg_tgt"},
    ]
    verdicts = ["reproduced", "reproduced", "not reproduced", "reproduced"]
    for c, v in zip(checks, verdicts, strict=True):
        c.update(kind="value", verdict=v)
    out = results_dir / "5.2.1"
    out.mkdir(parents=True)
    body = {"section": "5.2.1", "profile": profile, "cells": cells, "checks": checks}
    (out / "metrics.json").write_text(json.dumps(body))


def test_no_paper_results_writes_one_line_without_numbers(tmp_path):
    _write_5_2_1(tmp_path, profile="quick")  # quick results never reach the README
    block = readme.results_table(tmp_path, "results/REPORT.md")
    assert block.startswith("No paper-profile results yet")
    assert "\n" not in block and "[results/REPORT.md](results/REPORT.md)" in block
    assert not any(ch.isdigit() for ch in block.replace("REPORT", ""))


def test_table_rows_paper_vs_ours(tmp_path):
    _write_5_2_1(tmp_path)
    block = readme.results_table(tmp_path, "results/REPORT.md")
    rows = {ln.split(" | ")[0]: ln for ln in block.splitlines() if ln.startswith("| Table")}
    assert len(rows) == 9  # 3 headline rows of Tables 2-4 and every row of Table 5
    assert [r.split(": ")[1] for r in rows if r.startswith("| Table 5")] == [
        "Improved Reinforce",
        "QMIX",
        "IQL",
        "VDN",
        "QTRAN",
        "MAVEN",
    ]
    assert rows["| Table 5: MAVEN"].endswith("❔ cannot be judged (§5.4 not run yet) |")
    assert rows["| Table 2: omega2=0.9"] == (
        "| Table 2: omega2=0.9 | 32.94 | 30.0 [25.0, 35.0] | 13.01 | 12.50 [12.00, 13.00]"
        " | — | — | ✅ reproduced |"
    )
    assert rows["| Table 3: omega2=0.95"].endswith("| ❌ not reproduced (succ) |")
    assert "| 69.41 | 20.0 [15.0, 25.0] |" in rows["| Table 3: omega2=0.95"]
    t4 = rows["| Table 4: n_agents=5, n_targets=15"]
    assert t4.endswith("❔ cannot be judged (§5.2.3 not run yet) |")
    assert "| 62.09 | — | 13.78 | — | 91.85 | — |" in t4  # paper values, none of ours
    assert "[results/REPORT.md](results/REPORT.md)" in block


def test_marker_rewrite_is_idempotent_and_keeps_the_rest(tmp_path):
    _write_5_2_1(tmp_path)
    path = tmp_path / "README.md"
    path.write_text(README)
    readme.write_readme_results(path, tmp_path)
    once = path.read_text()
    readme.write_readme_results(path, tmp_path)
    assert path.read_text() == once
    assert once.startswith("# x\n\n## Results\n\n" + BEGIN + "\n| table row |")
    assert once.endswith(END + "\n\nAfter the block.\n") and "old text" not in once
    assert replace_block(replace_block(README, "a"), "a") == replace_block(README, "a")


@pytest.mark.parametrize(
    "text, needle",
    [
        ("# no markers\n", "exactly one <!-- results:begin --> and one <!-- results:end -->"),
        (BEGIN + "\n" + BEGIN + "\n" + END, "found 2 and 1"),
        (END + "\n" + BEGIN + "\n", "comes before"),
    ],
)
def test_readme_without_proper_markers_is_refused(tmp_path, text, needle):
    path = tmp_path / "README.md"
    path.write_text(text)
    with pytest.raises(ReadmeError, match="README") as err:
        readme.write_readme_results(path, tmp_path)
    assert needle in str(err.value)
    assert path.read_text() == text
    with pytest.raises(ReadmeError, match="no such README"):
        readme.write_readme_results(tmp_path / "missing.md", tmp_path)


def test_repo_readme_has_the_markers_once():
    text = (REPO_ROOT / "README.md").read_text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    results = text.index("## Results")
    assert results < text.index(BEGIN) < text.index(END) < text.index("##", results + 2)


def test_reproduce_updates_the_readme_only_for_results(tmp_path, capsys):
    before = (REPO_ROOT / "README.md").read_text()
    _update_readme(tmp_path.resolve())
    assert "README.md not updated" in capsys.readouterr().out
    assert (REPO_ROOT / "README.md").read_text() == before
