"""Speed of the value-based baselines (paper §5.4, issue 4), for `make bench`.

Measures QMIX train steps/s on the paper's shape (batch 32 episodes × 400 steps, 3 agents,
15 targets) for one run and for 5 seeds batched, against a naive PyMARL-style learner (one
nn.Module per run, one agent forward per time step, target network run separately) timed in
the same process on the same batch, plus rollout episodes/s, and projects the wall time of
Table 5 (5 algorithms × 5 seeds × 10 000 episodes, one train step per episode). First it
times 5-seed QMIX and QTRAN train steps under glibc's allocation against the workers' heap
reuse (mtsearch.alloc); everything after runs with heap reuse, as the workers do.
"""

from __future__ import annotations

import copy
import json
import multiprocessing
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mtsearch.algos.marl.config import QMixConfig, QTranConfig
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.marl.mixers import QMixer, QTranBase
from mtsearch.alloc import reuse_freed_memory
from mtsearch.bench.floor import filled_buffer
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv, observation_dim, state_dim

T_MAX, BATCH, SEEDS, EPISODES, ALGOS = 400, 32, 5, 10_000, 5


def _time_interleaved(fns: dict, budget_s: float, min_rounds: int = 3) -> dict:
    """Fastest seconds per call of each fn, timed in alternating rounds after one warm-up.

    Alternating puts every candidate under the same background load; the minimum is used
    because on a shared machine other processes only ever add time.
    """
    for fn in fns.values():
        fn()
    best = {name: float("inf") for name in fns}
    rounds, start = 0, time.perf_counter()
    while rounds < min_rounds or time.perf_counter() - start < budget_s:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
        rounds += 1
    return best


class _NaiveAgent(nn.Module):
    def __init__(self, input_dim: int, n_actions: int, hidden: int = 64) -> None:
        super().__init__()
        self.fc1 = nn.Linear(input_dim, hidden)
        self.rnn = nn.GRUCell(hidden, hidden)
        self.fc2 = nn.Linear(hidden, n_actions)

    def forward(self, x, h):
        h = self.rnn(F.relu(self.fc1(x)), h)
        return self.fc2(h), h


class _NaiveQMixer(nn.Module):
    def __init__(self, n: int, s: int, embed: int = 32, hyper: int = 64) -> None:
        super().__init__()
        self.n, self.embed = n, embed
        self.w1 = nn.Sequential(nn.Linear(s, hyper), nn.ReLU(), nn.Linear(hyper, n * embed))
        self.b1 = nn.Linear(s, embed)
        self.wf = nn.Sequential(nn.Linear(s, hyper), nn.ReLU(), nn.Linear(hyper, embed))
        self.v = nn.Sequential(nn.Linear(s, embed), nn.ReLU(), nn.Linear(embed, 1))

    def forward(self, q, s):
        bs = q.shape[0]
        s = s.reshape(-1, s.shape[-1])
        q = q.reshape(-1, 1, self.n)
        w1 = self.w1(s).abs().view(-1, self.n, self.embed)
        hidden = F.elu(torch.bmm(q, w1) + self.b1(s).view(-1, 1, self.embed))
        y = torch.bmm(hidden, self.wf(s).abs().view(-1, self.embed, 1)) + self.v(s).view(-1, 1, 1)
        return y.view(bs, -1)


class NaiveQMixLearner:
    """PyMARL's q_learner loop as published: per-t agent calls, inputs rebuilt each step."""

    def __init__(self, n: int, d: int, s: int, n_actions: int, device) -> None:
        self.n, self.n_actions, self.device = n, n_actions, device
        self.agent = _NaiveAgent(d + n + n_actions, n_actions).to(device)
        self.mixer = _NaiveQMixer(n, s).to(device)
        self.target_agent = copy.deepcopy(self.agent)
        self.target_mixer = copy.deepcopy(self.mixer)
        self.params = list(self.agent.parameters()) + list(self.mixer.parameters())
        self.opt = torch.optim.RMSprop(self.params, lr=5e-4, alpha=0.99, eps=1e-5)

    def _mac_out(self, agent, obs, actions_onehot):
        bs, t1 = obs.shape[:2]
        h = torch.zeros(bs * self.n, 64, device=self.device)
        ids = torch.eye(self.n, device=self.device).expand(bs, -1, -1)
        outs = []
        for t in range(t1):
            last = actions_onehot[:, t - 1] if t > 0 else torch.zeros_like(actions_onehot[:, 0])
            x = torch.cat([obs[:, t], ids, last], dim=-1).reshape(bs * self.n, -1)
            q, h = agent(x, h)
            outs.append(q.view(bs, self.n, -1))
        return torch.stack(outs, dim=1)

    def train_step(self, obs, state, actions, reward, terminated, mask) -> None:
        onehot = F.one_hot(actions, self.n_actions).float()
        mac_out = self._mac_out(self.agent, obs, onehot)
        chosen = mac_out[:, :-1].gather(3, actions[..., None]).squeeze(3)
        with torch.no_grad():
            target_out = self._mac_out(self.target_agent, obs, onehot)[:, 1:]
        best = mac_out[:, 1:].detach().argmax(3, keepdim=True)
        target_max = target_out.gather(3, best).squeeze(3)
        q_tot = self.mixer(chosen, state[:, :-1])
        target_tot = self.target_mixer(target_max, state[:, 1:])
        y = reward + 0.95 * (1 - terminated) * target_tot
        loss = (((q_tot - y.detach()) * mask) ** 2).sum() / mask.sum()
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, 10.0)
        self.opt.step()


def run(device: str = "cpu", budget_s: float = 20.0) -> dict:
    """Measure, project, and return the figures of results/bench/baselines.json."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    # One intra-op thread: the matrices are small and the machine's cores are shared.
    torch.set_num_threads(1)
    try:
        return _measure(device, budget_s)
    finally:
        torch.set_num_threads(threads)


def _measure(device: str, budget_s: float) -> dict:
    env_cfg = EnvConfig()
    n, m = env_cfg.n_agents, env_cfg.n_targets
    d, s = observation_dim(n), state_dim(n, m)
    cfg = QMixConfig(buffer_size=BATCH)
    out: dict = {
        "device": str(device),
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "shape": {"batch_episodes": BATCH, "steps": T_MAX, "n_agents": n, "n_targets": m},
    }
    # Measured first; the rest then runs with heap reuse on, as the training workers do.
    out["heap_reuse"] = _heap_reuse(device, budget_s)
    fns = {}
    for k, block in ((1, 1), (SEEDS, 1), (SEEDS, SEEDS)):
        buf = filled_buffer(np.full((k, BATCH), T_MAX), device)
        lr = QLearner(QMixer, cfg, n, 3, d, s, list(range(k)), [0.95] * k, device, run_block=block)
        rngs = [np.random.default_rng(i) for i in range(k)]

        def step(lr=lr, buf=buf, rngs=rngs):
            lr.train_step(buf.sample(rngs, BATCH), 1)

        fns[k, block] = step
    b = filled_buffer(np.full((1, BATCH), T_MAX), device).sample([np.random.default_rng(0)], BATCH)
    naive = NaiveQMixLearner(n, d, s, 3, device)
    args = (b.obs[0], b.state[0], b.actions[0], b.reward[0], b.terminated[0], b.mask[0])
    fns["naive"] = lambda: naive.train_step(*args)
    sec = _time_interleaved(fns, budget_s)
    naive_s = sec["naive"]
    # Run-steps per second: a population step of 5 seeds counts 5.
    out["qmix_train_steps_per_s_single_run"] = 1.0 / sec[1, 1]
    out["qmix_train_steps_per_s_5_seeds_batched"] = SEEDS / sec[SEEDS, 1]
    out["qmix_train_steps_per_s_5_seeds_one_block"] = SEEDS / sec[SEEDS, SEEDS]
    best_block = min((1, SEEDS), key=lambda blk: sec[SEEDS, blk])
    out["run_block_used_for_projection"] = best_block
    population_step_s = sec[SEEDS, best_block]
    out["naive_pymarl_train_steps_per_s"] = 1.0 / naive_s
    out["speedup_single_run"] = naive_s / sec[1, 1]
    out["speedup_5_seeds_batched"] = SEEDS * naive_s / population_step_s

    # Rollout: 5 seeds × 1 env, one acting kernel call per step, ε = 1 (full episodes).
    env = BatchedSearchEnv(env_cfg, num_envs=SEEDS, seed=list(range(SEEDS)))
    lr = QLearner(QMixer, cfg, n, 3, d, s, list(range(SEEDS)), [0.95] * SEEDS, device)
    rngs = [np.random.default_rng(i) for i in range(SEEDS)]
    roll = {"rollout": lambda: lr.controller.rollout(lr.params, [env], np.ones(SEEDS), rngs)}
    roll_s = _time_interleaved(roll, budget_s / 4, 2)["rollout"]
    out["rollout_episodes_per_s_5_seeds"] = SEEDS / roll_s

    # Table 5, per algorithm: one population of 5 seeds, 10 000 rounds of (a 5-env rollout +
    # one batched train step), plus 51 checkpoint rounds and the final protocol's 5 × 500
    # greedy episodes (costed as rollout rounds of 5 episodes).
    rollouts = (EPISODES + 51 + 500) * roll_s
    train_batched = EPISODES * population_step_s
    train_naive = SEEDS * EPISODES * naive_s
    out["table5_projection"] = {
        "runs": ALGOS * SEEDS,
        "episodes_per_run": EPISODES,
        "assumes": "every algorithm costs what QMIX costs; every episode lasts 400 steps",
        "hours_batched": ALGOS * (rollouts + train_batched) / 3600.0,
        "hours_naive_train_loop": ALGOS * (rollouts + train_naive) / 3600.0,
        "hours_rollouts_only": ALGOS * rollouts / 3600.0,
    }
    out["rows"] = [
        ["QMIX run-train-steps/s, 5 seeds batched", SEEDS / population_step_s, "1/s"],
        ["naive PyMARL train steps/s", 1.0 / naive_s, "1/s"],
        ["ratio batched/naive, 5 seeds", out["speedup_5_seeds_batched"], "x"],
        ["rollout episodes/s, 5 seeds", out["rollout_episodes_per_s_5_seeds"], "1/s"],
        ["Table 5 projection, batched", out["table5_projection"]["hours_batched"], "h"],
    ]
    for key, t in out["heap_reuse"].items():
        if isinstance(t, dict):
            algo = key.split("_")[0].upper()
            out["rows"] += [
                [f"{algo} 5-seed step, glibc allocation", t["glibc"], "s"],
                [f"{algo} 5-seed step, heap reuse", t["heap_reuse"], "s"],
                [f"ratio glibc/heap reuse, {algo}", t["speedup"], "x"],
            ]
    return out


MIXERS = {"qmix": (QMixer, QMixConfig), "qtran": (QTranBase, QTranConfig)}


def _step_server(conn, algo: str, on: bool, device: str) -> None:
    """A process that times 5-seed train steps of `algo` on request, its allocator set first:
    allocator state cannot be switched back within one process (the heap keeps its blocks)."""
    if on:
        reuse_freed_memory()
    torch.set_num_threads(1)
    n, m = EnvConfig().n_agents, EnvConfig().n_targets
    mixer, cfg_cls = MIXERS[algo]
    lr = QLearner(
        mixer,
        cfg_cls(buffer_size=BATCH),
        n,
        3,
        observation_dim(n),
        state_dim(n, m),
        list(range(SEEDS)),
        [0.95] * SEEDS,
        device,
    )
    buf = filled_buffer(np.full((SEEDS, BATCH), T_MAX), device)
    rngs = [np.random.default_rng(i) for i in range(SEEDS)]
    while conn.recv():
        t0 = time.perf_counter()
        lr.train_step(buf.sample(rngs, BATCH), 1)
        conn.send(time.perf_counter() - t0)


def _heap_reuse(device, budget_s: float) -> dict:
    """5-seed QMIX and QTRAN train steps under glibc's allocation and under the workers' heap
    reuse (mtsearch.alloc), each in its own process, timed in alternating rounds."""
    if not reuse_freed_memory():
        return {"skipped": "no glibc mallopt here"}
    ctx = multiprocessing.get_context("spawn")
    out = {}
    for algo in MIXERS:
        servers = {}
        for on in (False, True):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_step_server, args=(theirs, algo, on, str(device)))
            proc.start()
            servers[on] = (mine, proc)

        def timed(on, servers=servers):
            servers[on][0].send(True)
            return servers[on][0].recv()

        try:
            best = {on: min(timed(on) for _ in range(2)) for on in servers}  # warm-up too
            start = time.perf_counter()
            while time.perf_counter() - start < budget_s / len(MIXERS):
                best = {on: min(best[on], timed(on)) for on in servers}
        finally:
            for conn, proc in servers.values():
                conn.send(False)
                proc.join()
        out[f"{algo}_5_seeds_step_s"] = {
            "glibc": best[False],
            "heap_reuse": best[True],
            "speedup": best[False] / best[True],
        }
    return out


def main() -> None:
    res = run()
    path = Path("results/bench/baselines.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    print(json.dumps(res, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
