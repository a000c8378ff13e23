"""Checkpoint and resume of a value-based population: a killed task resumes bit for bit,
replay buffer included (the ring wraps, and a kill between checkpoints is undone)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from mtsearch.algos import get_algorithm
from mtsearch.algos.partial import (
    PartialStateError,
    buffer_dir,
    buffered_partial_path,
    discard_partial,
)
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec
from tests.resume_checks import Kill, assert_same_run, train_by_spec

ENV = EnvConfig(n_agents=2, n_targets=3, max_steps=20)
# The ring (6 episodes) wraps long before the end; targets are copied every 5 episodes.
BUDGET = dict(
    episodes=24,
    buffer_size=6,
    batch_size=3,
    checkpoints=4,
    final_episodes=2,
    target_update_interval=5,
    epsilon_anneal_time=300,
)
CASES = {
    # algo → (algo config, checkpoint_every); MAVEN collects 2 episodes per step, so its
    # saves fall at 6, 10, 16, 20 (the first multiple of 2 at or past each multiple of 5).
    "qmix": (BUDGET, 4),
    "maven": ({**BUDGET, "envs_per_run": 2}, 5),
    "iql": ({**BUDGET, "game": "two-step"}, 4),
}


def _specs(algo):
    cfg = CASES[algo][0]
    return [RunSpec(algo, ENV, cfg, 3), RunSpec(algo, ENV, cfg, 4)]


def _kill_after(episodes):
    done = [0]

    def progress(n):
        done[0] += n // 2  # two runs
        if done[0] >= episodes:
            raise Kill

    return progress


def _train(specs, folder, progress=None):
    return train_by_spec(specs, folder, progress, CASES[specs[0].algo][1])


@functools.cache
def _straight(algo):
    """The uninterrupted runs (no checkpoint_dir: the buffer stays in memory)."""
    return train_by_spec(_specs(algo))


@pytest.mark.parametrize(
    ("algo", "kill_at", "saved_at"),
    [
        ("qmix", 8, 8),  # killed right after a save, the ring has wrapped
        ("qmix", 11, 8),  # killed between saves: episodes 8-10 overwrote ring slots
        ("maven", 14, 10),
        ("iql", 7, 4),  # a published game: no env RNG, the ring has wrapped
    ],
)
def test_killed_population_resumes_bit_for_bit(tmp_path, algo, kill_at, saved_at):
    specs = _specs(algo)
    with pytest.raises(Kill):
        _train(specs, tmp_path, _kill_after(kill_at))
    path = buffered_partial_path(tmp_path, [s.key for s in specs])
    with np.load(path) as data:
        assert f'"episode": {saved_at}' in str(data["__meta__"])  # the last save before the kill
    folder = buffer_dir(tmp_path, [s.key for s in specs])
    assert (folder / f"undo-{saved_at}.npz").exists()
    seen = []
    resumed = _train(specs[::-1], tmp_path, seen.append)  # rows are matched by run
    assert seen[0] == 2 * saved_at and sum(seen) == 2 * BUDGET["episodes"]
    for spec in specs:
        assert_same_run(_straight(algo)[spec], resumed[spec])
    assert path.exists() and not folder.exists()  # trained: the buffer is no longer needed
    discard_partial(tmp_path, [s.key for s in specs])
    assert list(tmp_path.iterdir()) == []


def test_resume_after_training_skips_training(tmp_path):
    specs = _specs("qmix")
    gen = get_algorithm("qmix").train(specs, checkpoint_dir=tmp_path)
    next(gen)  # trained, first run's final protocol done; then killed
    gen.close()
    seen = []
    resumed = _train(specs, tmp_path, seen.append)
    assert seen == [2 * BUDGET["episodes"]]
    for spec in specs:
        assert_same_run(_straight("qmix")[spec], resumed[spec])


def test_discard_removes_the_buffer_folder(tmp_path):
    specs = _specs("qmix")
    with pytest.raises(Kill):
        _train(specs, tmp_path, _kill_after(5))
    keys = [s.key for s in specs]
    assert buffered_partial_path(tmp_path, keys).exists() and buffer_dir(tmp_path, keys).is_dir()
    discard_partial(tmp_path, keys)
    assert list(tmp_path.iterdir()) == []


def test_corrupt_partial_and_buffer_are_clear_errors(tmp_path):
    specs = _specs("qmix")
    keys = [s.key for s in specs]
    with pytest.raises(Kill):
        _train(specs, tmp_path, _kill_after(5))
    folder = buffer_dir(tmp_path, keys)
    (folder / "undo-4.npz").unlink()
    with pytest.raises(PartialStateError, match="undo-4.npz: missing"):
        _train(specs, tmp_path)
    ring = folder / f"{keys[1]}.obs.npy"
    ring.write_bytes(b"not a ring")
    with pytest.raises(PartialStateError, match=f"{ring}: missing or not a ring file"):
        _train(specs, tmp_path)
    path = buffered_partial_path(tmp_path, keys)
    path.write_bytes(b"not a zip file")
    with pytest.raises(PartialStateError, match=f"{path}: corrupt"):
        _train(specs, tmp_path)
    assert path.read_bytes() == b"not a zip file"  # never trained over


def test_partial_of_other_runs_is_a_clear_error(tmp_path):
    specs = _specs("qmix")
    keys = [s.key for s in specs]
    with pytest.raises(Kill):
        _train(specs, tmp_path, _kill_after(5))
    other = [specs[0], specs[1].replace(seed=9)]
    target = buffered_partial_path(tmp_path, [s.key for s in other])
    buffered_partial_path(tmp_path, keys).rename(target)
    with pytest.raises(PartialStateError, match=f"{target}: its runs .* are not this task"):
        _train(other, tmp_path)
