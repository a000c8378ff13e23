import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from core_fakes import FakeAlgorithm, install

import mtsearch.runs as runs
from mtsearch.config import EnvConfig
from mtsearch.runs import RUN_FORMAT, RunResult, RunSpec, RunStore, RunStoreError, RunTaken

ROOT = Path(__file__).resolve().parents[2]
REAL_CONFIG_CLASS = runs.config_class


@pytest.fixture(autouse=True)
def fake_registry(monkeypatch):
    install(monkeypatch)


def make_spec(seed=0, **env):
    return RunSpec("fake", EnvConfig(n_targets=5, **env), {"omega2": 0.9}, seed)


def make_result(spec=None):
    spec = spec or make_spec()
    return next(FakeAlgorithm().train([spec.replace(algo_config={"episodes": 6})]))


def arrays_equal(a, b):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
        assert a[k].dtype == b[k].dtype


def test_spec_normalises_config_and_names_itself():
    spec = make_spec()
    assert spec.algo_config == {
        "episodes": 10,
        "omega2": 0.9,
        "selection": "preference",
        "layers": [64],
    }
    assert len(spec.key) == 16 and int(spec.key, 16) >= 0
    assert spec.name == f"fake-{spec.key}"
    # defaults written out, ints of float fields as floats: the same run hashes equal
    full = RunSpec("fake", EnvConfig(n_targets=5, width=100), dict(spec.algo_config), 0)
    assert full.key == spec.key and full == spec and hash(full) == hash(spec)
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))).key == spec.key
    assert make_spec(seed=np.int64(0)).key == spec.key


def test_key_hashes_the_documented_canonical_json():
    spec = make_spec(seed=3)
    body = {"format": RUN_FORMAT, **spec.to_dict()}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    import hashlib

    assert spec.key == hashlib.sha256(text.encode()).hexdigest()[:16]


@pytest.mark.parametrize(
    "other",
    [
        lambda: make_spec(seed=1),
        lambda: make_spec(omega1=0.5),
        lambda: make_spec(start="centralized"),
        lambda: RunSpec("fake", EnvConfig(n_targets=5), {"omega2": 0.95}, 0),
        lambda: RunSpec("other", EnvConfig(n_targets=5), {"omega2": 0.9}, 0),
    ],
)
def test_different_runs_hash_differently(monkeypatch, other):
    install(monkeypatch, {"fake": FakeAlgorithm(), "other": FakeAlgorithm("other")})
    assert other().key != make_spec().key


def test_key_is_stable_across_processes():
    script = (
        "import sys; sys.path.insert(0, 'tests/core'); import core_fakes, mtsearch.runs as r\n"
        "r.config_class = lambda a: core_fakes.FakeConfig\n"
        "from mtsearch.config import EnvConfig\n"
        "print(r.RunSpec('fake', EnvConfig(n_targets=5), {'omega2': 0.9}, 0).key)\n"
    )
    env = dict(os.environ, PYTHONHASHSEED="123")
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == make_spec().key


def test_bad_specs_raise_value_error():
    with pytest.raises(ValueError, match="RunSpec.seed"):
        make_spec(seed=-1)
    with pytest.raises(ValueError, match="RunSpec.env"):
        RunSpec("fake", {"n_agents": 3}, {}, 0)
    with pytest.raises(ValueError, match="FakeConfig.omega2"):
        RunSpec("fake", EnvConfig(), {"omega2": 2.0}, 0)
    with pytest.raises(ValueError, match="unknown key"):
        RunSpec("fake", EnvConfig(), {"omega3": 2.0}, 0)
    with pytest.raises(ValueError, match="allowed one of fake"):
        RunSpec("nope", EnvConfig(), {}, 0)
    with pytest.raises(ValueError, match="exactly algo"):
        RunSpec.from_dict({"algo": "fake"})


def test_round_trip_keeps_every_array_and_metric(tmp_path):
    store = RunStore(tmp_path)
    result = make_result()
    spec = result.spec
    assert not store.has(spec)
    path = store.save(result)
    assert path == tmp_path / f"{spec.name}.json"
    assert store.has(spec)
    back = store.load(spec)
    assert back.spec == spec
    for group in runs.ARRAY_GROUPS:
        arrays_equal(getattr(result, group), getattr(back, group))
    assert back.metrics["paper"]["succ"] == pytest.approx(result.metrics["paper"]["succ"])
    assert back.metrics.keys() == result.metrics.keys()
    assert (back.wall_time_s, back.episodes_per_s) == (0.5, 12.0)
    assert back.code_version == result.code_version
    header = json.loads(path.read_text())
    assert header["schema"] == "mtsearch.run" and header["format"] == RUN_FORMAT
    assert header["key"] == spec.key
    assert [r.spec for r in store.iter_results()] == [spec]
    assert store.load_path(tmp_path / f"{spec.name}.npz").spec == spec


def test_nan_metrics_survive_as_nan(tmp_path):
    result = make_result()
    result.metrics["paper"]["avg_time_ms"] = float("nan")
    store = RunStore(tmp_path)
    path = store.save(result)
    assert "NaN" not in path.read_text()
    assert np.isnan(store.load(result.spec).metrics["paper"]["avg_time_ms"])


def test_iter_results_filters(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    for seed in range(3):
        store.save(make_result(make_spec(seed)))
    assert sorted(r.spec.seed for r in store.iter_results(where=lambda s: s.seed != 1)) == [0, 2]
    assert list(store.iter_results(algo="other")) == []
    assert list(RunStore(tmp_path / "absent").iter_results()) == []


def test_save_is_idempotent_but_never_silently_overwrites(tmp_path):
    store = RunStore(tmp_path)
    result = make_result()
    store.save(result)
    store.save(result)  # identical: fine
    changed = make_result()
    changed.metrics["paper"]["succ"] = 99.0
    with pytest.raises(RunStoreError, match="already stored with other results"):
        store.save(changed)
    store.save(changed, overwrite=True)
    assert store.load(result.spec).metrics["paper"]["succ"] == 99.0


def test_a_run_trained_twice_differs_in_timings_only_and_saves_as_equal(tmp_path):
    store = RunStore(tmp_path)
    path = store.save(make_result())
    text = path.read_text()
    again = make_result()
    again.wall_time_s, again.episodes_per_s = 7.5, 1.25
    again.metrics["paper"]["avg_time_ms"] = 123.0
    again.final_episodes["wall_ms"] = again.final_episodes["wall_ms"] + 1.0
    assert store.save(again) == path
    assert path.read_text() == text  # the first one stays
    again.final_episodes["reward"] = again.final_episodes["reward"] + 1.0
    with pytest.raises(RunStoreError, match="other results"):
        store.save(again)


def test_killed_write_leaves_no_final_or_temp_file(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    result = make_result()

    def killed(src, dst):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(runs.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        store.save(result)
    assert list(tmp_path.iterdir()) == []
    assert not store.has(result.spec)


def test_kill_between_npz_and_json_leaves_an_unstored_run(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    result = make_result()
    real = os.replace

    def kill_json(src, dst):
        if str(dst).endswith(".json"):
            raise KeyboardInterrupt("killed")
        real(src, dst)

    monkeypatch.setattr(runs.os, "replace", kill_json)
    with pytest.raises(KeyboardInterrupt):
        store.save(result)
    monkeypatch.setattr(runs.os, "replace", real)
    assert [p.suffix for p in tmp_path.iterdir()] == [".npz"]
    assert not store.has(result.spec)
    store.save(result)
    assert store.has(result.spec)


def saved(tmp_path):
    store = RunStore(tmp_path)
    result = make_result()
    store.save(result)
    return store, result.spec, store.json_path(result.spec), store.npz_path(result.spec)


def test_corrupt_json_raises_naming_the_file(tmp_path):
    store, spec, js, _ = saved(tmp_path)
    js.write_text(js.read_text()[:40])
    for call in (store.has, store.load):
        with pytest.raises(RunStoreError, match=f"{js.name}.*not a readable JSON"):
            call(spec)
    with pytest.raises(RunStoreError, match="corrupt or foreign"):
        store.save(make_result())
    store.save(make_result(), overwrite=True)
    assert store.has(spec)


def test_truncated_npz_raises(tmp_path):
    store, spec, _, npz = saved(tmp_path)
    npz.write_bytes(npz.read_bytes()[:100])
    with pytest.raises(RunStoreError, match=f"{npz.name}.*sha256"):
        store.load(spec)


def test_missing_npz_raises(tmp_path):
    store, spec, _, npz = saved(tmp_path)
    npz.unlink()
    with pytest.raises(RunStoreError, match="missing"):
        store.has(spec)


def test_foreign_json_raises(tmp_path):
    store, spec, js, _ = saved(tmp_path)
    js.write_text(json.dumps({"schema": "something.else", "x": 1}))
    with pytest.raises(RunStoreError, match="foreign"):
        store.load(spec)
    js.write_text("[1, 2]")
    with pytest.raises(RunStoreError, match="foreign"):
        store.has(spec)


def test_other_format_raises(tmp_path):
    store, spec, js, _ = saved(tmp_path)
    header = json.loads(js.read_text())
    header["format"] = RUN_FORMAT + 1
    js.write_text(json.dumps(header))
    with pytest.raises(RunStoreError, match="format"):
        store.load(spec)


def test_key_mismatch_raises(tmp_path):
    store, spec, js, _ = saved(tmp_path)
    header = json.loads(js.read_text())
    header["spec"]["seed"] = 7
    js.write_text(json.dumps(header))
    with pytest.raises(RunStoreError, match="key mismatch"):
        store.load(spec)
    with pytest.raises(RunStoreError, match="key mismatch"):
        list(store.iter_results())


def test_renamed_file_raises(tmp_path):
    store, spec, js, npz = saved(tmp_path)
    other = make_spec(seed=9)
    js.rename(store.json_path(other))
    npz.rename(store.npz_path(other))
    with pytest.raises(RunStoreError, match="key mismatch"):
        store.has(other)


def test_unstorable_arrays_raise_value_error(tmp_path):
    result = make_result()
    result.curves["bad"] = np.array(["a", "b"], dtype=object)
    with pytest.raises(ValueError, match=r"curves\['bad'\].*dtype"):
        RunStore(tmp_path).save(result)
    with pytest.raises(ValueError, match="RunSpec"):
        RunStore(tmp_path).save(RunResult(spec="x"))


def test_load_path_of_missing_file(tmp_path):
    with pytest.raises(RunStoreError, match="no such run"):
        RunStore(tmp_path).load_path(tmp_path / "fake-0000.json")


def test_stored_files_get_normal_permissions(tmp_path):
    store = RunStore(tmp_path)
    result = make_result()
    store.save(result)
    umask = os.umask(0)
    os.umask(umask)
    for path in (store.json_path(result.spec), store.npz_path(result.spec)):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_real_registry_fills_defaults_and_hashes_equal_in_another_process(monkeypatch):
    monkeypatch.setattr(runs, "config_class", REAL_CONFIG_CLASS)
    from mtsearch.algos.registry import get_algorithm

    spec = RunSpec("reinforce-ap", EnvConfig(), {"omega2": 0.9}, 4)
    defaults = get_algorithm("reinforce-ap").config_cls().to_dict()
    assert spec.algo_config == dict(defaults, omega2=0.9)
    full = RunSpec("reinforce-ap", EnvConfig(), dict(defaults, omega2=0.9), 4)
    assert full.key == spec.key
    script = (
        "from mtsearch.runs import RunSpec; from mtsearch.config import EnvConfig\n"
        "print(RunSpec('reinforce-ap', EnvConfig(), {'omega2': 0.9}, 4).key)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == spec.key


def test_the_store_decodes_every_config_without_importing_a_trainer():
    """RunSpec normalises algo_config through mtsearch.algos.configs, below the trainers: a spec
    of every algorithm is built, in a fresh process, with no trainer module (nor torch) loaded."""
    script = (
        "import sys\n"
        "from mtsearch.config import EnvConfig\n"
        "from mtsearch.runs import RunSpec\n"
        "from mtsearch.algos.configs import CONFIGS\n"
        "from mtsearch.algos.registry import ALGORITHMS\n"
        "for name in CONFIGS: RunSpec(name, EnvConfig(), {}, 0)\n"
        "trainers = {path.partition(':')[0] for path in ALGORITHMS.values()}\n"
        "trainers |= {'mtsearch.algos.population', 'mtsearch.algos.marl.trainer', 'torch'}\n"
        "print(sorted(trainers & set(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_every_algorithm_has_its_config_under_the_same_name():
    from mtsearch.algos.configs import CONFIGS, config_class
    from mtsearch.algos.registry import ALGORITHMS, get_algorithm

    assert list(CONFIGS) == list(ALGORITHMS)  # the same names, listed alike in errors
    for name in CONFIGS:
        assert get_algorithm(name).config_cls is config_class(name)


def test_claimed_runs_are_taken_for_other_claims_until_released(tmp_path):
    store = RunStore(tmp_path)
    a, b, c = (make_spec(seed=s) for s in range(3))
    claim = store.claim([a, b])
    with pytest.raises(RunTaken, match=f"run {b.name} is being trained by pid {os.getpid()} "):
        store.claim([b, c])
    store.claim([c]).release()  # the refused claim took nothing
    claim.release()
    assert list(tmp_path.iterdir()) == []
    with store.claim([a, b, c]):
        assert sorted(tmp_path.iterdir()) == sorted(store.lock_path(s) for s in (a, b, c))
        assert store.paths() == []  # lock files are no runs
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_is_one_error_naming_the_file_and_keeps_what_was_there(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    result = make_result()
    store.save(result)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(runs.os, "fsync", full)
    changed = make_result()
    changed.metrics["paper"]["succ"] = 1.0
    with pytest.raises(runs.WriteError) as err:
        store.save(changed, overwrite=True)
    assert str(err.value) == (
        f"{store.npz_path(result.spec)}: cannot write (No space left on device); the file "
        "there before, if any, is unchanged"
    )
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no temp file left
