"""Training throughput of improved REINFORCE on the paper config (3 x 15, distributed, T_max 400).

Measures the population engine at K = 1 and K = 25 runs, a naive trainer in the same process
(one env, one torch GRUCell forward per step with autograd, one update per episode), the
greedy evaluation rate, and projects the wall time of the paper's REINFORCE part.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch

from mtsearch.algos.policy import RecurrentPolicy, build_inputs, input_dim
from mtsearch.algos.reinforce import (
    ReinforceConfig,
    ReinforceTrainer,
    StackGreedyPolicy,
    discounted_returns,
    mixed_log_prob,
)
from mtsearch.algos.selection import Selector
from mtsearch.config import EnvConfig
from mtsearch.protocol import FINAL_STREAM, run_episodes

PAPER_RUNS = 100  # ≈ the REINFORCE runs of SPEC §5 (5.2.1: 50, 5.2.2/5.2.3: ≈ 50 more)
PAPER_EPISODES = 10000
CHECKPOINTS = 51
FINAL_EPISODES = 500


# SPEC §2.1 S1 on-policy: the action sampled from Eq. 21's score, the loss on its log q.
SAMPLED = {"preference_action": "sample", "log_prob": "behaviour"}


def _engine_rate(k: int, episodes: int, **readings) -> tuple[float, float]:
    """Training episodes per wall second and per CPU second of a K-run population."""
    env = EnvConfig()
    cfg = ReinforceConfig(episodes=episodes + 1, checkpoints=2, **readings)
    tr = ReinforceTrainer([env] * k, [cfg] * k, list(range(k)))
    tr._train_batch(0)
    start, cpu = time.perf_counter(), time.process_time()
    for ep in range(1, episodes + 1):
        tr._train_batch(ep)
    return k * episodes / (time.perf_counter() - start), k * episodes / (time.process_time() - cpu)


def _naive_rate(episodes: int) -> float:
    """One env, one torch forward per step (autograd graph kept), update after each episode."""
    from mtsearch.env import BatchedSearchEnv, observation_dim

    env_cfg = EnvConfig()
    n, a = env_cfg.n_agents, env_cfg.n_actions
    torch.manual_seed(0)
    net = RecurrentPolicy(input_dim(observation_dim(n), n, a), 64, a)
    opt = torch.optim.RMSprop(net.parameters(), lr=1e-4)
    env = BatchedSearchEnv(env_cfg, num_envs=1, seed=0)
    sel = Selector([0], ["preference"], [0.95], n, a)
    gamma = np.array([env_cfg.gamma])

    def episode() -> None:
        obs = env.reset()
        sel.reset()
        h = torch.zeros(n, 64)
        last = np.full((1, n), -1, dtype=np.int64)
        logps, rewards = [], []
        eps = torch.tensor([0.25])
        while not env.done[0]:
            x = torch.from_numpy(build_inputs(obs, last, a)[0])
            logits, h = net(x, h)
            probs = torch.softmax(logits.detach(), -1).numpy()[None]
            actions = sel(probs, np.array([0.25]), np.array([True])).copy()
            act = torch.from_numpy(actions[0])
            logps.append(mixed_log_prob(logits[None, None], act[None, None], eps)[0, 0])
            obs, r, *_ = env.step(actions)
            rewards.append(r[0])
            last = actions
        t = len(rewards)
        returns = np.empty((1, t))
        discounted_returns(np.array([rewards]), np.array([t]), gamma, returns)
        g = torch.from_numpy(returns[0].astype(np.float32))
        loss = -(g[:, None] * torch.stack(logps)).sum() / t
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()

    episode()
    start = time.perf_counter()
    for _ in range(episodes):
        episode()
    return episodes / (time.perf_counter() - start)


def _eval_rate(n_episodes: int) -> float:
    """Greedy final-protocol episodes/s of one run (batched envs)."""
    env = EnvConfig()
    cfg = ReinforceConfig(episodes=1, checkpoints=2)
    tr = ReinforceTrainer([env], [cfg], [0])
    policy = StackGreedyPolicy(tr.stack)
    run_episodes(policy, [env], [0], FINAL_STREAM, 2)
    start = time.perf_counter()
    run_episodes(policy, [env], [0], FINAL_STREAM, n_episodes)
    return n_episodes / (time.perf_counter() - start)


def run(
    k_big: int = 25,
    k_mid: int = 12,
    episodes_small: int = 12,
    episodes_big: int = 3,
    episodes_naive: int = 4,
    episodes_eval: int = 100,
) -> dict:
    """Measure (a few dozen episodes in all, well under two minutes) and project."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        load = os.getloadavg()[0]
        rate_1, cpu_1 = _engine_rate(1, episodes_small)
        rate_m, cpu_m = _engine_rate(k_mid, episodes_big)
        rate_k, cpu_k = _engine_rate(k_big, episodes_big)
        rate_s, _ = _engine_rate(k_mid, episodes_big, **SAMPLED)
        naive = _naive_rate(episodes_naive)
        eval_rate = _eval_rate(episodes_eval)
    finally:
        torch.set_num_threads(threads)
    # Full-length (T_max) episodes, as early in training; trained policies end sooner.
    # The projection uses the faster of the two population sizes (CPU time decides).
    best_k, best, best_cpu = max(
        ((k_mid, rate_m, cpu_m), (k_big, rate_k, cpu_k)), key=lambda r: r[2]
    )
    eval_s = (CHECKPOINTS + FINAL_EPISODES) / eval_rate
    per_run_s = PAPER_EPISODES / best + eval_s
    one_core_min = PAPER_RUNS * per_run_s / 60
    two_cores_min = one_core_min / 2
    two_cores_cpu_min = PAPER_RUNS * (PAPER_EPISODES / best_cpu + eval_s) / 120
    rows = [
        ["train episodes/s, K=1", rate_1, "1/s"],
        [f"train episodes/s, K={k_mid}", rate_m, "1/s"],
        [f"train episodes/s, K={k_big}", rate_k, "1/s"],
        [f"train episodes/s, K={k_mid}, S1 sampled score + log q", rate_s, "1/s"],
        [f"ratio S1 sampled / argmax, K={k_mid}", rate_s / rate_m, "x"],
        ["naive trainer episodes/s", naive, "1/s"],
        ["ratio K=1 / naive", rate_1 / naive, "x"],
        [f"ratio K={k_mid} / naive", rate_m / naive, "x"],
        [f"ratio K={k_big} / naive", rate_k / naive, "x"],
        ["greedy eval episodes/s", eval_rate, "1/s"],
        [f"projected {PAPER_RUNS} runs x {PAPER_EPISODES} episodes, 1 core", one_core_min, "min"],
        [f"projected {PAPER_RUNS} runs x {PAPER_EPISODES} episodes, 2 cores", two_cores_min, "min"],
        ["same, from CPU time (an idle machine)", two_cores_cpu_min, "min"],
        ["naive trainer, same work, 2 cores", PAPER_RUNS * PAPER_EPISODES / naive / 120, "min"],
    ]
    return {
        "config": {"n_agents": 3, "n_targets": 15, "start": "distributed", "max_steps": 400},
        "threads": 1,
        "load_average_1min_at_start": load,
        "episodes_per_s": {
            "K=1": rate_1,
            f"K={k_mid}": rate_m,
            f"K={k_big}": rate_k,
            "naive": naive,
            f"K={k_mid}, S1 sampled": rate_s,
        },
        "episodes_per_cpu_s": {"K=1": cpu_1, f"K={k_mid}": cpu_m, f"K={k_big}": cpu_k},
        "ratio": {
            "K=1": rate_1 / naive,
            f"K={k_mid}": rate_m / naive,
            f"K={k_big}": rate_k / naive,
        },
        "eval_episodes_per_s": eval_rate,
        "projection": {
            "runs": PAPER_RUNS,
            "episodes_per_run": PAPER_EPISODES,
            "population_size": best_k,
            "per_run_s": per_run_s,
            "wall_min_1_core": one_core_min,
            "wall_min_2_cores": two_cores_min,
            "wall_min_2_cores_from_cpu_time": two_cores_cpu_min,
            "assumes": "every episode runs T_max = 400 steps (early training; trained "
            "policies end sooner), two worker processes scale linearly, and each run is "
            f"trained in a population of K={best_k}",
            "goal_min": 60,
        },
        "rows": rows,
    }
