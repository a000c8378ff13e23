"""Training throughput of MAPPO on the Table 5 config (3 x 15, distributed, T_max 400).

Times the population trainer's PPO batches (rollout + update) for the 5 seeds of a Table 5
cell trained together: this project's defaults in the matmul precision "auto" picks for this
CPU (bfloat16 with native bf16, else float32; mtsearch.numerics.matmul_precision), the same
in the other precision (fewer batches: it is there to show the choice pays), MAPPO's own
defaults (ppo_epoch 15, float32), the greedy evaluation rate, and projects the wall time of
5 seeds x 10 000 episodes (one worker process, one torch thread) under each.
"""

from __future__ import annotations

import os
import time

import torch

from mtsearch.algos.mappo import MappoGreedyPolicy, MappoTrainer
from mtsearch.algos.mappo_config import MappoConfig
from mtsearch.algos.population import single_thread
from mtsearch.config import EnvConfig
from mtsearch.numerics import native_bf16
from mtsearch.protocol import FINAL_STREAM, run_episodes
from mtsearch.runs import RunSpec

SEEDS = 5
EPISODES = 10000
BATCHES = 3  # timed batches after one warm-up batch
OTHER_BATCHES = 1  # the same for the precision "auto" did not pick
GOAL_MIN = 60


def _trainer(device: str = "cpu", **config) -> MappoTrainer:
    cfg = MappoConfig(**config).to_dict()
    specs = [RunSpec("mappo", EnvConfig(), cfg, seed) for seed in range(SEEDS)]
    return MappoTrainer(specs, torch.device(device), None, None, 250)


def _batch_time(
    device: str = "cpu", batches: int = BATCHES, **config
) -> tuple[float, float, float]:
    """(wall s, CPU s) per PPO batch of all SEEDS runs, and the rollout's share of the wall.
    Each batch ends in a copy of its diagnostics to the host, so a GPU's work is inside it."""
    tr = _trainer(device, **config)
    e = tr.cfg.rollout_threads
    tr._train_batch(0)
    wall, cpu = time.perf_counter(), time.process_time()
    for b in range(1, batches + 1):
        tr._train_batch(b * e)
    wall, cpu = (time.perf_counter() - wall) / batches, (time.process_time() - cpu) / batches
    start = time.perf_counter()
    tr._rollout((batches + 1) * e)
    return wall, cpu, (time.perf_counter() - start) / wall


def _eval_rate(device: str = "cpu", episodes: int = 100) -> float:
    """Greedy episodes per second of one run (the final protocol's batches)."""
    tr = _trainer(device)
    policy = MappoGreedyPolicy(tr.actor, tr.n_act, tr.cfg.matmul_precision)
    start = time.perf_counter()
    run_episodes(policy, [EnvConfig()], [0], FINAL_STREAM, episodes)
    return episodes / (time.perf_counter() - start)


def run(device: str = "cpu") -> dict:
    load = os.getloadavg()[0]
    cfg = MappoConfig()
    chosen = cfg.matmul_precision
    other = "float32" if chosen == "bfloat16" else "bfloat16"
    with single_thread():
        ours = _batch_time(device)
        flipped = _batch_time(device, OTHER_BATCHES, matmul_precision=other)
        mappo = _batch_time(device, ppo_epoch=15, matmul_precision="float32")
        eval_rate = _eval_rate(device)
    per_batch = SEEDS * cfg.rollout_threads
    batches = EPISODES // cfg.rollout_threads
    # Paper protocol: 51 greedy episodes per run; final protocol: 500 per run, plus a replay.
    eval_s = SEEDS * (cfg.checkpoints + cfg.final_episodes + 1) / eval_rate

    def projected_min(batch_s: float) -> float:
        return (batches * batch_s + eval_s) / 60

    ep = cfg.ppo_epoch
    rows = [
        [f"matmul precision chosen (native bf16: {native_bf16()}, device {device})", chosen, ""],
        [
            f"train episodes/s, K={SEEDS} seeds (ppo_epoch {ep}, {chosen})",
            per_batch / ours[0],
            "1/s",
        ],
        ["same, per CPU second", per_batch / ours[1], "1/s"],
        ["rollout share of a batch", ours[2], "x"],
        [f"train episodes/s, ppo_epoch {ep}, {other} (not chosen)", per_batch / flipped[0], "1/s"],
        ["train episodes/s, MAPPO defaults (ppo_epoch 15, float32)", per_batch / mappo[0], "1/s"],
        ["same, per CPU second", per_batch / mappo[1], "1/s"],
        ["greedy eval episodes/s", eval_rate, "1/s"],
        [
            f"projected {SEEDS} x {EPISODES} episodes + protocols ({chosen})",
            projected_min(ours[0]),
            "min",
        ],
        ["same, from CPU time (an idle core)", projected_min(ours[1]), "min"],
        [f"same in {other}", projected_min(flipped[0]), "min"],
        ["same with MAPPO defaults", projected_min(mappo[0]), "min"],
        ["MAPPO defaults, from CPU time", projected_min(mappo[1]), "min"],
    ]
    return {
        "config": {"n_agents": 3, "n_targets": 15, "start": "distributed", "max_steps": 400},
        "mappo_config": cfg.to_dict(),
        "device": device,
        "matmul_precision": {"chosen": chosen, "native_bf16": native_bf16(), "other": other},
        "threads": 1,
        "load_average_1min_at_start": load,
        "batch_s": {
            "ours": ours[0],
            "ours_other_precision": flipped[0],
            "mappo_defaults": mappo[0],
        },
        "batch_cpu_s": {
            "ours": ours[1],
            "ours_other_precision": flipped[1],
            "mappo_defaults": mappo[1],
        },
        "rollout_share": {"ours": ours[2], "mappo_defaults": mappo[2]},
        "eval_episodes_per_s": eval_rate,
        "projection": {
            "runs": SEEDS,
            "episodes_per_run": EPISODES,
            "matmul_precision": chosen,
            "wall_min": projected_min(ours[0]),
            "wall_min_from_cpu_time": projected_min(ours[1]),
            "wall_min_other_precision": projected_min(flipped[0]),
            "wall_min_mappo_defaults": projected_min(mappo[0]),
            "assumes": "every episode runs T_max = 400 steps (trained policies may end sooner), "
            f"the {SEEDS} seeds train as one population in one worker process on one core",
            "goal_min": GOAL_MIN,
            "met": projected_min(ours[0]) <= GOAL_MIN,
        },
        "rows": rows,
        "timed_batches": {"ours": BATCHES, "other_precision": OTHER_BATCHES, "mappo": BATCHES},
    }
