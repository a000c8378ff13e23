"""`mtsearch show --curves RUN`: a run's per-episode statistics as a PNG, live or stored."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from core_fakes import run_main
from matplotlib.image import imread

from mtsearch.algos.training_log import TrainingLog, log_path
from mtsearch.experiments.curves import RunCurves, moving_average, plot_run_curves
from mtsearch.runs import RunStore

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def _stored_run(tmp_path, capsys) -> str:
    """One fake run of 5 episodes, seed 0, 4 targets: episode e finds e % 5 targets."""
    argv = ["train", "--algo", "fake", "--runs-dir", str(tmp_path), "--episodes", "5"]
    code, _, err = run_main([*argv, "--n-targets", "4"], capsys)
    assert code == 0, err
    (path,) = RunStore(tmp_path).paths()
    return path.stem.rsplit("-", 1)[1]


def _one_line_error(code, out, err, *parts):
    assert code == 1 and out == "" and err.count("\n") == 1, err
    assert err.startswith("mtsearch show: error: argument RUN_OR_DIR: "), err
    for part in parts:
        assert part in err, err


def test_a_stored_run_by_key_prefix_name_or_file(tmp_path, capsys, fake, monkeypatch):
    key = _stored_run(tmp_path, capsys)
    png = tmp_path / "out" / "c.png"
    code, out, err = run_main(
        ["show", "--curves", key[:5], "--runs-dir", str(tmp_path), "--out", str(png)], capsys
    )
    assert code == 0, err
    assert png.read_bytes()[:8] == PNG
    lines = out.splitlines()
    assert lines[0].startswith(f"wrote {png} (fake-{key}, from ") and lines[0].endswith(".json)")
    # The fake's last episode (4) finds 4 of 4 targets: reward 10·4 − 50, length 100.
    assert lines[1] == "episode 4: reward=-10 targets_found=4 length=100"
    monkeypatch.chdir(tmp_path)
    for run in (f"fake-{key[:3]}", str(tmp_path / f"fake-{key}.json")):
        code, out, err = run_main(["show", "--curves", run, "--runs-dir", str(tmp_path)], capsys)
        assert code == 0 and out.startswith(f"wrote {key}-curves.png "), err
        assert (tmp_path / f"{key}-curves.png").read_bytes()[:8] == PNG


def test_a_run_still_training_is_read_from_its_live_log(tmp_path, capsys, fake):
    key = _stored_run(tmp_path, capsys)
    columns = ["reward", "targets_found", "grad_norm"]
    with TrainingLog(tmp_path / "partial", [key, "f" * 16], columns) as log:
        log.write(
            0,
            {
                "reward": np.array([[1.5, 2.5, 3.5], [0.0, 0.0, 0.0]]),
                "targets_found": np.array([[0, 1, 2], [0, 0, 0]]),
                "grad_norm": np.array([[0.25, np.nan, 0.125], [1.0, 1.0, 1.0]]),
            },
        )
    png = tmp_path / "live.png"
    argv = ["show", "--curves", key, "--runs-dir", str(tmp_path), "--out", str(png)]
    code, out, err = run_main(argv, capsys)
    assert code == 0, err
    assert f"from {log_path(tmp_path / 'partial', key)})" in out
    assert out.splitlines()[1] == "episode 2: reward=3.5 targets_found=2 grad_norm=0.125"
    # A run with a training log and no stored file yet is found by its key alone.
    code, out, err = run_main([*argv[:2], "fff", *argv[3:]], capsys)
    assert code == 0 and "episode 2: reward=0 targets_found=0 grad_norm=1" in out, err


def test_errors_are_one_line_naming_the_argument(tmp_path, capsys, fake):
    key = _stored_run(tmp_path, capsys)
    logs = tmp_path / "partial" / "logs"
    logs.mkdir(parents=True)
    (logs / f"{key[:2]}00000000000000.csv").write_text("episode,reward\n0,1\n")
    base = ["--runs-dir", str(tmp_path), "--out", str(tmp_path / "x.png")]
    _one_line_error(*run_main(["show", "--curves", "nokey", *base], capsys), "no run 'nokey'")
    _one_line_error(*run_main(["show", "--curves", key[:2], *base], capsys), "ambiguous", key)
    (logs / "abc.csv").write_text("episode,reward\n0,1\n1,oops\n")
    _one_line_error(*run_main(["show", "--curves", "abc", *base], capsys), "line 3")
    (logs / "abd.csv").write_text("episode,reward\n")
    _one_line_error(*run_main(["show", "--curves", "abd", *base], capsys), "no episodes yet")
    _one_line_error(*run_main(["show", "--curves", str(tmp_path), *base], capsys), "a folder")
    missing = str(tmp_path / "gone.json")
    _one_line_error(*run_main(["show", "--curves", missing, *base], capsys), "no such run")
    assert not (tmp_path / "x.png").exists()
    code, _, err = run_main(["show", str(tmp_path), "--out", "x.png"], capsys)
    assert code == 2 and "argument --out: only with --curves" in err


def test_a_real_run_trained_by_the_cli(tmp_path, capsys):
    argv = ["train", "--algo", "reinforce-ap", "--episodes", "3", "--max-steps", "10"]
    argv += ["--checkpoints", "2", "--final-episodes", "1", "--n-targets", "2"]
    code, _, err = run_main([*argv, "--runs-dir", str(tmp_path)], capsys)
    assert code == 0, err
    result = next(RunStore(tmp_path).iter_results())
    png = tmp_path / "c.png"
    show = [sys.executable, "-m", "mtsearch", "show", "--curves", "reinforce-ap"]
    show += ["--runs-dir", str(tmp_path), "--out", str(png)]
    done = subprocess.run(show, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    last = done.stdout.splitlines()[1]
    assert last.startswith(f"episode 2: reward={result.curves['reward'][-1]:.6g} ")
    assert f"grad_norm={result.curves['grad_norm'][-1]:.6g}" in last
    assert png.read_bytes()[:8] == PNG
    done = subprocess.run([*show[:5], "zzz", *show[6:]], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith("mtsearch show: error: argument RUN_OR_DIR: no run 'zzz'")


def test_one_panel_per_statistic(tmp_path):
    columns = {"episode": np.arange(4), **{c: np.arange(4.0) for c in "abcd"}}
    path = plot_run_curves(RunCurves("k", "k", tmp_path, columns), tmp_path / "p.png")
    height, width = imread(path).shape[:2]
    assert (width, height) == (round(4.2 * 3 * 110), round(3.0 * 2 * 110))  # 3 per row, 2 rows


def test_moving_average_skips_non_finite_values():
    values = np.array([1.0, np.nan, 3.0, 5.0, np.inf, np.nan, np.nan])
    np.testing.assert_allclose(moving_average(values, 2), [1.0, 1.0, 3.0, 4.0, 5.0, np.nan, np.nan])
    np.testing.assert_allclose(moving_average(np.arange(4.0), 3), [0.0, 0.5, 1.0, 2.0])
