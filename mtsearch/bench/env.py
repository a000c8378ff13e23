"""Environment throughput: numba kernels vs the Python reference, and JIT compile times.

Throughput is timed in CPU time of the benchmark thread (time.thread_time), so other load on
a shared machine does not count; on an idle machine it equals wall time. One thread, plus one
wall-clock row with the batch split over every core of the machine (BatchedSearchEnv threads).

With a baseline commit, the step of that commit's code is timed side by side with this tree's:
the commit's mtsearch/ is unpacked (git archive) into a temporary folder, and two interpreters,
one on each tree, run their own kernel_rate in alternation, so one slow spell hits both.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

import mtsearch
from mtsearch.config import EnvConfig
from mtsearch.env.batched import BatchedSearchEnv
from mtsearch.env.reference import ReferenceEnv

BATCH_SIZES = (1, 64, 1024)
GOAL_AGENT_STEPS = 8e6  # one thread, B = 1024, 3 agents x 15 targets
GOAL_RATIO = 300.0
# SPEC §7's task at the largest batch, timed in the same rounds as the paper's: each case's
# EnvConfig fields; its step may take at most GOAL_BEYOND_SLOWDOWN times the paper task's.
BEYOND_CASES = {
    "random_walk": {"target_motion": "random_walk"},
    "drift": {"target_motion": "drift"},
    "evasive": {"target_motion": "evasive"},
    "obstacles_4": {"n_obstacles": 4},
    "obstacles_8": {"n_obstacles": 8},
}
GOAL_BEYOND_SLOWDOWN = 1.5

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


# Serves kernel_rate of the tree on its PYTHONPATH: one JSON [B, seconds] per line in, one
# rate per line out, after compiling and warming up every batch size.
_RATE_SERVER = """
import json, sys
from mtsearch.bench.env import BATCH_SIZES, kernel_rate
from mtsearch.config import EnvConfig
config = EnvConfig()
for b in BATCH_SIZES:
    kernel_rate(config, b, 0.05)
print("ready", flush=True)
for line in sys.stdin:
    b, seconds = json.loads(line)
    print(json.dumps(kernel_rate(config, b, seconds)), flush=True)
"""

# The folder that holds the mtsearch package being run (a checkout's root).
TREE = Path(mtsearch.__file__).resolve().parents[1]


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


def _with_path(tree: Path) -> dict[str, str]:
    """os.environ with tree first on PYTHONPATH."""
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), *([path] if path else [])])}


def compile_seconds(tree: Path = TREE) -> tuple[float, float]:
    """Import + first calls in a fresh interpreter on tree's mtsearch: cold (empty numba
    cache), then warm."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**_with_path(tree), "NUMBA_CACHE_DIR": cache, "NUMBA_NUM_THREADS": "1"}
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


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(TREE), *args], capture_output=True, check=False)


def unpack_commit(commit: str, dest: Path) -> str | None:
    """Unpack mtsearch/ of commit into dest; None, or why it cannot be done."""
    try:
        top = _git("rev-parse", "--show-toplevel")
        if top.returncode != 0 or Path(top.stdout.decode().strip()).resolve() != TREE:
            return f"{TREE} is not the root of a git checkout"
        if _git("rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}").returncode != 0:
            return f"commit {commit} is not in this checkout"
        out = _git("archive", "--format=tar", commit, "mtsearch")
    except OSError as e:
        return f"git cannot run ({e})"
    if out.returncode != 0:
        return f"git archive {commit} failed: {out.stderr.decode(errors='replace').strip()}"
    with tarfile.open(fileobj=io.BytesIO(out.stdout)) as tar:
        tar.extractall(dest, filter="data")
    return None


class _RateServer:
    """An interpreter on tree's mtsearch that answers kernel_rate requests."""

    def __init__(self, tree: Path, log: Path) -> None:
        self._log = log
        with open(log, "w") as err:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _RATE_SERVER],
                env=_with_path(tree),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
            )

    def _line(self) -> str:
        line = self._proc.stdout.readline()
        if not line:
            tail = self._log.read_text().strip().splitlines()[-3:]
            raise RuntimeError("the timing interpreter stopped: " + " | ".join(tail))
        return line

    def ready(self) -> None:
        self._line()

    def rate(self, n_batch: int, seconds: float) -> float:
        self._proc.stdin.write(json.dumps([n_batch, seconds]) + "\n")
        self._proc.stdin.flush()
        return float(self._line())

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError):
            self._proc.stdin.close()
        self._proc.wait()


def side_by_side(commit: str, seconds: float, rounds: int) -> dict:
    """kernel_rate of this tree and of commit's code at each batch size, in alternating
    rounds (who goes first alternates too); ratios this/commit are medians over rounds."""
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp, "tree")
        why = unpack_commit(commit, old_tree)
        if why is not None:
            return {"commit": commit, "skipped": why}
        servers = {
            "this": _RateServer(TREE, Path(tmp, "this.log")),
            "base": _RateServer(old_tree, Path(tmp, "base.log")),
        }
        try:
            for server in servers.values():
                server.ready()
            per_round = {(side, b): [] for side in servers for b in BATCH_SIZES}
            part = seconds / rounds
            for r in range(rounds):
                for b in BATCH_SIZES:
                    for side in ("this", "base") if r % 2 == 0 else ("base", "this"):
                        per_round[side, b].append(servers[side].rate(b, part))
        except (RuntimeError, BrokenPipeError) as e:
            return {"commit": commit, "skipped": str(e)}
        finally:
            for server in servers.values():
                server.close()
        try:
            cold, warm = compile_seconds(old_tree)
        except subprocess.CalledProcessError as e:
            return {"commit": commit, "skipped": f"its compile run failed: {e.stderr[-200:]}"}
    ratios = {b: np.array(per_round["this", b]) / per_round["base", b] for b in BATCH_SIZES}
    return {
        "commit": commit,
        "agent_steps_per_s": {str(b): float(np.median(per_round["this", b])) for b in BATCH_SIZES},
        "baseline_agent_steps_per_s": {
            str(b): float(np.median(per_round["base", b])) for b in BATCH_SIZES
        },
        "ratio": {str(b): float(np.median(ratios[b])) for b in BATCH_SIZES},
        "ratio_range": {
            str(b): [float(ratios[b].min()), float(ratios[b].max())] for b in BATCH_SIZES
        },
        "baseline_compile_s": {"cold": cold, "warm": warm},
    }


def _side_rows(side: dict) -> list[list]:
    commit = side["commit"]
    if "skipped" in side:
        return [[f"baseline {commit}", f"skipped: {side['skipped']}", ""]]
    rows = []
    for b in BATCH_SIZES:
        rows.append(
            [f"step() agent-steps/s, B={b}, this tree", side["agent_steps_per_s"][str(b)], "1/s"]
        )
        rows.append(
            [
                f"step() agent-steps/s, B={b}, {commit}",
                side["baseline_agent_steps_per_s"][str(b)],
                "1/s",
            ]
        )
        rows.append([f"ratio this tree/{commit}, B={b}", side["ratio"][str(b)], "x"])
    rows.append([f"JIT compile, cold cache, {commit}", side["baseline_compile_s"]["cold"], "s"])
    rows.append([f"JIT compile, warm cache, {commit}", side["baseline_compile_s"]["warm"], "s"])
    return rows


def run(seconds: float = 1.5, rounds: int = 5, baseline: str | None = None) -> dict:
    """Kernel and reference timed in alternating rounds; rates and ratios are medians over
    rounds, so a slow spell of a shared machine hits both sides of a ratio alike. With a
    baseline commit, also side_by_side(baseline, seconds, rounds)."""
    config = EnvConfig()
    cores = os.cpu_count() or 1
    top_b = BATCH_SIZES[-1]
    part = seconds / rounds
    keys = (*BATCH_SIZES, "all")
    per_round: dict = {k: [] for k in (*keys, "ref", *BEYOND_CASES)}
    for _ in range(rounds):
        for b in BATCH_SIZES:
            per_round[b].append(kernel_rate(config, b, part))
        per_round["all"].append(kernel_rate(config, top_b, part, threads=cores))
        per_round["ref"].append(reference_rate(config, part))
        for name, fields in BEYOND_CASES.items():
            per_round[name].append(kernel_rate(config.replace(**fields), top_b, part))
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
    # Step time relative to the paper's task: its rate over the case's, median over rounds.
    slowdown = {
        name: float(np.median(np.array(per_round[top_b]) / per_round[name]))
        for name in BEYOND_CASES
    }
    for name in BEYOND_CASES:
        rows.append([f"step() agent-steps/s, B={top_b}, {name}", median[name], "1/s"])
        rows.append([f"step time {name} / paper task, B={top_b}", slowdown[name], "x"])
    rows.append(["JIT compile, cold cache", cold, "s"])
    rows.append(["JIT compile, warm cache", warm, "s"])
    top = rates[BATCH_SIZES[-1]]
    side = None
    if baseline:
        # More and longer rounds than above: at 0.3 s a round, the ratio of one tree's rate to
        # the other's ranged 0.6-1.2 at B = 1024 on a shared machine.
        side = side_by_side(baseline, 4 * seconds, 2 * rounds)
        rows += _side_rows(side)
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
        "beyond": {
            "batch": top_b,
            "cases": BEYOND_CASES,
            "agent_steps_per_s": {name: median[name] for name in BEYOND_CASES},
            "step_time_ratio": slowdown,
            "goal_step_time_ratio": GOAL_BEYOND_SLOWDOWN,
            "met": bool(max(slowdown.values()) <= GOAL_BEYOND_SLOWDOWN),
        },
        "baseline": side,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform()},
        "rows": rows,
    }
