"""Checkpoint and resume of a REINFORCE population: a killed task resumes bit for bit."""

import shutil

import numpy as np
import pytest

from mtsearch.algos import get_algorithm
from mtsearch.algos.partial import PartialStateError, partial_path
from mtsearch.algos.selection import Selector
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.experiments.executor import partial_dir, run_specs
from mtsearch.runs import RunSpec, RunStore
from tests.resume_checks import Kill, assert_same_run, kill_after, train_by_spec

# Random targets (mode "mix") and preference selection: both RNG streams matter.
ENV = EnvConfig(n_agents=2, n_targets=2, max_steps=40)
BUDGET = {"episodes": 40, "checkpoints": 5, "final_episodes": 3, "lr": 3e-3}
SPECS = [
    RunSpec("reinforce-ap", ENV, BUDGET, 3),
    RunSpec("reinforce-ap", ENV.replace(start="centralized"), {**BUDGET, "omega2": 0.8}, 4),
]
EVERY = 7


def _train(specs, folder, progress=None):
    return train_by_spec(specs, folder, progress, EVERY)


@pytest.fixture(scope="module")
def straight():
    return train_by_spec(SPECS)


def test_killed_population_resumes_bit_for_bit(tmp_path, straight):
    folder = tmp_path / "partial"
    with pytest.raises(Kill):
        _train(SPECS, folder, kill_after(20))
    path = partial_path(folder, [s.key for s in SPECS])
    assert path.exists()
    with np.load(path) as data:
        assert '"episode": 14' in str(data["__meta__"])  # the last write before the kill
    # Same runs in the other order: the file names the set, rows are matched by run.
    seen = []
    resumed = _train(SPECS[::-1], folder, seen.append)
    assert seen[0] == 2 * 14 and sum(seen) == 2 * 40  # 14 episodes per run were not retrained
    for spec in SPECS:
        assert_same_run(straight[spec], resumed[spec])
    assert path.exists()  # the caller removes it once the results are stored


def test_kill_after_training_skips_training(tmp_path, straight):
    folder = tmp_path / "partial"
    gen = get_algorithm("reinforce-ap").train(SPECS, checkpoint_dir=folder)
    next(gen)  # training done, first run's final protocol done; then killed
    gen.close()
    seen = []
    resumed = _train(SPECS, folder, seen.append)
    assert seen == [2 * 40]
    for spec in SPECS:
        assert_same_run(straight[spec], resumed[spec])


def test_executor_resumes_and_removes_the_partial_file(tmp_path, straight):
    store = RunStore(tmp_path / "runs")
    with pytest.raises(Kill):
        _train(SPECS, partial_dir(store), kill_after(20))
    path = partial_path(partial_dir(store), [s.key for s in SPECS])
    assert path.exists()
    seen = []
    assert set(run_specs(SPECS, store, progress=seen.append)) == set(SPECS)
    assert seen[0] == 2 * 14  # the default checkpoint_every is 250: only the resume wrote it
    assert not path.exists() and list(path.parent.iterdir()) == []
    for spec in SPECS:
        assert_same_run(straight[spec], store.load(spec))


def test_corrupt_partial_file_is_a_clear_error(tmp_path):
    folder = tmp_path / "partial"
    path = partial_path(folder, [s.key for s in SPECS])
    folder.mkdir()
    path.write_bytes(b"not a zip file")
    with pytest.raises(PartialStateError, match=f"{path}: corrupt"):
        _train(SPECS, folder)
    assert path.read_bytes() == b"not a zip file"  # never trained over


def test_partial_file_of_other_runs_is_a_clear_error(tmp_path):
    folder = tmp_path / "partial"
    with pytest.raises(Kill):
        _train(SPECS, folder, kill_after(8))
    other = [SPECS[0], SPECS[1].replace(seed=9)]
    target = partial_path(folder, [s.key for s in other])
    shutil.copy(partial_path(folder, [s.key for s in SPECS]), target)
    with pytest.raises(PartialStateError, match=f"{target}: its runs .* are not this task's runs"):
        _train(other, folder)


def test_partial_file_missing_state_is_a_clear_error(tmp_path):
    folder = tmp_path / "partial"
    with pytest.raises(Kill):
        _train(SPECS, folder, kill_after(8))
    path = partial_path(folder, [s.key for s in SPECS])
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files if name != "env.rng"}
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(PartialStateError, match=f"{path}: holds arrays .*, expected .*env.rng"):
        _train(SPECS, folder)


def test_rng_state_round_trip_and_checks():
    env = BatchedSearchEnv(ENV, num_envs=2, seed=5)
    env.reset()
    state = env.get_rng_state()
    first = env.reset()
    env.set_rng_state(state)
    np.testing.assert_array_equal(env.reset(), first)
    with pytest.raises(ValueError, match=r"BatchedSearchEnv.set_rng_state.state = .* \(2, 4\)"):
        env.set_rng_state(state[:1])
    sel = Selector([1, 2], ["preference"] * 2, [0.9, 0.9], 2, 3)
    with pytest.raises(ValueError, match=r"Selector.set_rng_state.states"):
        sel.set_rng_state({"states": state.astype(np.int64), "actions": sel.actions})


def test_only_resumable_algorithms_get_a_checkpoint_dir():
    from mtsearch.experiments.executor import resume_options

    assert resume_options(get_algorithm("reinforce"), "d") == {
        "checkpoint_dir": "d",
        "checkpoint_every": 250,
    }
    assert resume_options(get_algorithm("reinforce-ap"), None) == {}
    assert resume_options(get_algorithm("qmix"), "d")["checkpoint_dir"] == "d"
    assert resume_options(get_algorithm("random"), "d") == {}
