"""Evaluation protocols shared by every algorithm (SPEC §3).

A greedy policy plays whole episodes on evaluation streams of the env that training never
touches: episode j of a run with seed s and protocol stream base S uses env stream key
(s, S + j), so the numbers do not depend on how episodes are batched or which runs share a
population. Paper protocol: one episode per checkpoint (stream CHECKPOINT_STREAM + c); final
protocol: `final_episodes` episodes (stream FINAL_STREAM + j).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from mtsearch.config import EnvConfig
from mtsearch.validation import check_int, fail

TRAIN_STREAM = 0
CHECKPOINT_STREAM = 1 << 20
FINAL_STREAM = 2 << 20
EPISODE_KEYS = ("targets_found", "reward", "length", "discovery_step", "wall_ms", "success")
# SPEC §7's per-episode values, recorded only for its task, so that the paper's task records
# exactly what its stored runs hold.
BEYOND_KEYS = ("obstacle_contacts", "last_find_step")
DEFAULT_BATCH = 250


class GreedyPolicy(Protocol):
    """What the protocols need from a trained algorithm."""

    def reset(self, runs: np.ndarray) -> None:
        """Start new episodes in B envs; runs[b] = which of the policy's runs acts in env b."""

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Greedy actions [B, N] (int) for obs [B, N, D]; rows with active[b] False are ignored."""


def _seed_episodes(policy, seeds, streams) -> None:
    """A policy that samples (SPEC §2.1 S2) draws from its own stream per episode, keyed on the
    episode's env stream key (seeds[b], streams[b]); so a replay repeats the episode exactly."""
    seeder = getattr(policy, "seed_episodes", None)
    if seeder is not None:
        seeder(np.asarray(seeds, dtype=np.uint64), np.asarray(streams, dtype=np.uint64))


def beyond_keys(env_configs: Sequence[EnvConfig] | None) -> tuple[str, ...]:
    """BEYOND_KEYS when one of the configs has moving targets or obstacles, else none."""
    return BEYOND_KEYS if env_configs and any(c.beyond for c in env_configs) else ()


def checkpoint_episodes(episodes: int, checkpoints: int) -> np.ndarray:
    """Training-episode index of each checkpoint: 0 and every episodes/(checkpoints-1) after."""
    check_int("protocol", "checkpoints", checkpoints, 2)
    check_int("protocol", "episodes", episodes, checkpoints - 1)
    return np.arange(checkpoints, dtype=np.int64) * episodes // (checkpoints - 1)


def episode_summary(env, reward: np.ndarray, wall_s: float) -> dict[str, np.ndarray]:
    """Per-episode values [B] of a finished batch of episodes."""
    found = np.asarray(env.found)
    found_step = np.asarray(env.found_step, dtype=np.float64)
    n_found = found.sum(axis=1)
    with np.errstate(invalid="ignore"):
        discovery = np.where(found, found_step, 0.0).sum(axis=1) / n_found
    b = found.shape[0]
    out = {
        "targets_found": n_found.astype(np.int64),
        "reward": np.asarray(reward, dtype=np.float64).copy(),
        "length": np.asarray(env.t, dtype=np.int64).copy(),
        "discovery_step": np.where(n_found > 0, discovery, np.nan),
        "wall_ms": np.full(b, 1000.0 * wall_s / b),
        "success": n_found == found.shape[1],
    }
    if beyond_keys(env.configs):
        out["obstacle_contacts"] = np.asarray(env.contacts, dtype=np.float64).copy()
        last = np.where(found, found_step, -1.0).max(axis=1)
        out["last_find_step"] = np.where(n_found > 0, last, np.nan)
    return out


def _play(policy: GreedyPolicy, env, runs: np.ndarray, seeds, streams) -> dict[str, np.ndarray]:
    start = time.perf_counter()
    obs = env.reset()
    policy.reset(runs)
    _seed_episodes(policy, seeds, streams)
    total = np.zeros(len(runs))
    done = np.asarray(env.done)
    while not done.all():
        actions = policy.act(obs, ~done)
        obs, reward, _, _, _ = env.step(actions)
        total += reward
        done = np.asarray(env.done)
    return episode_summary(env, total, time.perf_counter() - start)


def run_episodes(
    policy: GreedyPolicy,
    env_configs: Sequence[EnvConfig],
    seeds: Sequence[int],
    stream: int,
    n_episodes: int,
    batch: int = DEFAULT_BATCH,
) -> dict[str, np.ndarray]:
    """Play n_episodes greedy episodes for each of K runs (env_configs[k], seeds[k]).

    Returns EPISODE_KEYS → arrays [K, n_episodes]; episode j of run k uses env stream key
    (seeds[k], stream + j). One episode per run is played as one batch over the K runs; more
    are played run by run in batches of `batch` envs.
    """
    from mtsearch.env import BatchedSearchEnv

    configs = list(env_configs)
    seeds = [int(s) for s in seeds]
    if not configs or len(configs) != len(seeds):
        fail("run_episodes", "seeds", seeds, f"one seed per env config ({len(configs)})")
    check_int("run_episodes", "n_episodes", n_episodes, 1)
    check_int("run_episodes", "batch", batch, 1)
    k = len(configs)
    out = {key: np.empty((k, n_episodes)) for key in EPISODE_KEYS + beyond_keys(configs)}
    if n_episodes == 1:
        env = BatchedSearchEnv(configs, seed=seeds, stream=stream)
        res = _play(policy, env, np.arange(k), seeds, np.full(k, stream))
        for key, v in res.items():
            out[key][:, 0] = v
    else:
        for r in range(k):
            for j0 in range(0, n_episodes, batch):
                b = min(batch, n_episodes - j0)
                env = BatchedSearchEnv(configs[r], num_envs=b, seed=seeds[r], stream=stream + j0)
                res = _play(
                    policy, env, np.full(b, r), np.full(b, seeds[r]), stream + j0 + np.arange(b)
                )
                for key, v in res.items():
                    out[key][r, j0 : j0 + b] = v
    for key in ("targets_found", "length"):
        out[key] = out[key].astype(np.int64)
    out["success"] = out["success"].astype(bool)
    return out


def best_episode(episodes: dict[str, np.ndarray]) -> int:
    """Index of the best episode of one run: most targets, then highest reward, then first."""
    order = np.lexsort((-episodes["reward"], -episodes["targets_found"]))
    return int(order[0])


def record_trajectory(
    policy: GreedyPolicy, env_config: EnvConfig, seed: int, stream: int, run: int = 0
) -> dict[str, np.ndarray]:
    """Replay one greedy episode (env stream key (seed, stream)) and keep every step.

    positions [T+1, N, 2] and heading [T+1, N] include the start; actions [T, N], reward [T];
    targets [M, 2]; found_step [M] (-1 = never found). SPEC §7's task adds target_positions
    [T+1, M, 2] (targets that move), obstacles [K, 2] and obstacle_radius.
    """
    from mtsearch.env import BatchedSearchEnv

    env = BatchedSearchEnv(env_config, num_envs=1, seed=int(seed), stream=int(stream))
    obs = env.reset()
    policy.reset(np.array([run]))
    _seed_episodes(policy, [seed], [stream])
    positions = [np.array(env.agent_pos[0])]
    heading = [np.array(env.heading[0])]
    tracks = [np.array(env.target_pos[0])]
    actions, rewards = [], []
    while not env.done[0]:
        a = np.asarray(policy.act(obs, ~np.asarray(env.done)))
        obs, reward, _, _, _ = env.step(a)
        actions.append(a[0].copy())
        rewards.append(float(reward[0]))
        positions.append(np.array(env.agent_pos[0]))
        heading.append(np.array(env.heading[0]))
        tracks.append(np.array(env.target_pos[0]))
    n = env_config.n_agents
    beyond = {}
    if env_config.beyond:
        beyond = {
            "target_positions": np.stack(tracks),
            "obstacles": np.array(env.obstacles[0]),
            "obstacle_radius": np.array(env_config.obstacle_radius),
        }
    return {
        "positions": np.stack(positions),
        "heading": np.stack(heading),
        "actions": np.array(actions, dtype=np.int64).reshape(-1, n),
        "reward": np.array(rewards),
        "targets": np.array(env.target_pos[0]),
        "found_step": np.array(env.found_step[0], dtype=np.int64),
        **beyond,
    }


def best_trajectory(policy, env_config, seed: int, final: dict[str, np.ndarray]) -> dict:
    """The recorded replay of a run's best final-protocol episode, for trajectory figures."""
    best = best_episode(final)
    trajectory = record_trajectory(policy, env_config, seed, FINAL_STREAM + best)
    trajectory["episode"] = np.array(best)
    return trajectory


def final_protocol(policy, env_config, seed: int, n_episodes: int) -> tuple[dict, dict]:
    """One run's final protocol: its greedy episodes and the replay of the best one."""
    final = run_episodes(policy, [env_config], [seed], FINAL_STREAM, n_episodes)
    final = {key: v[0] for key, v in final.items()}
    return final, best_trajectory(policy, env_config, seed, final)
