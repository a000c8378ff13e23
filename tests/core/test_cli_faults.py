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

from mtsearch.algos.training_log import log_path
from mtsearch.runs import RunStore
from tests.full_disk import FullDisk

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
