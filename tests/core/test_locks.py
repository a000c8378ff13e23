"""File locks: one holder at a time, named to the others, and none left by a dead holder."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import mtsearch.locks as locks
from mtsearch.locks import FileLock, LockSet, LockTaken

ROOT = Path(__file__).resolve().parents[2]


def hold_in_child(path: Path) -> subprocess.Popen:
    """A process that takes the lock, says so and waits to be killed."""
    code = textwrap.dedent(
        f"""
        import time
        from mtsearch.locks import FileLock
        FileLock({str(path)!r}).acquire()
        print("held", flush=True)
        time.sleep(120)
        """
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert child.stdout.readline() == "held\n"
    return child


def test_a_lock_held_by_another_process_names_it_and_dies_with_it(tmp_path):
    path = tmp_path / "locks" / "run.lock"
    child = hold_in_child(path)
    try:
        with pytest.raises(LockTaken) as taken:
            FileLock(path).acquire()
        assert taken.value.holder.startswith(f"pid {child.pid} on ")
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert path.exists()  # a killed holder cannot remove its file ...
    lock = FileLock(path)
    lock.acquire()  # ... but holds nothing
    assert path.read_text().startswith(f"pid {os.getpid()} ")
    lock.release()
    assert not path.exists()


def test_a_second_open_in_one_process_is_refused_too(tmp_path):
    first = FileLock(tmp_path / "a.lock")
    first.acquire()
    with pytest.raises(LockTaken):
        FileLock(tmp_path / "a.lock").acquire()
    first.release()
    first.release()  # letting go twice is nothing
    FileLock(tmp_path / "a.lock").acquire()


def test_a_lock_set_takes_all_or_none(tmp_path):
    held = FileLock(tmp_path / "b.lock")
    held.acquire()
    with pytest.raises(LockTaken, match="b.lock"):
        LockSet([tmp_path / "a.lock", tmp_path / "b.lock", tmp_path / "c.lock"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.lock"]  # a let go, c never taken
    held.release()
    with LockSet([tmp_path / "a.lock", tmp_path / "b.lock"]):
        assert sorted(p.name for p in tmp_path.iterdir()) == ["a.lock", "b.lock"]
    assert list(tmp_path.iterdir()) == []


def test_a_file_removed_between_open_and_lock_is_not_the_lock(tmp_path, monkeypatch):
    path = tmp_path / "run.lock"
    real = locks.fcntl.flock
    swapped = []

    def holder_lets_go_first(fd, op):
        # Another holder released (removed the file) and a third opened a new one, just
        # before this flock: the descriptor locked here is no longer the file at the path.
        if not swapped:
            swapped.append(os.fstat(fd).st_ino)
            path.unlink()
            path.write_text("")
        real(fd, op)

    monkeypatch.setattr(locks.fcntl, "flock", holder_lets_go_first)
    lock = FileLock(path)
    lock.acquire()
    assert swapped and os.path.samestat(os.fstat(lock.fd), os.stat(path))
    lock.release()
