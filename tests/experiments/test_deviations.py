import json

import pytest

from mtsearch.experiments.bands import CANNOT_JUDGE, NOT_REPRODUCED, REPRODUCED, Check
from mtsearch.experiments.deviations import main, new_records, refresh_numbers, revise_records


def _check(cid, verdict, section="5.2.1"):
    return Check(cid, "value", verdict, 69.41, 14.5, (4.5, 24.5), "detail", section)


def test_only_unrecorded_failures_of_the_asked_sections_are_added():
    checks = [
        _check("a", NOT_REPRODUCED),
        _check("b", REPRODUCED),
        _check("c", CANNOT_JUDGE),
        _check("d", NOT_REPRODUCED, section="5.4"),
        _check("e", NOT_REPRODUCED),
    ]
    added = new_records(checks, {"e": {}}, ["5.2.1"], "why", "runs x")
    assert [r["claim"] for r in added] == ["a"]
    assert added[0] == {
        "claim": "a",
        "paper": 69.41,
        "ours": 14.5,
        "ci": [4.5, 24.5],
        "reason": "why",
        "evidence": "runs x",
    }
    with pytest.raises(ValueError, match="--reason and --evidence"):
        new_records(checks, {}, ["5.2.1"], " ", "runs x")


def test_cli_without_results_records_nothing_and_keeps_old_records(tmp_path, capsys):
    old = {"claim": "x", "paper": 1, "ours": 2, "ci": [0, 3], "reason": "r", "evidence": "e"}
    (tmp_path / "deviations.json").write_text(json.dumps([old]))
    argv = ["--section", "5.2.1", "--reason", "r", "--evidence", "e"]
    assert main([*argv, "--results-dir", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "deviations.json").read_text()) == [old]
    assert "0 added, 0 revised, 0 refreshed, 1 recorded" in capsys.readouterr().out


def test_records_of_checks_still_failing_get_current_numbers():
    old = {"paper": 69.41, "ours": 10.0, "ci": [0, 20], "reason": "r", "evidence": "e"}
    recorded = {"a": dict(old), "b": dict(old), "c": dict(old)}
    checks = [_check("a", NOT_REPRODUCED), _check("b", REPRODUCED), _check("d", NOT_REPRODUCED)]
    assert refresh_numbers(checks, recorded) == 1
    assert recorded["a"] == {**old, "ours": 14.5, "ci": [4.5, 24.5]}
    assert recorded["b"] == recorded["c"] == old  # reproduces again / no check: left as is
    assert refresh_numbers(checks, recorded) == 0


def test_revise_rewrites_the_reasons_of_failing_records_of_the_section_only():
    old = {"paper": 69.41, "ours": 14.5, "ci": [4.5, 24.5], "reason": "r", "evidence": "e"}
    recorded = {cid: dict(old) for cid in "abcd"}
    checks = [
        _check("a", NOT_REPRODUCED),
        _check("b", REPRODUCED),
        _check("c", NOT_REPRODUCED, section="5.4"),
        _check("d", NOT_REPRODUCED),
    ]
    assert revise_records(checks, recorded, ["5.2.1"], [], "new", "runs y") == 2
    assert recorded["a"] == recorded["d"] == {**old, "reason": "new", "evidence": "runs y"}
    assert recorded["b"] == recorded["c"] == old  # reproduces again / other section
    assert revise_records(checks, recorded, ["5.2.1"], ["a"], "newer", "runs z") == 1
    assert recorded["a"]["reason"] == "newer" and recorded["d"]["reason"] == "new"
    with pytest.raises(ValueError, match="--claim zz has no record"):
        revise_records(checks, recorded, ["5.2.1"], ["zz"], "r", "e")
    with pytest.raises(ValueError, match="--reason and --evidence"):
        revise_records(checks, recorded, ["5.2.1"], [], "", "e")


def test_cli_claim_without_revise_is_one_clear_error(tmp_path, capsys):
    argv = ["--section", "5.2.1", "--reason", "r", "--evidence", "e", "--claim", "a"]
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--results-dir", str(tmp_path)])
    assert exit_.value.code == 2
    assert "--claim needs --revise" in capsys.readouterr().err
