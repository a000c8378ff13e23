"""Per-episode training statistics as CSV files a user can read while a run trains.

One file per run, `<checkpoint_dir>/logs/<member>.csv`, header `episode,<columns>`, one row per
training episode, flushed on every write (`tail -f` works). A resumed run keeps the rows of the
episodes before its resume point and writes the rest again, so its file equals an uninterrupted
run's byte for byte. When TensorBoard is installed the same scalars also go to
`<checkpoint_dir>/logs/tensorboard/<member>/`.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import threading
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mtsearch.runs import WriteError, cannot_write
from mtsearch.validation import check_int, fail

LOG_DIR = "logs"
TENSORBOARD_DIR = "tensorboard"


class TrainingLogError(ValueError):
    """A training-log CSV that cannot be read."""


def log_path(checkpoint_dir: str | os.PathLike[str], member: str) -> Path:
    return Path(checkpoint_dir) / LOG_DIR / f"{member}.csv"


def discard_logs(checkpoint_dir: str | os.PathLike[str], members: Sequence[str]) -> None:
    """Remove these runs' CSVs and TensorBoard folders, and the log folders left empty."""
    logs = Path(checkpoint_dir) / LOG_DIR
    for member in members:
        log_path(checkpoint_dir, member).unlink(missing_ok=True)
        shutil.rmtree(logs / TENSORBOARD_DIR / member, ignore_errors=True)
    for folder in (logs / TENSORBOARD_DIR, logs):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


@functools.cache
def summary_writer_class() -> type | None:
    """torch's SummaryWriter when TensorBoard is importable, else None; decided once."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    # A broken optional install (e.g. a protobuf mismatch) must not stop training either.
    except Exception:
        return None
    _hush_board_threads()
    return SummaryWriter


def _hush_board_threads() -> None:
    """TensorBoard's writer thread prints a failed write (a full disk) as a traceback, and its
    writer raises that error again at the next flush, which `_named` makes one line naming
    the folder: the thread's copy is dropped."""
    previous = threading.excepthook

    def hook(args: threading.ExceptHookArgs) -> None:
        board = type(args.thread).__module__.startswith("tensorboard.")
        if not (board and isinstance(args.exc_value, OSError)):
            previous(args)

    threading.excepthook = hook


def _number(x: Any) -> str:
    # repr of a Python float is the shortest text that reads back to the same double.
    return str(int(x)) if isinstance(x, np.integer | np.bool_) else repr(float(x))


class TrainingLog:
    """CSV (and TensorBoard) writer for the runs `members` of one population."""

    def __init__(
        self,
        checkpoint_dir: str | os.PathLike[str],
        members: Sequence[str],
        columns: Sequence[str],
        first_episode: int = 0,
    ) -> None:
        self.members = [str(m) for m in members]
        self.columns = [str(c) for c in columns]
        if not self.members or len(set(self.members)) != len(self.members):
            fail("TrainingLog", "members", members, "a non-empty list of distinct run ids")
        if len(set(self.columns)) != len(self.columns) or "episode" in self.columns:
            fail("TrainingLog", "columns", columns, "distinct names other than 'episode'")
        check_int("TrainingLog", "first_episode", first_episode, 0)
        self.next_episode = first_episode
        self.header = ",".join(["episode", *self.columns]) + "\n"
        self.paths = [log_path(checkpoint_dir, m) for m in self.members]
        self.files: list[TextIO] = []
        self.boards: list[Any] = []
        self.board_dirs: list[Path] = []
        for path in self.paths:
            with _named(path):
                path.parent.mkdir(parents=True, exist_ok=True)
                self.files.append(self._open(path, first_episode))
        writer_cls = summary_writer_class()
        if writer_cls is not None:
            root = Path(checkpoint_dir) / LOG_DIR / TENSORBOARD_DIR
            # purge_step hides the killed run's events from the resume point on.
            purge = first_episode if first_episode > 0 else None
            self.board_dirs = [root / m for m in self.members]
            for folder in self.board_dirs:
                with _named(folder):
                    self.boards.append(writer_cls(str(folder), purge_step=purge))

    def _open(self, path: Path, first_episode: int) -> TextIO:
        keep = self._kept_bytes(path, first_episode) if first_episode > 0 else None
        if keep is not None:
            os.truncate(path, keep)
            return path.open("a", encoding="ascii", newline="")
        f = path.open("w", encoding="ascii", newline="")
        f.write(self.header)
        f.flush()
        return f

    def _kept_bytes(self, path: Path, first_episode: int) -> int | None:
        """Length of the file's header and rows 0 .. first_episode - 1, or None (and a
        warning) when the file is missing, unreadable, of other columns or lacks rows."""
        try:
            data = path.read_bytes()
        except OSError as e:
            warnings.warn(
                f"{path}: cannot resume the training log ({e}); starting it afresh", stacklevel=3
            )
            return None
        lines = data.splitlines(keepends=True)
        if not lines or lines[0].decode("ascii", "replace") != self.header:
            warnings.warn(f"{path}: not a log of these columns; starting it afresh", stacklevel=3)
            return None
        size, episode = len(lines[0]), 0
        while episode < first_episode and 1 + episode < len(lines):
            line = lines[1 + episode]
            fields = line.split(b",")
            complete = line.endswith(b"\n") and len(fields) == 1 + len(self.columns)
            if not complete or fields[0] != str(episode).encode():
                break
            size += len(line)
            episode += 1
        if episode < first_episode:
            warnings.warn(
                f"{path}: rows of episodes 0-{first_episode - 1} are not all there; "
                "starting the training log afresh",
                stacklevel=3,
            )
            return None
        return size

    def write(self, first_episode: int, values: Mapping[str, np.ndarray]) -> None:
        """Rows of E consecutive episodes from `first_episode`: every column [K] or [K, E]."""
        k = len(self.members)
        owner = "TrainingLog.write"
        if first_episode != self.next_episode:
            fail(owner, "first_episode", first_episode, f"the next episode, {self.next_episode}")
        for key in values:
            if key not in self.columns:
                fail(owner, "values", key, "the columns " + ", ".join(self.columns))
        arrays = {}
        for key in self.columns:
            if key not in values:
                fail(owner, f"values[{key!r}]", None, f"an array of shape [{k}] or [{k}, E]")
            a = np.asarray(values[key])
            a = a[:, None] if a.ndim == 1 else a
            if a.ndim != 2 or a.shape[0] != k:
                shape = list(np.shape(values[key]))
                fail(owner, f"values[{key!r}]", f"shape {shape}", f"shape [{k}] or [{k}, E]")
            arrays[key] = a
        e = {a.shape[1] for a in arrays.values()}
        if len(e) != 1:
            shapes = {key: list(a.shape) for key, a in arrays.items()}
            fail(owner, "values", shapes, f"one shape [{k}, E] for every column")
        n = e.pop()
        for r, (path, f) in enumerate(zip(self.paths, self.files, strict=True)):
            rows = (
                ",".join(
                    [str(first_episode + j)] + [_number(arrays[c][r, j]) for c in self.columns]
                )
                for j in range(n)
            )
            with _named(path):
                f.write("".join(row + "\n" for row in rows))
                f.flush()
        for r, (folder, board) in enumerate(zip(self.board_dirs, self.boards, strict=True)):
            for j in range(n):
                for c in self.columns:
                    board.add_scalar(c, float(arrays[c][r, j]), first_episode + j)
            with _named(folder):
                board.flush()
        self.next_episode = first_episode + n

    def close(self) -> None:
        """Close every file, then raise the first failure (a WriteError naming its file)."""
        failed: WriteError | None = None
        handles = [
            *zip(self.paths, self.files, strict=True),
            *zip(self.board_dirs, self.boards, strict=True),
        ]
        for where, handle in handles:
            try:
                with _named(where):
                    handle.close()
            except WriteError as err:
                failed = failed or err
        if failed is not None:
            raise failed

    def __enter__(self) -> TrainingLog:
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        try:
            self.close()
        except WriteError:
            # Closing flushes what is left, which fails again on a full disk: the error
            # already on its way names the cause once.
            if exc_type is None:
                raise


@contextlib.contextmanager
def _named(path: Path) -> Iterator[None]:
    """A failed write to `path` (a full disk) as one WriteError naming it."""
    try:
        yield
    except OSError as err:
        kept = "the finished runs and each task's last saved partial state are kept"
        raise cannot_write(path, err, kept) from None


def read_log(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Columns of a training-log CSV: episode int64, the others float64.

    An unterminated last line is a row still being written, and is left out.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as e:
        raise TrainingLogError(f"{path}: cannot read the training log ({e})") from None
    lines = text.split("\n")[:-1]  # the piece after the last newline is unfinished
    if not lines or lines[0].split(",")[0] != "episode":
        raise TrainingLogError(f"{path}: not a training log (no 'episode,...' header line)")
    names = lines[0].split(",")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        try:
            if len(fields) != len(names):
                raise ValueError(f"{len(fields)} fields, the header has {len(names)}")
            rows.append((int(fields[0]), [float(x) for x in fields[1:]]))
        except ValueError as e:
            raise TrainingLogError(f"{path}: line {n} is not a row of numbers ({e})") from None
    out = {"episode": np.array([r[0] for r in rows], dtype=np.int64)}
    values = np.array([r[1] for r in rows], dtype=np.float64).reshape(len(rows), len(names) - 1)
    out.update({name: values[:, i] for i, name in enumerate(names[1:])})
    return out
