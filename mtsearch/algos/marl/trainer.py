"""The training loop of every value-based baseline: episodes, protocols, results, resume.

K runs of one algorithm train in lockstep: one buffer of K rings, one batched agent forward
per rollout step, one batched train step (QLearner) per collected episode. With a
checkpoint_dir the population's state goes to a partial file (mtsearch.algos.partial) every
checkpoint_every episodes and once trained, the replay buffer to memmaps in the task's buffer
folder; a later call with the same runs resumes bit for bit.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch

from mtsearch.algos.marl.buffer import EpisodeBuffer
from mtsearch.algos.marl.config import QConfig
from mtsearch.algos.marl.controller import env_gamma, epsilon_at
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
    PartialStateError,
    buffer_dir,
    buffered_partial_path,
    checkpoint_arrays,
    checkpoint_columns,
    load_partial,
    save_partial,
)
from mtsearch.algos.registry import population_specs
from mtsearch.protocol import EPISODE_KEYS
from mtsearch.runs import typed_episodes
from mtsearch.validation import check_int, fail

_SALT_ACT, _SALT_SAMPLE, _SALT_NOISE, _SALT_EVAL = 11, 12, 13, 14
_RNGS = ("act", "sample", "noise")
# Partial files of this trainer; bump when their contents change.
PARTIAL_TRAINER, PARTIAL_VERSION = "q-population", 1


def run_rng(seed: int, salt: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), salt])


class QGreedyPolicy:
    """Greedy (ε = 0) play of a QLearner's runs: the protocols' GreedyPolicy interface."""

    def __init__(self, learner: QLearner, seeds: Sequence[int], runs: Sequence[int] | None = None):
        self.learner = learner
        self.runs = np.arange(learner.k) if runs is None else np.asarray(runs)
        self.rngs = [run_rng(s, _SALT_EVAL) for s in seeds]

    def reset(self, runs: np.ndarray) -> None:
        local = np.asarray(runs)
        runs = self.runs[local]
        lr = self.learner
        self._flat = bool(np.all(runs == runs[0]))
        sel = torch.as_tensor(runs[:1] if self._flat else runs, device=lr.device)
        self._p = {n: p.detach()[sel] for n, p in lr.params.items()}
        self._b = len(runs)
        self._h = None
        self._last = None
        self._head = None
        if lr.noise_dim:
            # MAVEN plays with a fresh uniform latent per episode, as in training.
            z = np.array([self.rngs[i].integers(lr.noise_dim) for i in local])
            z = torch.as_tensor(z, device=lr.device)
            head_in = lr.controller.head_input(z, lr.noise_dim)  # [B, N, ·]
            rows = head_in.reshape(1 if self._flat else self._b, -1, head_in.shape[-1])
            self._head = lr.agent.head_weights(self._p, rows)

    @torch.no_grad()
    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        lr = self.learner
        b, n, _ = obs.shape
        if self._last is None:
            self._last = torch.full((b, n), -1, dtype=torch.int64, device=lr.device)
        o = torch.as_tensor(obs, dtype=torch.float32, device=lr.device)
        x = lr.controller.inputs(o, self._last)
        x = x.reshape(1, b * n, -1) if self._flat else x
        if self._h is None:
            self._h = x.new_zeros(x.shape[0], x.shape[1], lr.agent.hidden_dim)
        q, self._h = lr.agent.step(self._p, x, self._h, self._head)
        actions = q.reshape(b, n, -1).argmax(-1)
        self._last = actions
        return actions.cpu().numpy().astype(np.int64)


def _play_game(policy: QGreedyPolicy, game: str, k: int, n_episodes: int) -> dict:
    """Greedy episodes of a published game; targets_found = 1 when the return is the optimum."""
    from mtsearch.games import make_env

    out: dict[str, list] = {key: [] for key in ("targets_found", "reward", "length", "wall_ms")}
    for _ in range(n_episodes):
        start = time.perf_counter()
        env = make_env(game, num_envs=k)
        obs = env.reset()
        policy.reset(np.arange(k))
        total = np.zeros(k)
        while not env.done.all():
            obs, reward, _, _, _ = env.step(policy.act(obs, ~env.done))
            total += reward
        out["targets_found"].append((total >= env.optimum - 1e-6).astype(np.int64))
        out["reward"].append(total)
        out["length"].append(env.t)
        out["wall_ms"].append(np.full(k, 1000.0 * (time.perf_counter() - start) / k))
    res = {key: np.stack(v, axis=1) for key, v in out.items()}
    res["success"] = res["targets_found"] == 1
    return res


class QAlgorithm:
    """Registry object of one value-based baseline: a mixer class and a config class."""

    def __init__(self, name: str, config_cls: type[QConfig], mixer_cls: type, noise: bool = False):
        self.name = name
        self.config_cls = config_cls
        self.mixer_cls = mixer_cls
        self.noise = noise

    def population_key(self, spec) -> tuple:
        """Runs train together when the env shapes and every algorithm setting agree."""
        cfg = self.config_cls.from_dict(dict(spec.algo_config))
        env = spec.env
        shape = (env.n_agents, env.n_targets, env.max_steps, env.n_actions)
        settings = json.dumps(cfg.to_dict(), sort_keys=True)
        return (self.name, shape if cfg.game == "search" else cfg.game, settings)

    def train(
        self,
        specs,
        device: str | torch.device = "cpu",
        progress: Callable[[int], None] | None = None,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
    ) -> Iterator:
        """Train the specs (one population) and yield each run's RunResult when final.

        With a checkpoint_dir the population's state is saved there every checkpoint_every
        training episodes and once trained, and a call with the same specs resumes from it;
        the caller removes it (`partial.discard_partial`) once the results are stored.
        """
        specs = population_specs(self, specs)
        check_int(self.name, "checkpoint_every", checkpoint_every, 1)
        if checkpoint_dir is not None and len({s.key for s in specs}) != len(specs):
            fail(self.name, "specs", [s.name for s in specs], "distinct runs to checkpoint")
        trainer = QTrainer(self, specs, device, progress, checkpoint_dir, checkpoint_every)
        trainer.train()
        yield from trainer.results()


class QTrainer:
    """Trains one population of runs of a QAlgorithm and turns it into RunResults."""

    def __init__(
        self,
        algo: QAlgorithm,
        specs: list,
        device,
        progress,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
    ) -> None:
        from mtsearch.protocol import TRAIN_STREAM, checkpoint_episodes

        self.algo, self.specs, self.progress = algo, specs, progress
        self.cfg = algo.config_cls.from_dict(dict(specs[0].algo_config))
        self.seeds = [int(s.seed) for s in specs]
        self.k = len(specs)
        self.game = self.cfg.game
        cfg = self.cfg
        if cfg.episodes % cfg.envs_per_run:
            fail(type(cfg).__name__, "envs_per_run", cfg.envs_per_run, "a divisor of episodes")
        self.members = [s.key for s in specs]
        self.checkpoint_every = checkpoint_every
        self.partial = self.buffer_dir = None
        if checkpoint_dir is not None:
            self.partial = buffered_partial_path(checkpoint_dir, self.members)
            self.buffer_dir = buffer_dir(checkpoint_dir, self.members)
        self.envs = [self._make_env(TRAIN_STREAM + e) for e in range(cfg.envs_per_run)]
        env = self.envs[0]
        self.n, self.n_actions, self.t_max = env.n_agents, env.n_actions, env.max_steps
        gamma = [env_gamma(env)] * self.k if self.game != "search" else [s.env.gamma for s in specs]
        self.noise_dim = cfg.noise_dim if algo.noise else 0
        self.learner = QLearner(
            algo.mixer_cls,
            cfg,
            self.n,
            self.n_actions,
            env.observation_dim,
            env.state_dim,
            self.seeds,
            gamma,
            device,
            self.noise_dim,
        )
        self.buffer = EpisodeBuffer(
            self.k,
            cfg.buffer_size,
            self.t_max,
            self.n,
            env.observation_dim,
            env.state_dim,
            self.learner.device,
        )
        self.rngs = {
            "act": [run_rng(s, _SALT_ACT) for s in self.seeds],
            "sample": [run_rng(s, _SALT_SAMPLE) for s in self.seeds],
            "noise": [run_rng(s, _SALT_NOISE) for s in self.seeds],
        }
        self.ckpt_at = checkpoint_episodes(cfg.episodes, cfg.checkpoints)
        # Published games have no discovery step; every env reports the other episode keys.
        keys = [k for k in EPISODE_KEYS if self.game == "search" or k != "discovery_step"]
        self.ckpt: dict[str, list] = {key: [] for key in keys}
        zeros = np.zeros((self.k, cfg.episodes))
        self.curves = typed_episodes({key: zeros for key in keys if key != "success"})
        self.loss = np.full((self.k, cfg.episodes), np.nan)
        self.t_env = np.zeros(self.k)
        self.wall_s = 0.0

    def _make_env(self, stream: int, env_configs=None, seeds=None):
        if self.game != "search":
            from mtsearch.games import make_env

            return make_env(self.game, num_envs=self.k)
        from mtsearch.env import BatchedSearchEnv

        configs = env_configs or [s.env for s in self.specs]
        return BatchedSearchEnv(configs, seed=seeds or self.seeds, stream=stream)

    def train(self) -> None:
        start = time.perf_counter()
        cfg, e_run = self.cfg, self.cfg.envs_per_run
        first, ckpt, before = self._resume()
        if first and self.progress is not None:
            self.progress(self.k * first)
        for episode in range(first, cfg.episodes, e_run):
            while ckpt < len(self.ckpt_at) and self.ckpt_at[ckpt] <= episode:
                self._checkpoint(ckpt)
                ckpt += 1
            eps = epsilon_at(
                cfg.epsilon_start, cfg.epsilon_finish, cfg.epsilon_anneal_time, self.t_env
            )
            noise = None
            if self.noise_dim:
                noise = np.stack(
                    [g.integers(self.noise_dim, size=e_run) for g in self.rngs["noise"]]
                )
            ep, records = self.learner.controller.rollout(
                self.learner.params, self.envs, eps, self.rngs["act"], noise, self.noise_dim
            )
            self.buffer.insert(ep)
            self.t_env += records["length"].sum(1)
            for key, v in records.items():
                self.curves[key][:, episode : episode + e_run] = v
            for j in range(e_run):
                if self.buffer.can_sample(cfg.batch_size):
                    batch = self.buffer.sample(self.rngs["sample"], cfg.batch_size)
                    self.loss[:, episode + j] = self.learner.train_step(batch, episode + j + 1)
            done, every = episode + e_run, self.checkpoint_every
            if done < cfg.episodes and done // every > episode // every:
                self._save(done, ckpt, before + time.perf_counter() - start)
            if self.progress is not None:
                self.progress(self.k * e_run)
        while ckpt < len(self.ckpt_at):
            self._checkpoint(ckpt)
            ckpt += 1
        self.wall_s = before + time.perf_counter() - start
        if first < cfg.episodes:
            # Trained: a kill during the final protocol (results) then costs no training.
            self._save(cfg.episodes, ckpt, self.wall_s)

    def _next_save(self, done: int) -> int:
        """Episodes trained at the save after the one at `done` (the final one at the end)."""
        e_run, every = self.cfg.envs_per_run, self.checkpoint_every
        target = (done // every + 1) * every
        return min(-(-target // e_run) * e_run, self.cfg.episodes)

    def _state(self, ckpt: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(JSON fields, per-run arrays) of everything that carries to the next episode."""
        lr = self.learner
        arrays: dict[str, np.ndarray] = {}
        steps: dict[str, float | None] = {}
        for n, p in lr.params.items():
            arrays[f"param.{n}"] = p.detach().cpu().numpy()
            arrays[f"target.{n}"] = lr.target[n].cpu().numpy()
            opt = lr.optimiser.state.get(p, {})
            square_avg = opt.get("square_avg")
            arrays[f"rmsprop.{n}"] = (
                np.zeros(p.shape, np.float32) if square_avg is None else square_avg.cpu().numpy()
            )
            steps[n] = float(opt["step"]) if "step" in opt else None
        if self.game == "search":
            for e, env in enumerate(self.envs):
                arrays[f"env.{e}.rng"] = env.get_rng_state()
        for key, v in self.curves.items():
            arrays[f"curve.{key}"] = v
        arrays["curve.loss"] = self.loss
        arrays["t_env"] = self.t_env
        done = {key: cols[:ckpt] for key, cols in self.ckpt.items()}
        arrays.update(checkpoint_arrays(done, self.k, len(self.ckpt_at)))
        buffer_meta, buffer_arrays = self.buffer.get_state()
        arrays.update({f"buffer.{n}": v for n, v in buffer_arrays.items()})
        rngs = {
            m: {name: self.rngs[name][r].bit_generator.state for name in _RNGS}
            for r, m in enumerate(self.members)
        }
        meta = {
            "last_target_update": lr.last_target_update,
            "optimiser_steps": steps,
            "rngs": rngs,
            "buffer": buffer_meta,
        }
        return meta, arrays

    def _save(self, done: int, ckpt: int, wall_s: float) -> None:
        if self.partial is None:
            return
        trained = done == self.cfg.episodes
        if not trained:
            self.buffer.save_undo(done, self._next_save(done) - done)
        meta, arrays = self._state(ckpt)
        meta.update(episode=done, checkpoints_done=ckpt, wall_s=wall_s)
        save_partial(self.partial, PARTIAL_TRAINER, PARTIAL_VERSION, self.members, meta, arrays)
        if trained:
            self.buffer.detach()
        else:
            self.buffer.prune(done)

    def _resume(self) -> tuple[int, int, float]:
        """(first training episode, checkpoints done, wall seconds so far) from the partial
        file, its state restored; (0, 0, 0.0) without one."""
        if self.partial is None:
            return 0, 0, 0.0
        loaded = load_partial(
            self.partial, PARTIAL_TRAINER, PARTIAL_VERSION, self.members, self._state(0)[1]
        )
        if loaded is None:
            self.buffer.attach(self.buffer_dir, self.members)
            return 0, 0, 0.0
        meta, arrays = loaded
        first, ckpt = meta.get("episode"), meta.get("checkpoints_done")
        try:
            due = int(np.searchsorted(self.ckpt_at, first - self.cfg.envs_per_run, "right"))
            if not (
                0 < first <= self.cfg.episodes
                and first % self.cfg.envs_per_run == 0
                and ckpt == (len(self.ckpt_at) if first == self.cfg.episodes else due)
                and isinstance(meta["wall_s"], float)
            ):
                raise ValueError("inconsistent progress fields")
            self._restore(meta, arrays)
        except (KeyError, TypeError, ValueError) as err:
            raise PartialStateError(f"{self.partial}: {err} in {meta!r}") from err
        if first < self.cfg.episodes:
            self.buffer.attach(self.buffer_dir, self.members, resume=True)
            self.buffer.rollback(first, self._next_save(first) - first)
        return first, ckpt, meta["wall_s"]

    def _restore(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        lr = self.learner
        dev = lr.device
        with torch.no_grad():
            for n, p in lr.params.items():
                p.copy_(torch.from_numpy(arrays[f"param.{n}"]))
                lr.target[n] = torch.from_numpy(arrays[f"target.{n}"]).to(dev)
                step = meta["optimiser_steps"][n]
                if step is not None:
                    lr.optimiser.state[p] = {
                        "step": torch.tensor(float(step)),
                        "square_avg": torch.from_numpy(arrays[f"rmsprop.{n}"]).to(dev),
                    }
        lr.last_target_update = int(meta["last_target_update"])
        if self.game == "search":
            for e, env in enumerate(self.envs):
                env.set_rng_state(arrays[f"env.{e}.rng"])
        for key in self.curves:
            self.curves[key][...] = arrays[f"curve.{key}"]
        self.loss[...] = arrays["curve.loss"]
        self.t_env[...] = arrays["t_env"]
        self.ckpt = checkpoint_columns(arrays, list(self.ckpt), meta["checkpoints_done"])
        for r, m in enumerate(self.members):
            for name in _RNGS:
                self.rngs[name][r].bit_generator.state = meta["rngs"][m][name]
        self.buffer.set_state(
            meta["buffer"], {n[7:]: v for n, v in arrays.items() if n.startswith("buffer.")}
        )

    def _evaluate(self, policy: QGreedyPolicy, stream: int, n_episodes: int, runs=None) -> dict:
        if self.game != "search":
            k = self.k if runs is None else len(runs)
            return _play_game(policy, self.game, k, n_episodes)
        from mtsearch.protocol import run_episodes

        runs = range(self.k) if runs is None else runs
        configs = [self.specs[r].env for r in runs]
        return run_episodes(policy, configs, [self.seeds[r] for r in runs], stream, n_episodes)

    def _checkpoint(self, c: int) -> None:
        from mtsearch.protocol import CHECKPOINT_STREAM

        res = self._evaluate(QGreedyPolicy(self.learner, self.seeds), CHECKPOINT_STREAM + c, 1)
        for key in self.ckpt:
            self.ckpt[key].append(res[key][:, 0])

    def results(self) -> Iterator:
        from mtsearch.protocol import FINAL_STREAM, best_trajectory
        from mtsearch.runs import build_result

        checkpoints = {key: np.stack(v, axis=1) for key, v in self.ckpt.items()}
        for r, spec in enumerate(self.specs):
            start = time.perf_counter()
            policy = QGreedyPolicy(self.learner, [self.seeds[r]], runs=[r])
            final = self._evaluate(policy, FINAL_STREAM, self.cfg.final_episodes, runs=[r])
            final = {key: v[0] for key, v in final.items()}
            trajectory: dict[str, Any] = {}
            if self.game == "search":
                trajectory = best_trajectory(policy, spec.env, self.seeds[r], final)
            curves = {key: v[r].copy() for key, v in self.curves.items()}
            curves["loss"] = self.loss[r].copy()
            ckpt = {key: v[r] for key, v in checkpoints.items()}
            ckpt["episode"] = self.ckpt_at.copy()
            wall = self.wall_s / self.k + (time.perf_counter() - start)
            yield build_result(
                spec,
                curves=curves,
                checkpoints=ckpt,
                final_episodes=final,
                trajectory=trajectory,
                weights=self.learner.run_weights(r),
                wall_time_s=wall,
                episodes=self.cfg.episodes,
                n_targets=spec.env.n_targets if self.game == "search" else 1,
            )
