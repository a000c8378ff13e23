"""Executor: in process, process pool and a Dask LocalCluster give the same stored runs, and
leave a task another process trains to it."""

from __future__ import annotations

import json
import os
import re
import threading
import time

import pytest
from exp_fakes import failing_trainer, fake_result, fake_trainer

import mtsearch.experiments.claims as claims
from mtsearch.algos.partial import partial_path, save_partial
from mtsearch.config import EnvConfig
from mtsearch.experiments.executor import ExecutorError, plan_tasks, run_specs
from mtsearch.runs import RunSpec, RunStore


def _specs(n_seeds=3):
    out = []
    for n_t in (3, 5):
        env = EnvConfig(n_targets=n_t, max_steps=20)
        for w in (0.9, 0.95):
            out += [
                RunSpec("reinforce-ap", env, {"episodes": 4, "checkpoints": 5, "omega2": w}, s)
                for s in range(n_seeds)
            ]
    return out


def _stored(store):
    return {p.name: json.loads(p.read_text())["metrics"] for p in store.paths()}


def test_plan_tasks_splits_populations_over_workers():
    specs = _specs()
    tasks = plan_tasks(specs, 2)
    # two populations (N_T 3 and 5) of 6 runs; cap ceil(12 / 2) = 6 keeps them whole
    assert sorted(len(t) for t in tasks) == [6, 6]
    assert all(len({s.env.n_targets for s in t}) == 1 for t in tasks)
    tasks4 = plan_tasks(specs, 4)
    assert sorted(len(t) for t in tasks4) == [3, 3, 3, 3]
    assert sorted(s.key for t in tasks4 for s in t) == sorted(s.key for s in specs)
    with pytest.raises(ValueError, match="workers"):
        plan_tasks(specs, 0)


def test_plan_tasks_keeps_a_partial_task_whole_and_first(tmp_path):
    specs = _specs()
    pop = [s for s in specs if s.env.n_targets == 5]
    far, near = [pop[0].key, pop[3].key], [pop[1].key]
    save_partial(partial_path(tmp_path, far), "t", 1, far, {"episode": 1}, {})
    save_partial(partial_path(tmp_path, near), "t", 1, near, {"episode": 3}, {})
    # a task with a run not asked for is not kept; an unreadable file is skipped
    other = [pop[2].key, "not-asked-for"]
    save_partial(partial_path(tmp_path, other), "t", 1, other, {"episode": 3}, {})
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    tasks = plan_tasks(specs, 2, str(tmp_path))
    assert [[s.key for s in t] for t in tasks[:2]] == [near, far]  # least work left first
    rest = tasks[2:]
    assert sorted(s.key for t in rest for s in t) == sorted(
        s.key for s in specs if s.key not in far + near
    )
    assert sorted(len(t) for t in rest) == [3, 3, 3]  # 9 left, cap 5: the 6 of N_T 3 in halves
    assert plan_tasks(specs, 2, str(tmp_path / "none")) == plan_tasks(specs, 2)


def test_inline_trains_missing_runs_once_and_reports_progress(tmp_path):
    store = RunStore(tmp_path / "runs")
    specs = _specs()
    seen = []
    trained = run_specs(specs + specs[:2], store, progress=seen.append, trainer=fake_trainer)
    assert len(trained) == 12
    assert sum(seen) == 12 * 4  # run-episodes
    assert len(store.paths()) == 12
    assert run_specs(specs, store, trainer=fake_trainer) == []


def test_process_pool_matches_inline(tmp_path):
    inline = RunStore(tmp_path / "a")
    run_specs(_specs(), inline, trainer=fake_trainer)
    pool = RunStore(tmp_path / "b")
    seen = []
    run_specs(_specs(), pool, workers=2, progress=seen.append, trainer=fake_trainer)
    assert sum(seen) == 12 * 4
    assert _stored(pool) == _stored(inline)


def test_dask_local_cluster_matches_inline(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    inline = RunStore(tmp_path / "a")
    run_specs(_specs(2), inline, trainer=fake_trainer)
    remote = RunStore(tmp_path / "b")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        monkeypatch.setenv("MTSEARCH_SCHEDULER", cluster.scheduler_address)
        seen = []
        run_specs(_specs(2), remote, progress=seen.append, trainer=fake_trainer)
    assert sum(seen) == 8 * 4
    assert _stored(remote) == _stored(inline)


def test_failed_task_keeps_the_others_and_names_its_runs(tmp_path):
    store = RunStore(tmp_path / "runs")
    specs = [s for s in _specs(2) if s.env.n_targets == 3 or s.seed == 0]
    with pytest.raises(ExecutorError, match="boom") as err:
        run_specs(specs, store, trainer=failing_trainer)
    failed = [s for s in specs if s.env.n_targets == 3]
    assert all(s.name in str(err.value) for s in failed)
    assert {p.stem for p in store.paths()} == {s.name for s in specs if s.env.n_targets == 5}


def test_scheduler_addresses_are_checked(tmp_path, monkeypatch):
    from mtsearch.experiments.executor import scheduler_address

    assert scheduler_address("tcp://10.0.0.1:8786") == "tcp://10.0.0.1:8786"
    monkeypatch.setenv("MTSEARCH_SCHEDULER", "10.0.0.1:8786")
    with pytest.raises(ValueError, match="MTSEARCH_SCHEDULER = '10.0.0.1:8786' is invalid"):
        scheduler_address(None)
    monkeypatch.delenv("MTSEARCH_SCHEDULER")
    assert scheduler_address(None) is None
    with pytest.raises(ValueError, match="tcp://HOST:PORT"):
        run_specs(_specs(1), RunStore(tmp_path), scheduler="http://x:1", trainer=fake_trainer)


def _wait_for(condition, what: str, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.05)


def _in_thread(fn):
    out = []
    thread = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    thread.start()
    return thread, out


@pytest.mark.parametrize("backend", ["inline", "pool", "dask"])
def test_a_task_another_process_trains_waits_and_trains_here_if_it_stops(
    tmp_path, monkeypatch, capsys, backend
):
    monkeypatch.setattr(claims, "POLL_S", 0.05)
    store = RunStore(tmp_path / "runs")
    specs = _specs(2)
    held = [s for s in specs if s.env.n_targets == 3]  # one task of each plan here
    free = [s for s in specs if s not in held]
    # A lock is per open file: this test's own claim stands for another process's.
    other = store.claim(held)
    options = {"workers": 2} if backend == "pool" else {}
    if backend == "dask":
        distributed = pytest.importorskip("distributed")
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        )
        monkeypatch.setenv("MTSEARCH_SCHEDULER", cluster.scheduler_address)
    try:
        thread, out = _in_thread(lambda: run_specs(specs, store, trainer=fake_trainer, **options))
        _wait_for(lambda: all(store.has(s) for s in free), "the free task")
        time.sleep(0.3)
        assert thread.is_alive() and not any(store.has(s) for s in held)
        other.release()  # that process stopped before storing its runs: they train here
        thread.join(60)
    finally:
        if backend == "dask":
            cluster.close()
    assert sorted(s.key for s in out[0]) == sorted(s.key for s in specs)
    assert all(store.has(s) for s in specs) and list(store.root.glob(".*.lock")) == []
    err = capsys.readouterr().err
    line = re.compile(
        rf"^task of 4 runs \(.+\): run (\S+) is being trained by pid {os.getpid()} on .*; "
        "waiting for it, other tasks first$",
        re.M,
    )
    assert [m.group(1) for m in line.finditer(err)] in [[s.name] for s in held]  # said once


def test_runs_another_process_stored_meanwhile_are_not_trained_again(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(claims, "POLL_S", 0.05)
    store = RunStore(tmp_path / "runs")
    specs = _specs(2)
    held = [s for s in specs if s.env.n_targets == 3]
    trained = []

    def recording(task, **kw):
        trained.append([s.key for s in task])
        return fake_trainer(task, **kw)

    other = store.claim(held)
    thread, out = _in_thread(lambda: run_specs(specs, store, trainer=recording))
    _wait_for(lambda: len(trained) == 1, "the free task")
    for s in held:
        store.save(fake_result(s))
    other.release()
    thread.join(60)
    assert trained == [[s.key for s in specs if s not in held]]
    assert sorted(s.key for s in out[0]) == sorted(s.key for s in specs if s not in held)
    assert "stored by another process meanwhile" in capsys.readouterr().err
