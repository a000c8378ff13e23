"""python -m mtsearch reproduce: trains, runs the notebook, writes timings and report, resumes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mtsearch.checkout import REPO_ROOT


def _reproduce(results_dir, *extra):
    cmd = [
        sys.executable,
        "-m",
        "mtsearch",
        "reproduce",
        "--profile",
        "quick",
        "--section",
        "5.3",
        "--seeds",
        "1",
        "--workers",
        "1",
        "--results-dir",
        str(results_dir),
        *extra,
    ]
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_reproduce_one_section_then_resume(tmp_path):
    first = _reproduce(tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "2 runs to train" in first.stdout
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert set(timings) == {"5.3"}
    t = timings["5.3"]
    assert t["runs"] == 2 and t["runs_trained"] == 2 and t["episodes"] == 20
    assert t["total_s"] == pytest.approx(t["train_s"] + t["notebook_s"])
    assert (tmp_path / "notebooks" / "05_3_trajectories.ipynb").exists()
    assert (tmp_path / "5.3" / "figures" / "fig13.gif").exists()
    report = (tmp_path / "REPORT.md").read_text()
    assert "Profile **quick**" in report and "## §5.3" in report
    assert "5.3-centralized-finds-all" in first.stdout  # the terminal summary
    stored = sorted(p.name for p in (tmp_path / "runs").iterdir())
    second = _reproduce(tmp_path)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "0 runs to train" in second.stdout
    # the rerun trained nothing, so the section keeps the training time of the first call
    again = json.loads((tmp_path / "timings.json").read_text())["5.3"]
    assert again["runs_trained"] == 2 and again["train_s"] == t["train_s"]
    assert again["total_s"] == pytest.approx(again["train_s"] + again["notebook_s"])
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == stored


def test_a_failing_notebook_keeps_the_training_timings(tmp_path, monkeypatch):
    from mtsearch import cli
    from mtsearch.experiments import reproduce

    monkeypatch.setattr(reproduce, "run_specs", lambda specs, *a, **k: list(specs))

    def fail(*_a, **_k):
        raise RuntimeError("notebook cell failed")

    monkeypatch.setattr(reproduce, "execute_notebook", fail)
    argv = ["reproduce", "--profile", "quick", "--section", "5.3", "--seeds", "1"]
    with pytest.raises(RuntimeError, match="notebook cell failed"):
        cli.main([*argv, "--workers", "1", "--results-dir", str(tmp_path)])
    t = json.loads((tmp_path / "timings.json").read_text())["5.3"]
    assert (t["runs"], t["runs_trained"]) == (2, 2) and "in_progress" not in t
    assert t["train_s"] > 0 and t["notebook_s"] == 0.0


def test_bad_flags_are_argparse_errors(tmp_path):
    for flags, needle in [
        (["--section", "5.9"], "--section: invalid choice"),
        (["--workers", "0"], "--workers: '0' is invalid"),
        (["--device", "tpu"], "--device: 'tpu' is invalid"),
        (["--scheduler", "localhost:8786"], "--scheduler: 'localhost:8786' is invalid"),
        (["--algos", "qmix,qmixx"], "--algos: 'qmix,qmixx' is invalid: allowed a comma list"),
    ]:
        res = _reproduce(tmp_path, *flags)
        assert res.returncode == 2 and needle in res.stderr, res.stderr


def test_paths_written_into_notebooks_are_repo_relative(tmp_path):
    from mtsearch.experiments.reproduce import NOTEBOOK_DIR, repo_relative

    assert repo_relative(REPO_ROOT / "results" / "quick", NOTEBOOK_DIR) == "../results/quick"
    assert (
        repo_relative(NOTEBOOK_DIR / "05_3_trajectories.ipynb")
        == "notebooks/05_3_trajectories.ipynb"
    )
    assert repo_relative(tmp_path) == str(tmp_path.resolve())  # outside the checkout: kept


@pytest.mark.slow
def test_reproduce_some_algorithms_leaves_the_other_cells_not_run(tmp_path):
    res = _reproduce(tmp_path, "--section", "5.4", "--algos", "random")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "1 runs to train" in res.stdout
    assert [p.name.split("-")[0] for p in (tmp_path / "runs").glob("*.json")] == ["random"]
    metrics = json.loads((tmp_path / "5.4" / "metrics.json").read_text())
    assert [c["where"]["algo"] for c in metrics["cells"]] == ["random"]
    assert len(metrics["not_run"]) == 9 and not any("random" in c for c in metrics["not_run"])
    verdicts = {c["id"]: c["verdict"] for c in metrics["checks"]}
    assert verdicts["5.4-qmix-second-rate"] == "cannot be judged"
    t = json.loads((tmp_path / "timings.json").read_text())["5.4"]
    assert (t["runs"], t["runs_stored"], t["runs_trained"]) == (10, 1, 1)
    assert "**Not trained yet**" in (tmp_path / "REPORT.md").read_text()


def test_corrupt_timings_file_is_one_clear_error(tmp_path):
    (tmp_path / "timings.json").write_text('{"5.3": {"train_s": 1.0}')  # cut short
    res = _reproduce(tmp_path)
    assert res.returncode == 1
    assert "timings.json: not a readable timings file" in res.stderr
    assert "Traceback" not in res.stderr
    (tmp_path / "timings.json").write_text("[1, 2]")
    res = _reproduce(tmp_path)
    assert res.returncode == 1 and "not a timings file" in res.stderr


def test_a_training_call_records_its_time_while_it_runs(tmp_path, monkeypatch):
    from mtsearch.experiments import reproduce

    path = tmp_path / "timings.json"
    path.write_text(json.dumps({"5.3": {"train_s": 10.0, "notebook_s": 2.0}, "5.4": {"x": 1}}))
    monkeypatch.setattr(reproduce, "TICK_S", 0.0)
    seen = []
    base = reproduce.read_timings(path)["5.3"]
    clock = reproduce._TrainClock(
        path, "5.3", base["train_s"], reproduce.time.perf_counter() - 5.0, seen.append
    )
    # A notebook-only call stores newer counts while this one trains: the tick keeps them.
    path.write_text(json.dumps({"5.3": {**base, "runs_stored": 7}, "5.4": {"x": 1}}))
    clock.progress(3)
    got = reproduce.read_timings(path)
    assert seen == [3] and got["5.4"] == {"x": 1}  # other sections kept
    entry = got["5.3"]
    assert entry["in_progress"] is True and 15.0 <= entry["train_s"] < 60.0
    assert entry["runs_stored"] == 7
    assert entry["total_s"] == pytest.approx(entry["train_s"] + 2.0)
    monkeypatch.setattr(reproduce, "TICK_S", 3600.0)
    clock.progress(1)  # within the tick: nothing written
    assert reproduce.read_timings(path)["5.3"] == entry


@pytest.mark.slow
def test_reproduce_section_3_runs_its_notebook_only(tmp_path):
    res = _reproduce(tmp_path, "--section", "3")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "0 runs to train" in res.stdout and not (tmp_path / "runs").exists()
    assert (tmp_path / "notebooks" / "03_model.ipynb").exists()
    assert (tmp_path / "03_model" / "figures" / "odor_avoidance.png").stat().st_size > 5000
    t = json.loads((tmp_path / "timings.json").read_text())["3"]
    assert t["notebook_s"] > 0 and t["total_s"] == t["notebook_s"] and "runs" not in t
    report = (tmp_path / "REPORT.md").read_text()
    assert "[notebooks/03_model.ipynb](notebooks/03_model.ipynb)" in report
    assert "[odor_avoidance](03_model/figures/odor_avoidance.png)" in report
    assert "not executed yet (`make reproduce SECTION=4`)" in report


@pytest.mark.slow
def test_reproduce_section_beyond_trains_its_grid_and_reports_it(tmp_path):
    refs = ["--algos", "random,sweep-cover,sweep-cycle"]  # the references only: seconds
    cmd = [sys.executable, "-m", "mtsearch", "reproduce", "--profile", "quick", "--section"]
    cmd += ["beyond", "--seeds", "1", "--workers", "1", "--results-dir", str(tmp_path), *refs]
    done = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "24 runs to train" in done.stdout  # 8 conditions x 3 references x 1 seed
    data = json.loads((tmp_path / "beyond" / "metrics.json").read_text())
    assert len(data["cells"]) == 24 and len(data["not_run"]) == 32
    assert (tmp_path / "notebooks" / "06_beyond.ipynb").exists()
    report = (tmp_path / "REPORT.md").read_text()
    assert "## Beyond the paper: moving targets and obstacles" in report
    assert "32 of 56 cells not trained yet" in report
    assert json.loads((tmp_path / "timings.json").read_text())["beyond"]["runs_trained"] == 24
