"""A disk that fills up: files opened for writing under a folder fail with ENOSPC once a
number of writes have reached the disk, at flush (and at close, which flushes), as buffered
files on a full disk do."""

from __future__ import annotations

import errno
import os
import pathlib


class FullDisk:
    def __init__(self, folder: pathlib.Path, flushes: int) -> None:
        self.folder, self.left = folder, flushes

    def install(self, monkeypatch) -> None:
        real_open = pathlib.Path.open

        def open_(path, mode="r", *args, **kwargs):
            f = real_open(path, mode, *args, **kwargs)
            writing = any(m in mode for m in "wa+")
            return _Filling(f, self) if writing and path.is_relative_to(self.folder) else f

        monkeypatch.setattr(pathlib.Path, "open", open_)


class _Filling:
    def __init__(self, f, disk: FullDisk) -> None:
        self.f, self.disk, self.pending = f, disk, False

    def write(self, text: str) -> int:
        self.pending = True
        return self.f.write(text)

    def flush(self) -> None:
        if self.pending:
            if self.disk.left == 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self.disk.left -= 1
            self.pending = False
        self.f.flush()

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.f.close()
