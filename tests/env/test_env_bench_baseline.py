"""make bench's side-by-side rows: a baseline commit's step timed next to this tree's."""

import subprocess

import pytest

from mtsearch.bench import __main__ as bench_main
from mtsearch.bench import env as bench_env


def test_a_missing_commit_or_checkout_is_skipped_with_the_reason(tmp_path, monkeypatch):
    side = bench_env.side_by_side("0" * 40, seconds=0.1, rounds=1)
    assert side["skipped"].startswith("commit 0000000000")
    rows = bench_env._side_rows(side)
    assert rows == [[f"baseline {'0' * 40}", f"skipped: {side['skipped']}", ""]]
    monkeypatch.setattr(bench_env, "TREE", tmp_path)  # not a git checkout
    assert "is not the root of a git checkout" in bench_env.unpack_commit("HEAD", tmp_path / "o")


def test_unpack_commit_writes_the_package_of_the_commit(tmp_path):
    head = subprocess.run(
        ["git", "-C", str(bench_env.TREE), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if head.returncode != 0:
        pytest.skip("an installed copy: no commit to unpack")
    assert bench_env.unpack_commit(head.stdout.strip(), tmp_path) is None
    assert (tmp_path / "mtsearch" / "env" / "kernels.py").is_file()


def test_run_appends_the_side_by_side_rows(monkeypatch):
    monkeypatch.setattr(bench_env, "compile_seconds", lambda: (1.0, 0.5))
    side = {"commit": "abc", "skipped": "why"}
    monkeypatch.setattr(bench_env, "side_by_side", lambda commit, seconds, rounds: side)
    res = bench_env.run(seconds=0.05, rounds=1, baseline="abc")
    assert res["baseline"] == side and res["rows"][-1] == ["baseline abc", "skipped: why", ""]
    assert bench_env.run(seconds=0.05, rounds=1)["baseline"] is None


def test_runner_passes_the_baseline_to_modules_that_take_one(tmp_path, monkeypatch):
    seen = []

    def run(baseline=None):
        seen.append(baseline)
        return {"rows": []}

    monkeypatch.setattr(bench_env, "run", run)
    bench_main.main(["--out", str(tmp_path), "--only", "env"])
    bench_main.main(["--out", str(tmp_path), "--only", "env", "--baseline", ""])
    assert seen == [bench_main.BASELINE, None]
