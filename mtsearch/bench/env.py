"""Environment throughput: numba kernels vs the Python reference, and JIT compile times.

Throughput is timed in CPU time of the benchmark thread (time.thread_time), so other load on
a shared machine does not count; on an idle machine it equals wall time. One thread, plus one
wall-clock row with the batch split over every core of the machine (BatchedSearchEnv threads).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from mtsearch.config import EnvConfig
from mtsearch.env.batched import BatchedSearchEnv
from mtsearch.env.reference import ReferenceEnv

BATCH_SIZES = (1, 64, 1024)
GOAL_AGENT_STEPS = 8e6  # one thread, B = 1024, 3 agents x 15 targets
GOAL_RATIO = 300.0

_COMPILE_SNIPPET = """
import time
t0 = time.perf_counter()
import numpy as np
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv
env = BatchedSearchEnv(EnvConfig(), 2, seed=0)
env.reset()
env.step(np.zeros((2, 3), np.int64))
env.reset(np.array([True, False]))
env.set_state(t=1)
env.state()
print(time.perf_counter() - t0)
"""


def _actions(n_batch: int, n_agents: int, steps: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 3, (steps, n_batch, n_agents))


def kernel_rate(config: EnvConfig, n_batch: int, seconds: float, threads: int = 1) -> float:
    """Agent-steps per CPU second of BatchedSearchEnv.step (random actions); with threads > 1
    per wall-clock second, since the other threads' time is not the caller's.

    Finished envs are restarted after each step outside the timed part, so every timed
    env-step is a real one (a done env's no-op step would flatter the rate).
    """
    clock = time.thread_time if threads == 1 else time.perf_counter
    env = BatchedSearchEnv(config, n_batch, seed=0, threads=threads)
    acts = _actions(n_batch, config.n_agents, 256)
    env.reset()
    env.step(acts[0])
    env.reset()
    steps = 0
    busy = 0.0
    while busy < seconds:
        for k in range(len(acts)):
            t0 = clock()
            env.step(acts[k])
            busy += clock() - t0
            steps += 1
            if env.done.any():
                env.reset(env.done.copy())
    return steps * n_batch * config.n_agents / busy


def reference_rate(config: EnvConfig, seconds: float) -> float:
    """Agent-steps per CPU second of the plain-Python reference on the same work.

    Timed per stretch of steps between resets, not per step: a clock read costs ~0.4 µs,
    which per step would add ~1 % to the reference's time and flatter the ratio.
    """
    env = ReferenceEnv(config, seed=0, stream=0)
    acts = _actions(1, config.n_agents, 256)[:, 0]
    env.reset()
    steps = 0
    busy = 0.0
    while busy < seconds:
        t0 = time.thread_time()
        for a in acts:
            env.step(a)
            steps += 1
            if env.done:
                busy += time.thread_time() - t0
                env.reset()
                t0 = time.thread_time()
        busy += time.thread_time() - t0
    return steps * config.n_agents / busy


def _range(kernel: list[float], ref: np.ndarray) -> list[float]:
    r = np.array(kernel) / ref
    return [float(r.min()), float(r.max())]


def compile_seconds() -> tuple[float, float]:
    """Import + first calls in a fresh interpreter: cold (empty numba cache), then warm."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "NUMBA_NUM_THREADS": "1"}
        times = []
        for _ in range(2):
            out = subprocess.run(
                [sys.executable, "-c", _COMPILE_SNIPPET],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            times.append(float(out.stdout.strip().splitlines()[-1]))
    return times[0], times[1]


def run(seconds: float = 1.5, rounds: int = 5) -> dict:
    """Kernel and reference timed in alternating rounds; rates and ratios are medians over
    rounds, so a slow spell of a shared machine hits both sides of a ratio alike."""
    config = EnvConfig()
    cores = os.cpu_count() or 1
    top_b = BATCH_SIZES[-1]
    part = seconds / rounds
    keys = (*BATCH_SIZES, "all")
    per_round: dict = {k: [] for k in (*keys, "ref")}
    for _ in range(rounds):
        for b in BATCH_SIZES:
            per_round[b].append(kernel_rate(config, b, part))
        per_round["all"].append(kernel_rate(config, top_b, part, threads=cores))
        per_round["ref"].append(reference_rate(config, part))
    ref_rounds = np.array(per_round["ref"])
    median = {k: float(np.median(v)) for k, v in per_round.items()}
    ratio = {k: float(np.median(np.array(per_round[k]) / ref_rounds)) for k in keys}
    rates, ref, all_cores = {b: median[b] for b in BATCH_SIZES}, median["ref"], median["all"]
    cold, warm = compile_seconds()
    rows = []
    for b in BATCH_SIZES:
        rows.append([f"step() agent-steps/s, B={b}", rates[b], "1/s"])
    rows.append([f"step() agent-steps/s, B={top_b}, {cores} threads (wall)", all_cores, "1/s"])
    rows.append(["reference agent-steps/s", ref, "1/s"])
    for b in BATCH_SIZES:
        rows.append([f"ratio kernel/reference, B={b}", ratio[b], "x"])
    rows.append([f"ratio kernel/reference, B={top_b}, {cores} threads", ratio["all"], "x"])
    rows.append(["JIT compile, cold cache", cold, "s"])
    rows.append(["JIT compile, warm cache", warm, "s"])
    top = rates[BATCH_SIZES[-1]]
    return {
        "config": {"n_agents": config.n_agents, "n_targets": config.n_targets, "threads": 1},
        "timer": "thread CPU time; compile times are wall time of a fresh interpreter",
        "agent_steps_per_s": {str(b): rates[b] for b in BATCH_SIZES},
        "reference_agent_steps_per_s": ref,
        "ratio": {str(b): ratio[b] for b in BATCH_SIZES},
        "all_cores": {"threads": cores, "agent_steps_per_s": all_cores, "ratio": ratio["all"]},
        "rounds": {"count": rounds, "ratio_range_1024": _range(per_round[top_b], ref_rounds)},
        "compile_s": {"cold": cold, "warm": warm},
        "goal": {
            "agent_steps_per_s_at_1024": GOAL_AGENT_STEPS,
            "ratio": GOAL_RATIO,
            "met_rate": bool(top >= GOAL_AGENT_STEPS),
            "met_ratio": bool(ratio[top_b] >= GOAL_RATIO),
            "met_ratio_all_cores": bool(ratio["all"] >= GOAL_RATIO),
        },
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform()},
        "rows": rows,
    }
