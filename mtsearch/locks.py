"""Exclusive locks, one file each, that end with the process holding them.

flock(2) on the open file: another process asking for it is refused at once (so is a second
open in the same process), and the OS drops the lock when its holder dies, however it dies;
a killed holder leaves only its file, which the next one takes over. A holder removes its file
when it lets go; `FileLock.acquire` checks that the file it locked is still the one at its
path, so a process that opened it just before the removal does not lock a dead file.
"""

from __future__ import annotations

import fcntl
import os
import socket
from collections.abc import Iterable
from pathlib import Path

HOLDER_BYTES = 200  # of the holder line read back for a message


class LockTaken(Exception):
    """Another process holds the lock; `holder` is what it wrote there ('pid N on HOST')."""

    def __init__(self, path: Path, holder: str) -> None:
        super().__init__(f"{path}: held by {holder or 'another process'}")
        self.path, self.holder = path, holder or "another process"


class FileLock:
    """The lock on one file path; acquire() never waits."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.fd: int | None = None

    def acquire(self) -> None:
        """Take the lock and write this process into its file, or raise LockTaken."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, HOLDER_BYTES, 0).decode("utf-8", "replace").strip()
                os.close(fd)
                raise LockTaken(self.path, holder) from None
            if _is_at(fd, self.path):
                break
            os.close(fd)  # its holder let go and removed it meanwhile: open the new file
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        self.fd = fd

    def release(self) -> None:
        """Let go (removing the file first, while still held); nothing when not held."""
        if self.fd is None:
            return
        self.path.unlink(missing_ok=True)
        os.close(self.fd)
        self.fd = None


def _is_at(fd: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fd), os.stat(path))
    except FileNotFoundError:
        return False


class LockSet:
    """Locks taken together: all of them or none; `release` (or leaving a with block) lets
    go of every one."""

    def __init__(self, paths: Iterable[str | os.PathLike[str]]) -> None:
        self.locks = [FileLock(p) for p in sorted({Path(p) for p in paths})]
        taken: list[FileLock] = []
        try:
            for lock in self.locks:
                lock.acquire()
                taken.append(lock)
        except BaseException:
            for lock in taken:
                lock.release()
            raise

    def release(self) -> None:
        for lock in self.locks:
            lock.release()

    def __enter__(self) -> LockSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
