"""make bench: the env benchmark measures positive rates; the runner writes JSON and a table."""

import json

import pytest

from mtsearch import EnvConfig
from mtsearch.bench import __main__ as bench_main
from mtsearch.bench import env as bench_env


def test_rates_are_positive_and_kernel_beats_reference():
    cfg = EnvConfig()
    fast = bench_env.kernel_rate(cfg, 64, seconds=0.05)
    slow = bench_env.reference_rate(cfg, seconds=0.05)
    assert slow > 0 and fast > 10 * slow
    assert bench_env.kernel_rate(cfg, 64, seconds=0.05, threads=2) > 0  # wall clock: no ratio


def test_runner_writes_json_and_prints_rows(tmp_path, monkeypatch, capsys):
    fake = {"rows": [["thing/s", 1234567.0, "1/s"], ["ratio", 2.5, "x"]], "extra": 1}
    monkeypatch.setattr(bench_env, "run", lambda: fake)
    assert bench_main.main(["--out", str(tmp_path), "--only", "env"]) == 0
    assert json.loads((tmp_path / "env.json").read_text()) == fake
    out = capsys.readouterr().out
    assert "thing/s" in out and "1,234,567" in out and "2.5" in out


def test_run_reports_median_ratios_of_alternating_rounds(monkeypatch):
    monkeypatch.setattr(bench_env, "compile_seconds", lambda: (1.0, 0.5))
    res = bench_env.run(seconds=0.1, rounds=2)
    lo, hi = res["rounds"]["ratio_range_1024"]
    ratio = res["ratio"]["1024"]
    assert res["rounds"]["count"] == 2 and ratio == pytest.approx((lo + hi) / 2)  # median of 2
    assert res["all_cores"]["ratio"] > 0 and res["goal"]["met_ratio"] == (ratio >= 300)
    assert len(res["rows"]) == 11 + 2 * len(bench_env.BEYOND_CASES)
    assert set(res["beyond"]["step_time_ratio"]) == set(bench_env.BEYOND_CASES)


def test_beyond_step_time_ratio_is_the_paper_tasks_rate_over_the_cases(monkeypatch):
    """SPEC §7's cases beside the paper's task: a case at half the rate takes 2x the time."""

    def rate(config, n_batch, seconds, threads=1):
        return 100.0 if not config.beyond else (50.0 if config.n_obstacles else 80.0)

    monkeypatch.setattr(bench_env, "compile_seconds", lambda: (1.0, 0.5))
    monkeypatch.setattr(bench_env, "kernel_rate", rate)
    monkeypatch.setattr(bench_env, "reference_rate", lambda config, seconds: 1.0)
    beyond = bench_env.run(seconds=0.1, rounds=3)["beyond"]
    assert beyond["step_time_ratio"]["obstacles_8"] == 2.0
    assert beyond["step_time_ratio"]["drift"] == 1.25
    assert beyond["met"] is False and beyond["goal_step_time_ratio"] == 1.5
