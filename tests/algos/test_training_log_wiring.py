"""Every trainer family writes its per-episode curves as it trains, on the shared base: a
killed-and-resumed task gives the same results and the same log (timings aside) as an
uninterrupted one; one stopped by SIGTERM saves its state first, and resumes from it; a full
disk is one error and keeps the last saved state."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from mtsearch.algos import get_algorithm
from mtsearch.algos.partial import partial_tasks
from mtsearch.algos.training_log import log_path, read_log
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec, WriteError
from tests.full_disk import FullDisk
from tests.resume_checks import Kill, assert_same_run, kill_after, train_by_spec

ENV = EnvConfig(n_agents=2, n_targets=2, max_steps=25)
CASES = {
    # algo → (config, checkpoint_every, progress reports before the kill)
    "reinforce-ap": ({"episodes": 12, "checkpoints": 3, "final_episodes": 2, "lr": 3e-3}, 4, 7),
    "qmix": (
        {
            "episodes": 12,
            "buffer_size": 6,
            "batch_size": 3,
            "checkpoints": 3,
            "final_episodes": 2,
            "epsilon_anneal_time": 100,
        },
        4,
        7,
    ),
    "mappo": (
        {"episodes": 12, "rollout_threads": 2, "checkpoints": 3, "final_episodes": 2},
        4,
        4,
    ),
}


def _specs(algo: str) -> list[RunSpec]:
    cfg = CASES[algo][0]
    return [RunSpec(algo, ENV, cfg, 3), RunSpec(algo, ENV.replace(start="centralized"), cfg, 4)]


def _train(algo: str, folder, progress=None) -> dict:
    return train_by_spec(_specs(algo), folder, progress, CASES[algo][1])


@pytest.mark.parametrize("algo", sorted(CASES))
def test_resumed_task_has_the_same_results_and_log(tmp_path, algo):
    straight = _train(algo, tmp_path / "straight")
    with pytest.raises(Kill):
        _train(algo, tmp_path / "killed", kill_after(CASES[algo][2]))
    resumed = _train(algo, tmp_path / "killed")
    episodes = CASES[algo][0]["episodes"]
    for spec in _specs(algo):
        assert_same_run(straight[spec], resumed[spec])
        log = read_log(log_path(tmp_path / "straight", spec.key))
        again = read_log(log_path(tmp_path / "killed", spec.key))
        assert list(log) == list(again) == ["episode", *straight[spec].curves]
        np.testing.assert_array_equal(log["episode"], np.arange(episodes))
        for key, curve in straight[spec].curves.items():
            # wall_ms is the one curve a resumed run measures again.
            if key != "wall_ms":
                np.testing.assert_array_equal(log[key], curve, err_msg=key)
                np.testing.assert_array_equal(again[key], curve, err_msg=key)


def test_no_log_without_a_checkpoint_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    list(get_algorithm("reinforce-ap").train(_specs("reinforce-ap")))
    assert not list(tmp_path.rglob("*.csv"))


def signal_after(calls: int, signum: int):
    """A progress callback that sends this process `signum` at its `calls`-th report."""
    seen = []

    def progress(n):
        seen.append(n)
        if len(seen) == calls:
            os.kill(os.getpid(), signum)

    return progress


@pytest.mark.parametrize("algo", sorted(CASES))
def test_sigterm_saves_the_state_after_its_batch_and_the_task_resumes_bit_for_bit(tmp_path, algo):
    cfg, _, reports = CASES[algo]
    batch = cfg.get("rollout_threads", 1)
    specs = _specs(algo)
    straight = train_by_spec(specs, tmp_path / "straight", every=1000)
    stopped = tmp_path / "stopped"
    with pytest.raises(KeyboardInterrupt) as stop:
        train_by_spec(specs, stopped, signal_after(reports, signal.SIGTERM), every=1000)
    # The signal lands in report `reports`; the batch after it trains, then its state is saved
    # (no save is due before: every 1000 episodes).
    done = (reports + 1) * batch
    assert str(stop.value) == f"stopped by SIGTERM after training episode {done - 1}"
    (task,) = partial_tasks(stopped)
    assert task.episode == done
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the trainer's handler is gone
    resumed = train_by_spec(specs, stopped, every=1000)
    for spec in specs:
        assert_same_run(straight[spec], resumed[spec])


def test_a_full_disk_is_one_error_naming_the_log_and_keeps_the_last_saved_state(
    tmp_path, monkeypatch
):
    specs = _specs("reinforce-ap")
    folder = tmp_path / "partial"
    # Each run's log flushes its header, then one row per episode: the first run's row of
    # episode 7 fails, after the save at episode 4 and before the one at episode 8.
    FullDisk(folder / "logs", 2 + 2 * 7).install(monkeypatch)
    with pytest.raises(WriteError) as err:
        train_by_spec(specs, folder, every=4)
    message = str(err.value)
    assert message == (
        f"{log_path(folder, specs[0].key)}: cannot write (No space left on device); "
        "the finished runs and each task's last saved partial state are kept"
    )
    assert err.value.__suppress_context__  # one error, not a chain of them
    (task,) = partial_tasks(folder)
    assert task.episode == 4
    monkeypatch.undo()
    resumed = train_by_spec(specs, folder, every=4)
    straight = train_by_spec(specs, tmp_path / "straight", every=4)
    for spec in specs:
        assert_same_run(straight[spec], resumed[spec])
