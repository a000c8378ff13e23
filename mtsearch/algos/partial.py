"""Partial-task files: a population's trainer state at its last checkpoint, so a killed task
resumes where it was instead of starting over.

A task (the runs one trainer call trains together) is named by a hash of its members' sorted
identities (RunSpec keys), so any later call with the same members finds its file. Every array
of a partial file is per run (leading axis = the task's runs, in the order of the `members`
list stored with it); loading reorders them to the caller's member order.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mtsearch.runs import _atomic_write, typed_episodes

PARTIAL_DIR = "partial"  # under a run store's root
CHECKPOINT_EVERY = 250  # training episodes between writes (≈ 1.5 min for 25 paper-scale runs)
_META = "__meta__"


def checkpoint_arrays(
    ckpt: dict[str, list[np.ndarray]], k: int, n_checkpoints: int
) -> dict[str, np.ndarray]:
    """The paper-protocol episodes played so far (key -> one [K] column per checkpoint done)
    as partial-file arrays "checkpoint.<key>" [K, n_checkpoints], later columns zero."""
    out = {}
    for key, cols in ckpt.items():
        arr = typed_episodes({key: np.zeros((k, n_checkpoints))})[key]
        for c, col in enumerate(cols):
            arr[:, c] = col
        out[f"checkpoint.{key}"] = arr
    return out


def checkpoint_columns(
    arrays: dict[str, np.ndarray], keys: Sequence[str], done: int
) -> dict[str, list[np.ndarray]]:
    """The inverse of `checkpoint_arrays` for the first `done` checkpoints."""
    return {key: [arrays[f"checkpoint.{key}"][:, c].copy() for c in range(done)] for key in keys}


class TrainingDiverged(ValueError):
    """A run's gradient norm became non-finite; `runs` are their indices in the population.
    The task's last partial state is kept, so it can be inspected or resumed."""

    def __init__(self, runs: list[int], message: str = "") -> None:
        super().__init__(message or f"non-finite gradient norm in runs {runs}")
        self.runs = runs


class PartialStateError(ValueError):
    """A partial file that is corrupt or belongs to other runs or another trainer version."""


def task_id(members: Sequence[str]) -> str:
    """Name of the task with these member identities (order does not matter)."""
    text = "\n".join(sorted(str(m) for m in members))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def partial_path(checkpoint_dir: str | os.PathLike[str], members: Sequence[str]) -> Path:
    return Path(checkpoint_dir) / f"{task_id(members)}.npz"


def buffer_dir(checkpoint_dir: str | os.PathLike[str], members: Sequence[str]) -> Path:
    """Folder of a task's large resumable state (replay buffers), never committed."""
    return Path(checkpoint_dir) / f"{task_id(members)}.buffer"


def buffered_partial_path(checkpoint_dir: str | os.PathLike[str], members: Sequence[str]) -> Path:
    """Partial file of a task that also keeps a buffer folder: named after that folder, so git
    ignores both (the file cannot resume without the folder, which stays on its machine)."""
    return Path(checkpoint_dir) / f"{task_id(members)}.buffer.npz"


class PartialTask(NamedTuple):
    """What a partial file's header says of its task."""

    members: list[str]
    episode: int  # training episodes done
    wall_s: float  # training wall seconds so far


_READ_ERRORS = (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile)


def _read(path: Path, with_arrays: bool) -> tuple[Any, dict[str, np.ndarray]]:
    """(header, arrays) of a partial file; arrays stay unread unless asked for."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data[_META][()]))
        arrays = {n: data[n] for n in data.files if n != _META} if with_arrays else {}
    return header, arrays


def partial_tasks(checkpoint_dir: str | os.PathLike[str]) -> list[PartialTask]:
    """The task of each partial file under checkpoint_dir, so a planner can keep those tasks
    whole and a report can show their progress. A file whose header cannot be read is left
    out here: the trainer that meets it raises PartialStateError naming it."""
    found = []
    for path in sorted(Path(checkpoint_dir).glob("*.npz")):
        try:
            header, _ = _read(path, with_arrays=False)
            members = header["members"]
            task = PartialTask(
                [str(m) for m in members],
                int(header.get("episode", 0)),
                float(header.get("wall_s", 0.0)),
            )
        except _READ_ERRORS:
            continue
        if isinstance(members, list) and path.name.startswith(task_id(members)):
            found.append(task)
    return found


def discard_partial(checkpoint_dir: str | os.PathLike[str], members: Sequence[str]) -> None:
    """Remove a task's partial files, buffer folder and training logs (once its results,
    curves included, are safe elsewhere); none is fine."""
    from mtsearch.algos.training_log import discard_logs

    partial_path(checkpoint_dir, members).unlink(missing_ok=True)
    buffered_partial_path(checkpoint_dir, members).unlink(missing_ok=True)
    shutil.rmtree(buffer_dir(checkpoint_dir, members), ignore_errors=True)
    discard_logs(checkpoint_dir, members)


def save_partial(
    path: Path,
    trainer: str,
    version: int,
    members: Sequence[str],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
) -> None:
    """Write the state atomically (temp file in the same folder, fsync, rename)."""
    header = {"trainer": trainer, "version": version, "members": list(members), **meta}
    buf = io.BytesIO()
    np.savez(buf, **{_META: np.array(json.dumps(header, sort_keys=True))}, **arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, buf.getvalue())


def load_partial(
    path: Path,
    trainer: str,
    version: int,
    members: Sequence[str],
    template: dict[str, np.ndarray],
) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """(meta, arrays) of the partial file at `path`, rows in `members` order; None if there is
    none. Arrays must match `template` in names, shapes and dtypes. Anything else raises
    PartialStateError naming the file (it is never silently trained over)."""
    if not path.exists():
        return None

    def bad(why: str) -> PartialStateError:
        return PartialStateError(
            f"{path}: {why}; this partial file cannot resume the task (remove it to start the "
            "task over)"
        )

    try:
        header, arrays = _read(path, with_arrays=True)
    except _READ_ERRORS as err:
        raise bad(f"corrupt or not a partial file ({type(err).__name__}: {err})") from err
    if not isinstance(header, dict):
        raise bad("corrupt header")
    if header.get("trainer") != trainer or header.get("version") != version:
        raise bad(
            f"written by trainer {header.get('trainer')!r} version {header.get('version')!r}, "
            f"expected {trainer!r} version {version}"
        )
    stored = header.get("members")
    if not isinstance(stored, list) or sorted(stored) != sorted(members):
        raise bad(f"its runs {stored!r} are not this task's runs {sorted(members)!r}")
    rows = np.array([stored.index(m) for m in members], dtype=np.int64)
    if set(arrays) != set(template):
        raise bad(f"holds arrays {sorted(arrays)}, expected {sorted(template)}")
    for name, want in template.items():
        got = arrays[name]
        if got.shape != want.shape or got.dtype != want.dtype:
            raise bad(
                f"array {name!r} is {got.dtype}{list(got.shape)}, "
                f"expected {want.dtype}{list(want.shape)}"
            )
        arrays[name] = np.ascontiguousarray(got[rows])
    meta = {k: v for k, v in header.items() if k not in ("trainer", "version", "members")}
    return meta, arrays
