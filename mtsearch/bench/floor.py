"""Train steps against their arithmetic: the multiply-adds they need at the machine's GEMM rate.

For each value-based baseline, one 5-seed train step (32 episodes per run, the paper's 3 × 15
config): its multiply-adds, counted by code from the shapes of every matmul the step runs
(`MacCounter`, a torch dispatch mode) on a batch of full-length episodes, then scaled to the
steps a batch of the stored runs' episode lengths actually has; the rate of one large fp32
matmul measured in the same run; their quotient, the floor; the measured step and the ratio.
Every timing is the fastest of alternating rounds (the machine may be shared), one thread.
Beside it the rollout: 5 seeds' ε-greedy episodes/s against the environment stepping alone,
and the updates of REINFORCE and MAPPO (5 runs) against theirs, for comparison (no goal).
"""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from mtsearch.algos.marl.buffer import EpisodeBuffer
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.registry import get_algorithm
from mtsearch.alloc import reuse_freed_memory
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv, observation_dim, state_dim

SEEDS, BATCH, T_MAX, EPISODES = 5, 32, 400, 10_000
GEMM_N = 2048  # the rate's matmul: 2048 × 2048 × 2048
ALGOS = ("iql", "vdn", "qmix", "qtran", "maven")  # the value-based baselines of Table 5
GOAL_RATIO = 1.5

aten = torch.ops.aten
# (op, index of its first matrix): the product's MACs are a.numel() · b.shape[-1].
_GEMMS = {aten.mm: 0, aten.bmm: 0, aten.addmm: 1, aten.baddbmm: 1, aten.addbmm: 1}
_GEMMS.update({aten.baddbmm_: 1, aten.addmm_: 1, aten.addbmm_: 1})


class MacCounter(TorchDispatchMode):
    """Sums the multiply-adds of every matmul dispatched while active (autograd's too)."""

    def __init__(self) -> None:
        super().__init__()
        self.macs = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        first = _GEMMS.get(func._overloadpacket)
        if first is not None:
            a, b = args[first], args[first + 1]
            self.macs += a.numel() * b.shape[-1]
        return func(*args, **(kwargs or {}))


def stored_lengths(algo: str, root: str = "results/runs") -> np.ndarray | None:
    """Training episode lengths of the stored Table 5 runs of `algo` (their second half, when
    the buffer is full), pooled over seeds; None when none is stored."""
    from mtsearch.runs import RunStore

    store, out = RunStore(root), []
    for path in sorted(store.root.glob(f"{algo}-*.json")) if store.root.exists() else []:
        run = store.load_path(path)
        if run.spec.env == EnvConfig() and "length" in run.curves:
            lengths = np.asarray(run.curves["length"], dtype=np.int64)
            out.append(lengths[len(lengths) // 2 :])
    return np.concatenate(out) if out else None


def filled_buffer(lengths: np.ndarray, device="cpu") -> EpisodeBuffer:
    """BATCH episodes per run of random values with the given lengths [K, BATCH]; episodes
    shorter than T_MAX end terminated."""
    env = EnvConfig()
    n, d, s = env.n_agents, observation_dim(env.n_agents), state_dim(env.n_agents, env.n_targets)
    k = lengths.shape[0]
    rng = np.random.default_rng(0)
    steps = np.arange(T_MAX)
    mask = (steps < lengths[..., None]).astype(np.float32)
    buf = EpisodeBuffer(k, BATCH, T_MAX, n, d, s, device)
    buf.insert(
        {
            "obs": rng.uniform(-1, 1, (k, BATCH, T_MAX + 1, n, d)).astype(np.float32),
            "state": rng.uniform(-1, 1, (k, BATCH, T_MAX + 1, s)).astype(np.float32),
            "actions": rng.integers(0, 3, (k, BATCH, T_MAX, n)) * mask[..., None].astype(int),
            "reward": rng.normal(-3, 1, (k, BATCH, T_MAX)).astype(np.float32) * mask,
            "terminated": ((steps == lengths[..., None] - 1) & (lengths[..., None] < T_MAX)).astype(
                np.float32
            ),
            "mask": mask,
            "noise": rng.integers(0, 2, (k, BATCH)),
        }
    )
    return buf


def _learner(name: str, device) -> QLearner:
    """The registered algorithm's learner at its defaults, 5 seeds, the paper's config."""
    algo = get_algorithm(name)
    cfg = algo.config_cls(buffer_size=BATCH)
    env = EnvConfig()
    n = env.n_agents
    return QLearner(
        algo.mixer_cls,
        cfg,
        n,
        env.n_actions,
        observation_dim(n),
        state_dim(n, env.n_targets),
        list(range(SEEDS)),
        [env.gamma] * SEEDS,
        device,
        cfg.noise_dim if algo.noise else 0,
    )


def gemm_rate() -> float:
    """Multiply-adds per second of one large fp32 matmul (fastest of three)."""
    a, b = torch.randn(GEMM_N, GEMM_N), torch.randn(GEMM_N, GEMM_N)
    a @ b
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return GEMM_N**3 / best


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _rollout_rates(device, rounds: int) -> dict[str, float]:
    """5 seeds' rollout episodes/s (ε = 1, i.e. full-length episodes) against the env alone."""
    env_cfg = EnvConfig()
    lr = _learner("qmix", device)
    env = BatchedSearchEnv(env_cfg, num_envs=SEEDS, seed=list(range(SEEDS)))
    rngs = [np.random.default_rng(i) for i in range(SEEDS)]
    roll = lambda: lr.controller.rollout(lr.params, [env], np.ones(SEEDS), rngs)  # noqa: E731
    actions = np.random.default_rng(0).integers(0, env_cfg.n_actions, (T_MAX, SEEDS, 3))

    def env_only() -> None:
        env.reset()
        for a in actions:
            env.step(a)
            if env.done.all():
                break

    best = {"rollout": float("inf"), "env": float("inf")}
    roll(), env_only()
    for _ in range(rounds):
        best["rollout"] = min(best["rollout"], _timed(roll))
        best["env"] = min(best["env"], _timed(env_only))
    return {name: SEEDS / s for name, s in best.items()}


def _reinforce_update(device, rounds: int) -> dict:
    """REINFORCE's update of 5 runs after one episode each: multiply-adds of its torch matmuls
    (over T_max rows, scaled to the episodes' steps) plus its numba BPTT's per-row products
    d logits·W_headᵀ and dgh·W_hhᵀ, from the weights' shapes."""
    from mtsearch.algos.reinforce import ReinforceConfig, ReinforceTrainer

    env = EnvConfig(start="distributed")
    tr = ReinforceTrainer([env] * SEEDS, [ReinforceConfig()] * SEEDS, list(range(SEEDS)))
    stack, update = tr.stack, tr.stack.accumulate_grads
    seen: dict[str, list] = {"s": [], "macs": [], "real": []}

    def timed_update(xs, rec, lengths, loss_fn):
        k, t, r, _ = xs.shape
        counter = MacCounter()
        with counter:
            update(xs, rec, lengths, loss_fn)
        t0 = time.perf_counter()
        out = update(xs, rec, lengths, loss_fn)
        seen["s"].append(time.perf_counter() - t0)
        real = int(np.sum(lengths)) * r  # rows of real steps, all runs
        numba = sum(_per_row(stack.params[w]) for w in ("w_head", "w_hh")) * real
        seen["macs"].append(counter.macs * np.sum(lengths) / (k * t) + numba)
        seen["real"].append(float(np.mean(lengths)))
        return out

    stack.accumulate_grads = timed_update
    for ep in range(rounds + 1):
        tr._train_batch(ep)
    return _update_result(seen, skip_first=True)


def _per_row(w: torch.Tensor) -> int:
    """Multiply-adds of one row through run-stacked weights w [K, in, out], per run."""
    return int(w.shape[-2] * w.shape[-1])


def _mappo_update(device, rounds: int) -> dict:
    """MAPPO's PPO update of 5 runs after one batch each (the batch minus its rollout),
    multiply-adds scaled from all steps to the valid ones."""
    from mtsearch.bench.mappo import _trainer

    tr = _trainer()
    rollout = tr._rollout
    seen: dict[str, list] = {"s": [], "macs": [], "real": [], "roll_s": [], "roll_macs": []}
    counter = MacCounter()

    def timed_rollout(episode):
        before, t0 = counter.macs, time.perf_counter()
        b = rollout(episode)
        seen["roll_s"].append(time.perf_counter() - t0)
        seen["roll_macs"].append(counter.macs - before)
        valid = b["valid"]
        seen["real"].append(float(valid.sum(1).mean()))
        seen["frac"] = float(valid.mean())
        return b

    tr._rollout = timed_rollout
    e = tr.cfg.rollout_threads
    for b in range(rounds + 1):
        counter.macs = 0
        with counter:
            t0 = time.perf_counter()
            tr._train_batch(b * e)
            wall = time.perf_counter() - t0
        seen["s"].append(wall - seen["roll_s"][-1])
        seen["macs"].append((counter.macs - seen["roll_macs"][-1]) * seen["frac"])
    return _update_result(seen, skip_first=True)


def _update_result(seen: dict, skip_first: bool) -> dict:
    first = 1 if skip_first and len(seen["s"]) > 1 else 0
    i = first + int(np.argmin(seen["s"][first:]))
    return {"step_s": seen["s"][i], "macs": seen["macs"][i], "mean_length": seen["real"][i]}


def _step_server(conn, threads: int) -> None:
    """A process timing 5-seed QMIX steps (full-length batch) on request, on `threads`."""
    reuse_freed_memory()
    torch.set_num_threads(threads)
    lr = _learner("qmix", "cpu")
    buf = filled_buffer(np.full((SEEDS, BATCH), T_MAX))
    batch = buf.sample([np.random.default_rng(i) for i in range(SEEDS)], BATCH)
    lr.train_step(batch, 1)
    while conn.recv():
        conn.send(_timed(lambda: lr.train_step(batch, 1)))


def _thread_scaling(rounds: int) -> dict[str, float]:
    """Train steps per second of two one-thread processes stepping at once (two algorithms on
    two workers) against one process on two threads."""
    ctx = multiprocessing.get_context("spawn")
    servers = []
    for threads in (1, 1, 2):
        mine, theirs = ctx.Pipe()
        proc = ctx.Process(target=_step_server, args=(theirs, threads))
        proc.start()
        servers.append((mine, proc))
    pair, alone = servers[:2], servers[2]
    best_pair, best_alone = float("inf"), float("inf")
    try:
        for _ in range(rounds + 1):
            for conn, _ in pair:
                conn.send(True)
            best_pair = min(best_pair, max(conn.recv() for conn, _ in pair))
            alone[0].send(True)
            best_alone = min(best_alone, alone[0].recv())
    finally:
        for conn, proc in servers:
            conn.send(False)
            proc.join()
    return {"two_processes_one_thread": 2 / best_pair, "one_process_two_threads": 1 / best_alone}


def run(device: str = "cpu", rounds: int = 3) -> dict:
    """Measure every Q-learner's floor and ratio, and the rollout (a few minutes)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    reuse_freed_memory()
    try:
        return _measure(torch.device(device), rounds)
    finally:
        torch.set_num_threads(threads)


def _measure(device: torch.device, rounds: int) -> dict:
    out: dict = {
        "device": str(device),
        "threads": 1,
        "load_average_1min_at_start": os.getloadavg()[0],
        "shape": {"seeds": SEEDS, "batch_episodes": BATCH, "max_steps": T_MAX},
        "goal_ratio": GOAL_RATIO,
        "algos": {},
    }
    rng = np.random.default_rng(0)
    rate = gemm_rate()
    rows = []
    for algo in ALGOS:
        stored = stored_lengths(algo)
        full = np.full((SEEDS, BATCH), T_MAX)
        real = full if stored is None else rng.choice(stored, (SEEDS, BATCH))
        lr = _learner(algo, device)
        batches = {}
        for name, lengths in (("full", full), ("stored lengths", real)):
            buf = filled_buffer(lengths, device)
            batches[name] = buf.sample([np.random.default_rng(i) for i in range(SEEDS)], BATCH)
        with MacCounter() as counter:
            lr.train_step(batches["full"], 1)
        per_step = counter.macs / full.sum()  # multiply-adds per episode step, all rows real
        best = {name: float("inf") for name in batches}
        for _ in range(rounds):
            rate = max(rate, gemm_rate())
            for name, batch in batches.items():
                best[name] = min(best[name], _timed(lambda b=batch, lr=lr: lr.train_step(b, 1)))
        res = {"gemm_mac_per_s": rate, "mac_per_episode_step": float(per_step)}
        for name, lengths in (("full", full), ("stored lengths", real)):
            macs = per_step * lengths.sum()
            floor = macs / rate
            res[name] = {
                "mean_length": float(lengths.mean()),
                "macs": float(macs),
                "floor_s": float(floor),
                "step_s": best[name],
                "ratio": float(best[name] / floor),
            }
            label = f"{algo} 5-seed step, {name}: ratio to floor"
            rows.append([label, res[name]["ratio"], "x"])
        rows.append([f"{algo} 5-seed step, stored lengths", best["stored lengths"], "s"])
        rows.append([f"{algo} floor, stored lengths", float(res["stored lengths"]["floor_s"]), "s"])
        res["lengths_from"] = "stored runs" if stored is not None else "none stored: full"
        out["algos"][algo] = res
    for algo, measure in (("reinforce-ap", _reinforce_update), ("mappo", _mappo_update)):
        res = measure(device, rounds)
        res["floor_s"] = res["macs"] / rate
        res["ratio"] = res["step_s"] / res["floor_s"]
        out["updates"] = {**out.get("updates", {}), algo: res}
        rows.append([f"{algo} 5-run update: ratio to floor", res["ratio"], "x"])
    out["gemm_mac_per_s"] = rate
    rates = _rollout_rates(device, rounds)
    # One 5-seed task of Table 5 per algorithm: a rollout round and a train step per episode,
    # plus the protocols' greedy episodes (51 checkpoints + 500 final per run) at rollout speed.
    per_round = {
        a: r["stored lengths"]["step_s"] + SEEDS / rates["rollout"] for a, r in out["algos"].items()
    }
    evaluation = (51 + 500) * SEEDS / rates["rollout"]
    hours = {a: (EPISODES * s + evaluation) / 3600 for a, s in per_round.items()}
    out["table5_task_hours"] = hours
    rows += [[f"{a} 5-seed task of Table 5, projected", h, "h"] for a, h in hours.items()]
    rows.append(["Table 5's five tasks on 2 workers, projected", sum(hours.values()) / 2, "h"])
    if device.type == "cpu" and (os.cpu_count() or 1) >= 2:
        scaling = _thread_scaling(rounds)
        out["qmix_steps_per_s_on_2_cores"] = scaling
        rows += [
            ["qmix steps/s, 2 processes x 1 thread", scaling["two_processes_one_thread"], "1/s"],
            ["qmix steps/s, 1 process x 2 threads", scaling["one_process_two_threads"], "1/s"],
        ]
    out["rollout_episodes_per_s_5_seeds"] = rates["rollout"]
    out["env_alone_episodes_per_s_5_envs"] = rates["env"]
    rows.insert(0, ["fp32 GEMM 2048^3, one thread", rate / 1e9, "G MAC/s"])
    rows += [
        ["rollout episodes/s, 5 seeds (eps = 1)", rates["rollout"], "1/s"],
        ["env alone, same 5 envs", rates["env"], "1/s"],
    ]
    out["rows"] = rows
    return out
