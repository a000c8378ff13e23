"""Train runs as independent tasks: in process, on a local process pool, or on a Dask cluster.

A task is one population (runs an algorithm may train in one batched computation, see
`population_key`), split so every worker gets work. Workers only compute and return their
RunResults; the driver alone writes the run store, so a killed job leaves only whole runs.
Trainers that can (their train() takes checkpoint_dir) also save each task's state under
<store root>/partial every few hundred episodes, so a rerun resumes a killed task; the driver
removes that file once the task's runs are stored.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import math
import multiprocessing
import os
import queue as queue_mod
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

# The terminal bar, not tqdm.auto: the bars are drawn by the command line only (the notebooks
# train without one), and tqdm.auto imported in a notebook kernel without ipywidgets writes a
# TqdmWarning to every executed notebook that imports this module.
from tqdm import tqdm

from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
    PARTIAL_DIR,
    discard_partial,
    partial_tasks,
)
from mtsearch.algos.registry import get_algorithm
from mtsearch.alloc import reuse_freed_memory
from mtsearch.experiments.claims import TaskClaims
from mtsearch.interrupts import as_interrupt
from mtsearch.runs import RunResult, RunSpec, RunStore, WriteError
from mtsearch.validation import check_int, fail

SCHEDULER_ENV = "MTSEARCH_SCHEDULER"
SCHEDULER_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")
# Each worker computes on one core; more threads per worker only fight over the same cores.
THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")

Trainer = Callable[..., Iterable[RunResult]]


class ExecutorError(RuntimeError):
    """Some tasks failed; the runs of the other tasks are stored."""


class TrainingProgress:
    """tqdm bar over training episodes, callable as the trainers' progress(n_episodes).

    Until a training call first reports episodes, numba compiles the kernels (a minute on a
    cold cache), which a bar shows as 0 % with an ETA of the whole budget at that pace. With
    warm_up that phase is a step of its own: a line when training begins, one with its time at
    the first report, and only then the bar, whose rate and ETA count training alone. (Dask
    reports whole tasks only, so its callers start the bar at once.)
    """

    def __init__(self, total: int, warm_up: bool = True, **bar_options: Any) -> None:
        self.total, self.postfix = total, ""
        self.options = {"unit": "ep", "smoothing": 0.05, "dynamic_ncols": True, **bar_options}
        self.bar = None if warm_up else self._new_bar(0)
        self.warm_up_t0: float | None = None

    def begin(self) -> None:
        """A training call starts; until the first report, its time is the warm-up's."""
        if self.bar is not None or not self.total:
            return
        if self.warm_up_t0 is None:
            tqdm.write("warm-up: compiling kernels (numba, first call) ...", file=sys.stderr)
        self.warm_up_t0 = time.perf_counter()

    def __call__(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)
            return
        if self.warm_up_t0 is not None:
            took = time.perf_counter() - self.warm_up_t0
            tqdm.write(f"warm-up: done in {took:.1f} s", file=sys.stderr)
        self.bar = self._new_bar(n)

    update = __call__

    def _new_bar(self, initial: int) -> Any:
        bar = tqdm(total=self.total or None, initial=initial, **self.options)
        if self.postfix:
            bar.set_postfix_str(self.postfix)
        return bar

    def grow(self, n: int) -> None:
        self.total += n
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.refresh()

    def set_postfix_str(self, text: str) -> None:
        """The current step: on the bar, or as a line of its own while there is none."""
        self.postfix = text
        if self.bar is not None:
            self.bar.set_postfix_str(text)
        else:
            tqdm.write(text, file=sys.stderr)

    def write(self, text: str) -> None:
        tqdm.write(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train_population(
    specs: Sequence[RunSpec],
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    checkpoint_dir: str | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
) -> Iterator[RunResult]:
    """The registry's trainer for one population (all specs of one algorithm); checkpoint_dir
    reaches only algorithms that can resume (the others train from scratch as always)."""
    algo = get_algorithm(specs[0].algo)
    kwargs = resume_options(algo, checkpoint_dir, checkpoint_every)
    yield from algo.train(list(specs), device=device, progress=progress, **kwargs)


def partial_dir(store: RunStore) -> str:
    """Where tasks of this store keep their partial state (absolute: workers may chdir)."""
    return str(Path(store.root).absolute() / PARTIAL_DIR)


def resume_options(
    algorithm: Any, checkpoint_dir: str | None, checkpoint_every: int = CHECKPOINT_EVERY
) -> dict[str, Any]:
    """train() keyword arguments for checkpoints, if the algorithm supports them."""
    params = inspect.signature(algorithm.train).parameters
    if checkpoint_dir is None or "checkpoint_dir" not in params:
        return {}
    return {"checkpoint_dir": checkpoint_dir, "checkpoint_every": checkpoint_every}


def population_of(spec: RunSpec) -> tuple:
    return (spec.algo, get_algorithm(spec.algo).population_key(spec))


def task_episodes(task: Sequence[RunSpec]) -> int:
    return int(task[0].algo_config.get("episodes", 1))


def task_cost(task: Sequence[RunSpec]) -> float:
    """Rough cost for scheduling, largest first: runs x episodes x steps x agents."""
    s = task[0]
    return len(task) * task_episodes(task) * s.env.max_steps * s.env.n_agents


def plan_tasks(
    specs: Sequence[RunSpec], workers: int, checkpoint_dir: str | None = None
) -> list[list[RunSpec]]:
    """Populations split into chunks of at most ceil(runs / workers), largest task first.

    A task with a partial file under checkpoint_dir whose runs are all in specs is kept whole,
    so it resumes whatever else is asked for in this call; such tasks go first, the one with
    the least work left first, and the other specs are split as above.
    """
    check_int("executor", "workers", workers, 1, 4096)
    by_key = {s.key: s for s in specs}
    resumed = []
    for saved in partial_tasks(checkpoint_dir) if checkpoint_dir else []:
        if saved.members and all(m in by_key for m in saved.members):
            task = [by_key.pop(m) for m in saved.members]
            left = max(0.0, 1.0 - saved.episode / max(1, task_episodes(task)))
            resumed.append((left * task_cost(task), task))
    rest = list(by_key.values())
    groups: dict[tuple, list[RunSpec]] = {}
    for s in rest:
        groups.setdefault(population_of(s), []).append(s)
    cap = max(1, math.ceil(len(rest) / workers))
    tasks = []
    for members in groups.values():
        n_chunks = math.ceil(len(members) / cap)
        size = math.ceil(len(members) / n_chunks)
        tasks += [members[i : i + size] for i in range(0, len(members), size)]
    first = [t for _, t in sorted(resumed, key=lambda c: c[0])]
    return first + sorted(tasks, key=task_cost, reverse=True)


def prepare_worker() -> None:
    """One compute thread in this process (numba, torch, BLAS), and freed memory reused."""
    reuse_freed_memory()
    for name in THREAD_ENV:
        # numba refuses a changed NUMBA_NUM_THREADS once its pool runs (a Dask worker thread
        # in a process that used numba before); set_num_threads below still limits it.
        if name != "NUMBA_NUM_THREADS" or "numba" not in sys.modules:
            os.environ[name] = "1"
    import numba
    import torch

    torch.set_num_threads(1)
    numba.set_num_threads(1)


def start_pool_worker() -> None:
    """A pool worker: one compute thread, and Ctrl-C ignored between tasks. The driver gets
    it too and then stops its workers (`_stop_workers`): a running task saves its state
    first (`run_task`), an idle worker just ends."""
    prepare_worker()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_task(
    specs: Sequence[RunSpec],
    device: str = "cpu",
    trainer: Trainer = train_population,
    progress_queue: Any = None,
    threads: bool = True,
) -> list[RunResult]:
    """Worker side: train one task and return its results (never touches the store). Ctrl-C
    and SIGTERM stop it as they stop the command line (mtsearch.interrupts)."""
    if threads:
        prepare_worker()
    progress = progress_queue.put if progress_queue is not None else None
    with as_interrupt(signal.SIGINT, signal.SIGTERM):
        return list(trainer(list(specs), device=device, progress=progress))


def scheduler_address(scheduler: str | None) -> str | None:
    """--scheduler, else $MTSEARCH_SCHEDULER, else None (local); checked."""
    if scheduler:
        check_scheduler("scheduler", scheduler)
        return scheduler
    env = os.environ.get(SCHEDULER_ENV) or None
    if env:
        check_scheduler(SCHEDULER_ENV, env)
    return env


def check_scheduler(field: str, address: str) -> None:
    scheme, sep, rest = address.partition("://")
    if not sep or scheme not in SCHEDULER_SCHEMES or not rest:
        others = ", ".join(SCHEDULER_SCHEMES[1:])
        fail("executor", field, address, f"a Dask address tcp://HOST:PORT (or {others}://...)")


def run_specs(
    specs: Iterable[RunSpec],
    store: RunStore,
    workers: int = 1,
    scheduler: str | None = None,
    device: str = "cpu",
    progress: Callable[[int], None] | None = None,
    trainer: Trainer = train_population,
) -> list[RunSpec]:
    """Train every spec the store lacks and save each result; returns the specs trained.

    A task whose runs another process is training (their locks in the store, see
    mtsearch.experiments.claims) waits until that process lets go, while the others train;
    the runs it stored meanwhile are not trained again, nor returned.
    progress(n) receives run-episodes as workers report them (in-process and pool) or a task's
    whole budget when it finishes (Dask).
    """
    check_int("executor", "workers", workers, 1, 4096)
    todo, seen = [], set()
    for s in specs:
        if s.key not in seen and not store.has(s):
            seen.add(s.key)
            todo.append(s)
    if not todo:
        return []
    if trainer is train_population:
        trainer = functools.partial(train_population, checkpoint_dir=partial_dir(store))
    address = scheduler_address(scheduler)
    if address is not None:
        failures, elsewhere = _run_dask(todo, store, address, device, progress, trainer)
    elif workers == 1:
        failures, elsewhere = _run_inline(todo, store, device, progress, trainer)
    else:
        failures, elsewhere = _run_pool(todo, store, workers, device, progress, trainer)
    if failures:
        lines = [f"{', '.join(s.name for s in task)}: {err!r}" for task, err in failures]
        raise ExecutorError(f"{len(failures)} task(s) failed:\n" + "\n".join(lines))
    return [s for s in todo if s.key not in elsewhere]


def _save(store: RunStore, task: Sequence[RunSpec], results: Sequence[RunResult]) -> None:
    expected = {s.key for s in task}
    got = {r.spec.key for r in results}
    if got != expected:
        raise ExecutorError(
            f"a task returned runs {sorted(got)} for specs {sorted(expected)}: the trainer "
            "must yield exactly one result per spec"
        )
    for r in results:
        store.save(r)
    discard_partial(partial_dir(store), [s.key for s in task])


def _episodes(task: Sequence[RunSpec]) -> int:
    return sum(int(s.algo_config.get("episodes", 1)) for s in task)


def _run_inline(todo, store, device, progress, trainer):
    failures = []
    claims = TaskClaims(store, plan_tasks(todo, 1, partial_dir(store)))
    for task, claim in claims.in_turn():
        with claim:
            try:
                results = list(trainer(task, device=device, progress=progress))
            except WriteError:
                raise  # a full disk fails every task alike: said once, where it happened
            except Exception as err:  # noqa: BLE001 - the other tasks still run; reported at the end
                failures.append((task, err))
                continue
            _save(store, task, results)
    return failures, claims.elsewhere


def _run_pool(todo, store, workers, device, progress, trainer):
    tasks = plan_tasks(todo, workers, partial_dir(store))
    claims = TaskClaims(store, tasks)
    slots = min(workers, len(tasks))
    ctx = multiprocessing.get_context("spawn")
    failures = []
    with ctx.Manager() as manager:
        q = manager.Queue() if progress is not None else None
        pool = ProcessPoolExecutor(max_workers=slots, mp_context=ctx, initializer=start_pool_worker)
        running: dict[Future, tuple[list[RunSpec], Any]] = {}
        try:
            while claims or running:
                # A task is claimed when a worker is free for it, so a second process on this
                # store takes the tasks this one has not started.
                while len(running) < slots and (taken := claims.take()) is not None:
                    running[pool.submit(run_task, taken[0], device, trainer, q)] = taken
                if not running:
                    claims.pause()
                    continue
                done, _ = wait(running, timeout=0.25, return_when=FIRST_COMPLETED)
                _drain(q, progress)
                for f in done:
                    task, claim = running.pop(f)
                    with claim:
                        err = f.exception()
                        if isinstance(err, WriteError):
                            raise err
                        if err is not None:
                            failures.append((task, err))
                        else:
                            _save(store, task, f.result())
            _drain(q, progress)
        except KeyboardInterrupt:
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            for _, claim in running.values():
                claim.release()
    return failures, claims.elsewhere


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """SIGTERM to each worker: a running task saves its state and ends, an idle worker ends.
    Needed where the signal reached this process alone (`kill`, `timeout`, `docker stop`):
    else shutting the pool down waits for every running task to finish training."""
    # ProcessPoolExecutor has no public way to signal its workers before Python 3.14.
    for process in list(pool._processes.values()):
        with contextlib.suppress(ProcessLookupError):
            os.kill(process.pid, signal.SIGTERM)


def _drain(q, progress) -> None:
    if q is None:
        return
    while True:
        try:
            progress(q.get_nowait())
        except queue_mod.Empty:
            return


def _run_dask(todo, store, address, device, progress, trainer):
    from distributed import Client, as_completed

    failures = []
    with Client(address) as client:
        workers = max(1, sum(client.nthreads().values()))
        claims = TaskClaims(store, plan_tasks(todo, workers, partial_dir(store)))
        running: dict[Any, tuple[list[RunSpec], Any]] = {}
        finished = as_completed()
        try:
            while claims or running:
                # Every task claimed goes to the cluster at once: its scheduler queues them.
                while (taken := claims.take()) is not None:
                    f = client.submit(run_task, taken[0], device, trainer, None, True, pure=False)
                    running[f] = taken
                    finished.add(f)
                # While a task is held by another process, look at it again after a pause.
                done = finished.next_batch(block=not claims) if running else []
                if not done:
                    claims.pause()
                for f in done:
                    task, claim = running.pop(f)
                    with claim:
                        if f.status == "error":
                            if isinstance(f.exception(), WriteError):
                                raise f.exception()
                            failures.append((task, f.exception()))
                            continue
                        _save(store, task, f.result())
                    if progress is not None:
                        progress(_episodes(task))
        finally:
            for _, claim in running.values():
                claim.release()
    return failures, claims.elsewhere
