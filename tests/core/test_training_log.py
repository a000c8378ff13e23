"""TrainingLog: per-episode CSV rows, exact round trip, resume truncation, optional TensorBoard."""

from __future__ import annotations

import sys
import time
import types
import warnings

import numpy as np
import pytest

from mtsearch.algos import training_log
from mtsearch.algos.training_log import TrainingLog, TrainingLogError, log_path, read_log

MEMBERS = ["aaaa000011112222", "bbbb000011112222"]
COLUMNS = ["reward", "targets_found"]


@pytest.fixture(autouse=True)
def _fresh_tensorboard_check():
    # The writer decides once per process whether TensorBoard is there; tests change that.
    training_log.summary_writer_class.cache_clear()
    yield
    training_log.summary_writer_class.cache_clear()


def _curves(episodes: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "reward": rng.normal(size=(2, episodes)) * 1e3,
        "targets_found": rng.integers(0, 15, size=(2, episodes)),
    }


def _train(ckpt, curves, start: int, stop: int, chunk: int, first_episode: int | None = None):
    """Write episodes start .. stop - 1 in chunks, as a trainer's iterations would."""
    log = TrainingLog(ckpt, MEMBERS, COLUMNS, start if first_episode is None else first_episode)
    for ep in range(start, stop, chunk):
        e = min(chunk, stop - ep)
        log.write(ep, {key: v[:, ep : ep + e] for key, v in curves.items()})
    return log


def test_rows_are_flushed_and_read_back_exactly(tmp_path):
    reward = np.array([[0.1, 1 / 3, np.nan], [-0.0, 1e-300, np.inf]])
    found = np.array([[3, 0, 15], [1, 2, 4]])
    with TrainingLog(tmp_path, MEMBERS, COLUMNS) as log:
        log.write(0, {"reward": reward[:, 0], "targets_found": found[:, 0]})  # one episode: [K]
        log.write(1, {"reward": reward[:, 1:], "targets_found": found[:, 1:]})
        # Flushed before close: a reader (tail -f) sees every row at once.
        text = log_path(tmp_path, MEMBERS[0]).read_text()
        assert text == "episode,reward,targets_found\n0,0.1,3\n1,0.3333333333333333,0\n2,nan,15\n"
    assert log_path(tmp_path, MEMBERS[1]) == tmp_path / "logs" / f"{MEMBERS[1]}.csv"
    for r, member in enumerate(MEMBERS):
        back = read_log(log_path(tmp_path, member))
        assert back["episode"].dtype == np.int64 and back["reward"].dtype == np.float64
        np.testing.assert_array_equal(back["episode"], [0, 1, 2])
        np.testing.assert_array_equal(back["reward"], reward[r])  # bit-exact, nan included
        np.testing.assert_array_equal(back["targets_found"], found[r])
    assert np.signbit(read_log(log_path(tmp_path, MEMBERS[1]))["reward"][0])


def test_random_doubles_round_trip_bit_for_bit(tmp_path):
    values = np.random.default_rng(3).normal(size=(2, 200)) * 10.0 ** np.arange(-100, 100)
    with TrainingLog(tmp_path, MEMBERS, ["reward"]) as log:
        log.write(0, {"reward": values})
    back = read_log(log_path(tmp_path, MEMBERS[0]))["reward"]
    assert back.tobytes() == values[0].tobytes()


def test_killed_and_resumed_log_equals_an_uninterrupted_one_byte_for_byte(tmp_path):
    curves = _curves(20)
    _train(tmp_path / "whole", curves, 0, 20, 3).close()
    # Killed after episode 13 with a row half written; its last checkpoint was at episode 9.
    killed = _train(tmp_path / "killed", curves, 0, 14, 3)
    killed.close()
    with log_path(tmp_path / "killed", MEMBERS[0]).open("a") as f:
        f.write("14,12.")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean resume says nothing
        _train(tmp_path / "killed", curves, 9, 20, 3).close()
    for member in MEMBERS:
        whole = log_path(tmp_path / "whole", member).read_bytes()
        assert log_path(tmp_path / "killed", member).read_bytes() == whole
    assert whole.count(b"\n") == 21


def test_a_new_run_starts_a_fresh_file(tmp_path):
    curves = _curves(6)
    _train(tmp_path, curves, 0, 6, 2).close()
    _train(tmp_path, _curves(2, seed=1), 0, 2, 2).close()
    np.testing.assert_array_equal(read_log(log_path(tmp_path, MEMBERS[0]))["episode"], [0, 1])


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("missing", "cannot resume"),
        ("header", "not a log of these columns"),
        ("short", "are not all there"),
        ("garbled", "are not all there"),
    ],
)
def test_a_log_that_cannot_be_resumed_starts_afresh_with_one_warning(tmp_path, damage, message):
    curves = _curves(10)
    _train(tmp_path, curves, 0, 10, 5).close()
    path = log_path(tmp_path, MEMBERS[0])
    lines = path.read_text().splitlines(keepends=True)
    if damage == "missing":
        path.unlink()
    elif damage == "header":
        path.write_text("episode,reward\n" + "".join(lines[1:]))
    elif damage == "short":
        path.write_text("".join(lines[:5]))  # episodes 0-3 only
    else:
        path.write_text("".join(lines[:3] + ["x,1,2\n"] + lines[4:]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _train(tmp_path, curves, 6, 10, 2).close()
    assert len(caught) == 1 and message in str(caught[0].message)
    assert str(path) in str(caught[0].message)
    np.testing.assert_array_equal(read_log(path)["episode"], [6, 7, 8, 9])
    # The other member's file was intact: resumed, not restarted.
    np.testing.assert_array_equal(read_log(log_path(tmp_path, MEMBERS[1]))["episode"], range(10))


def test_bad_input_names_the_field_and_the_expected_shape(tmp_path):
    log = TrainingLog(tmp_path, MEMBERS, COLUMNS)
    ok = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"values = 'loss' is invalid: allowed the columns reward"):
        log.write(0, {"reward": ok, "targets_found": ok, "loss": ok})
    with pytest.raises(ValueError, match=r"values\['reward'\] = 'shape \[3\]'.*\[2\] or \[2, E\]"):
        log.write(0, {"reward": np.zeros(3), "targets_found": np.zeros(3)})
    with pytest.raises(ValueError, match=r"values\['targets_found'\] = 'shape \[2, 3, 1\]'"):
        log.write(0, {"reward": ok, "targets_found": np.zeros((2, 3, 1))})
    with pytest.raises(ValueError, match=r"values\['targets_found'\].*\[2\] or \[2, E\]"):
        log.write(0, {"reward": ok})
    with pytest.raises(ValueError, match=r"one shape \[2, E\] for every column"):
        log.write(0, {"reward": ok, "targets_found": np.zeros((2, 2))})
    with pytest.raises(ValueError, match=r"first_episode = 4 is invalid: allowed the next episode"):
        log.write(4, {"reward": ok, "targets_found": ok})
    log.write(0, {"reward": ok, "targets_found": ok})  # nothing was written by the bad calls
    log.close()
    np.testing.assert_array_equal(read_log(log_path(tmp_path, MEMBERS[0]))["episode"], [0, 1, 2])
    with pytest.raises(ValueError, match=r"TrainingLog.columns"):
        TrainingLog(tmp_path, MEMBERS, ["episode"])
    with pytest.raises(ValueError, match=r"TrainingLog.members"):
        TrainingLog(tmp_path, ["a", "a"], COLUMNS)
    with pytest.raises(ValueError, match=r"TrainingLog.first_episode"):
        TrainingLog(tmp_path, MEMBERS, COLUMNS, -1)


def test_read_log_skips_a_row_being_written_and_rejects_a_corrupt_file(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("episode,reward\n0,1.5\n1,2")
    np.testing.assert_array_equal(read_log(path)["reward"], [1.5])
    path.write_text("episode,reward\n0,1.5\n1,abc\n")
    with pytest.raises(TrainingLogError, match=r"run.csv: line 3 is not a row of numbers"):
        read_log(path)
    path.write_text("episode,reward\n0,1.5,2\n")
    with pytest.raises(TrainingLogError, match=r"line 2 .*3 fields, the header has 2"):
        read_log(path)
    path.write_bytes(b"\x00\xff")
    with pytest.raises(TrainingLogError, match=r"run.csv: cannot read"):
        read_log(path)
    path.write_text("reward\n1\n")
    with pytest.raises(TrainingLogError, match=r"not a training log"):
        read_log(path)
    with pytest.raises(TrainingLogError, match=r"cannot read"):
        read_log(tmp_path / "none.csv")


def test_without_tensorboard_nothing_breaks_and_nothing_is_said(tmp_path, monkeypatch, capfd):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import now fails
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _train(tmp_path, _curves(4), 0, 4, 2).close()
    assert training_log.summary_writer_class() is None
    assert not (tmp_path / "logs" / "tensorboard").exists()
    assert capfd.readouterr() == ("", "")
    np.testing.assert_array_equal(read_log(log_path(tmp_path, MEMBERS[0]))["episode"], range(4))


def test_with_tensorboard_every_scalar_is_logged_per_member(tmp_path, monkeypatch):
    pytest.importorskip("torch.utils.tensorboard")
    curves = _curves(6)
    killed = {key: v.copy() for key, v in curves.items()}
    killed["reward"][:, 2:] += 1e4  # what a killed run logged after its last checkpoint (2)
    _train(tmp_path, killed, 0, 5, 4).close()
    # A resumed run starts in a later process: its event files sort after the killed run's by
    # their time stamp. Within one second of one process they would sort by the writers'
    # global counter, as text ("10" before "9"), so the resumed writer is dated later here.
    from tensorboard.summary.writer import event_file_writer

    later = types.SimpleNamespace(time=lambda: time.time() + 10.0)
    monkeypatch.setattr(event_file_writer, "time", later)
    _train(tmp_path, curves, 2, 6, 3).close()  # the resumed run's events hide the killed ones
    for r, member in enumerate(MEMBERS):
        folder = tmp_path / "logs" / "tensorboard" / member
        assert any(folder.glob("events.out.tfevents.*"))
        try:
            from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
        except ImportError:
            continue
        acc = EventAccumulator(str(folder))
        acc.Reload()
        assert sorted(acc.Tags()["scalars"]) == sorted(COLUMNS)
        for c in COLUMNS:
            events = acc.Scalars(c)
            assert [e.step for e in events] == list(range(6))
            np.testing.assert_allclose([e.value for e in events], curves[c][r], rtol=1e-6)
