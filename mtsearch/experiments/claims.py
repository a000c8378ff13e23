"""Which tasks this process may train now: those whose runs it could lock in the run store.

Two commands on one run store (two terminals, `make reproduce` started twice) share the work:
each trains the tasks it claims, says in one line which task another process is training,
and comes back to it once that process lets go; then only the runs it did not store train.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator, Sequence

from tqdm import tqdm

from mtsearch.locks import LockSet
from mtsearch.runs import RunSpec, RunStore, RunTaken

POLL_S = 2.0  # between two looks at tasks another process holds


class TaskClaims:
    """The tasks of one call, handed out claimed (their runs locked for this process)."""

    def __init__(self, store: RunStore, tasks: Sequence[Sequence[RunSpec]]) -> None:
        self.store = store
        self.waiting = [list(t) for t in tasks]
        self.told: set[tuple[str, ...]] = set()
        self.elsewhere: set[str] = set()  # keys of the runs another process stored meanwhile

    def __bool__(self) -> bool:
        return bool(self.waiting)

    def take(self) -> tuple[list[RunSpec], LockSet] | None:
        """The first waiting task whose runs this process could lock, less the runs stored
        meanwhile, with its locks (the caller releases them once the runs are stored); None
        while every waiting task is held by another process."""
        for task in list(self.waiting):
            try:
                claim = self.store.claim(task)
            except RunTaken as taken:
                self._say_once(task, f"{_names(task)}: {taken}; waiting for it, other tasks first")
                continue
            self.waiting.remove(task)
            left = [s for s in task if not self.store.has(s)]
            self.elsewhere.update(s.key for s in task if s not in left)
            if left:
                return left, claim
            claim.release()
            say(f"{_names(task)}: stored by another process meanwhile")
        return None

    def pause(self) -> None:
        """Wait a little before looking again at the tasks held elsewhere."""
        time.sleep(POLL_S)

    def in_turn(self) -> Iterator[tuple[list[RunSpec], LockSet]]:
        """Each task claimed in turn, waiting while every one left is held elsewhere."""
        while self.waiting:
            taken = self.take()
            if taken is None:
                self.pause()
            else:
                yield taken

    def _say_once(self, task: Sequence[RunSpec], text: str) -> None:
        key = tuple(s.key for s in task)
        if key not in self.told:
            self.told.add(key)
            say(text)


def say(text: str) -> None:
    """A line on stderr that leaves a progress bar whole."""
    tqdm.write(text, file=sys.stderr)


def _names(task: Sequence[RunSpec]) -> str:
    if len(task) == 1:
        return f"run {task[0].name}"
    return f"task of {len(task)} runs ({task[0].name}, ...)"
