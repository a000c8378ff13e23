"""Shared parts of the resume tests: a stand-in for a kill, and the check that a
killed-and-resumed run equals the straight one."""

from __future__ import annotations

import numpy as np

from mtsearch.algos import get_algorithm

GROUPS = ("curves", "checkpoints", "final_episodes", "trajectory", "weights")


class Kill(KeyboardInterrupt):
    """Stands for the process being killed."""


def kill_after(calls: int):
    """A progress callback that kills the trainer at its `calls`-th report."""
    seen = []

    def progress(n):
        seen.append(n)
        if len(seen) == calls:
            raise Kill

    return progress


def train_by_spec(specs, folder=None, progress=None, every: int | None = None) -> dict:
    """Each spec's RunResult from training `specs` as one population; with a folder, resumable
    there, saving every `every` episodes."""
    resume = {} if folder is None else {"checkpoint_dir": folder, "checkpoint_every": every}
    results = get_algorithm(specs[0].algo).train(specs, progress=progress, **resume)
    return {r.spec: r for r in results}


def assert_same_run(a, b) -> None:
    """Every stored array and metric of two RunResults equal, timings aside."""
    for group in GROUPS:
        assert set(getattr(a, group)) == set(getattr(b, group)), group
        for key, v in getattr(a, group).items():
            if key != "wall_ms":  # timing, not a result
                np.testing.assert_array_equal(getattr(b, group)[key], v, err_msg=f"{group}/{key}")
    for protocol, values in a.metrics.items():
        for key, v in values.items():
            if key != "avg_time_ms":
                assert np.array_equal(b.metrics[protocol][key], v, equal_nan=True), key
