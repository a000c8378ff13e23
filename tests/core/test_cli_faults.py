"""The command line on a real machine's faults: a second command on the same runs, SIGTERM,
a full disk, a closed output pipe. Each ends in one line (or none), keeping what is stored."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from core_fakes import run_main

from mtsearch.algos.partial import partial_tasks
from mtsearch.algos.training_log import log_path
from mtsearch.runs import RunStore
from tests.full_disk import FullDisk
from tests.resume_checks import assert_same_run

ROOT = Path(__file__).resolve().parents[2]
TRAIN = ["train", "--algo", "reinforce-ap", "--max-steps", "20", "--n-targets", "3"]
TRAIN += ["--checkpoints", "2", "--final-episodes", "2"]


def mtsearch(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mtsearch", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def wait_for(condition, what: str, timeout_s: float = 300.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.01)


def test_show_into_a_closed_pipe_ends_quietly_as_unix_tools_do():
    run = sorted((ROOT / "results" / "runs").glob("*.json"))[0]
    child = mtsearch("show", "--format", "json", str(run))
    child.stdout.close()  # the reader is gone before the first line is written
    err = child.stderr.read()
    assert child.wait(60) == 141 and err == ""


@pytest.mark.slow
def test_a_second_train_on_the_same_runs_waits_for_the_first_and_trains_nothing(tmp_path):
    argv = [*TRAIN, "--episodes", "30", "--seeds", "0-1", "--runs-dir", str(tmp_path)]
    first = mtsearch(*argv)

    def held() -> bool:
        return sum(p.read_text().startswith("pid ") for p in tmp_path.glob(".*.lock")) == 2

    wait_for(held, "the first command's locks")
    first.send_signal(signal.SIGSTOP)  # holds its runs until the second has looked
    try:
        second = mtsearch(*argv)
        line = second.stderr.readline()
        while "is being trained by" not in line:
            assert line, "the second command ended without saying the runs are taken"
            line = second.stderr.readline()
    finally:
        first.send_signal(signal.SIGCONT)
    assert f"is being trained by pid {first.pid} on " in line and "waiting for it" in line
    out1, err1 = first.communicate(timeout=300)
    out2, err2 = second.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert second.returncode == 0, err2
    assert "stored by another process meanwhile" in err2 and "saved reinforce-ap" not in out2
    assert "reinforce-ap (3x3, distributed): 2 runs, 1 config" in out2
    assert len(RunStore(tmp_path).paths()) == 2 and not list(tmp_path.glob(".*.lock"))


@pytest.mark.slow
def test_sigterm_stops_train_saving_its_state_and_the_same_command_finishes_it(tmp_path):
    argv = [*TRAIN, "--episodes", "200", "--seeds", "0-1"]
    stopped = tmp_path / "stopped"
    child = mtsearch(*argv, "--runs-dir", str(stopped))

    def trained_20() -> bool:
        rows = [len(p.read_text().splitlines()) - 1 for p in stopped.glob("partial/logs/*.csv")]
        return len(rows) == 2 and min(rows) >= 20

    wait_for(trained_20, "20 trained episodes")
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=300)
    assert child.returncode == 130 and "Traceback" not in err
    assert "interrupted: 0 of 2 new runs are stored" in err
    # No save was due before episode 250: this state is the one saved on the way out.
    (task,) = partial_tasks(stopped / "partial")
    assert 20 <= task.episode < 200 and not list(stopped.glob(".*.lock"))
    again = mtsearch(*argv, "--runs-dir", str(stopped))
    straight = mtsearch(*argv, "--runs-dir", str(tmp_path / "straight"))
    for child in (again, straight):
        assert child.wait(300) == 0, child.stderr.read()
    by_name = {r.spec.name: r for r in RunStore(tmp_path / "straight").iter_results()}
    resumed = list(RunStore(stopped).iter_results())
    assert len(resumed) == len(by_name) == 2
    for r in resumed:
        assert_same_run(by_name[r.spec.name], r)


@pytest.mark.slow
def test_sigterm_to_a_pool_driver_alone_saves_every_running_task(tmp_path):
    argv = [*TRAIN, "--episodes", "2000", "--seeds", "0-1", "--workers", "2"]
    child = mtsearch(*argv, "--runs-dir", str(tmp_path))

    def both_trained_20() -> bool:
        rows = [len(p.read_text().splitlines()) - 1 for p in tmp_path.glob("partial/logs/*.csv")]
        return len(rows) == 2 and min(rows) >= 20

    wait_for(both_trained_20, "20 trained episodes in both workers")
    child.send_signal(signal.SIGTERM)  # as `kill PID` or `docker stop`: the workers get none
    _, err = child.communicate(timeout=120)
    assert child.returncode == 130 and "Traceback" not in err
    tasks = partial_tasks(tmp_path / "partial")
    assert len(tasks) == 2 and all(20 <= t.episode < 2000 for t in tasks)
    assert RunStore(tmp_path).paths() == []


def test_a_full_disk_while_training_is_one_error_line_and_keeps_the_stored_runs(
    tmp_path, capsys, monkeypatch
):
    argv = [*TRAIN, "--episodes", "6", "--runs-dir", str(tmp_path)]
    assert run_main([*argv, "--seeds", "0"], capsys)[0] == 0
    stored = {p.name: p.read_bytes() for p in tmp_path.glob("reinforce-ap-*")}
    FullDisk(tmp_path / "partial" / "logs", 3).install(monkeypatch)  # header and 2 rows
    code, _, err = run_main([*argv, "--seeds", "0-1"], capsys)
    (new,) = (tmp_path / "partial" / "logs").glob("*.csv")  # seed 1's; seed 0 is stored
    assert code == 1
    assert [ln for ln in err.splitlines() if "error" in ln] == [
        f"mtsearch train: error: {log_path(tmp_path / 'partial', new.stem)}: cannot write (No "
        "space left on device); the finished runs and each task's last saved partial state "
        "are kept"
    ]
    assert {p.name: p.read_bytes() for p in tmp_path.glob("reinforce-ap-*")} == stored
