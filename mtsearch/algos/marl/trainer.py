"""The trainer of every value-based baseline, on the shared PopulationTrainer base.

K runs of one algorithm train in lockstep: one buffer of K rings, one numba call for all
agents' forward and choice per rollout step (acting.act_step, also in greedy play), one
batched train step (QLearner) per collected episode. Besides the partial
file of every trainer, a task keeps its replay buffer in memmaps of its buffer folder; a later
call with the same runs resumes bit for bit.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from mtsearch.algos.marl.acting import act_step, acting_weights
from mtsearch.algos.marl.buffer import EpisodeBuffer
from mtsearch.algos.marl.config import NUMERICS
from mtsearch.algos.marl.controller import env_gamma, epsilon_at
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.partial import CHECKPOINT_EVERY, buffer_dir
from mtsearch.algos.population import PopulationAlgorithm, PopulationTrainer, spec_runs
from mtsearch.protocol import EPISODE_KEYS, TRAIN_STREAM, beyond_keys
from mtsearch.runs import typed_episodes
from mtsearch.validation import fail

_SALT_ACT, _SALT_SAMPLE, _SALT_NOISE, _SALT_EVAL = 11, 12, 13, 14
_RNGS = ("act", "sample", "noise")
LEARNER_STATS = ("grad_norm", "td_error_abs", "q_taken_mean", "target_mean")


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
        # One parameter set for B·N rows when every env plays the same run, else one per env.
        flat = bool(np.all(runs == runs[0]))
        sel = torch.as_tensor(runs[:1] if flat else runs, device=lr.device)
        p = {n: t.detach()[sel] for n, t in lr.params.items()}
        b, n = len(runs), lr.agent.n_agents
        k, rows = (1, b * n) if flat else (b, n)
        head = None
        if lr.noise_dim:
            # MAVEN plays with a fresh uniform latent per episode, as in training.
            z = np.array([self.rngs[i].integers(lr.noise_dim) for i in local])
            head_in = lr.controller.head_input(torch.as_tensor(z, device=lr.device), lr.noise_dim)
            with torch.no_grad():
                head = lr.agent.head_weights(p, head_in.reshape(k, rows, head_in.shape[-1]))
        self._weights = acting_weights(lr.agent, p, rows, head)
        self._h = np.zeros((k, rows, lr.agent.hidden_dim), np.float32)
        self._q = np.empty((k, rows, lr.agent.n_actions), np.float32)
        # ε = 0: the exploration draws are never read, so zeros stand in for them.
        self._greedy = (
            np.zeros(k),
            np.zeros((k, rows // n, n)),
            np.zeros((k, rows // n, n), np.int64),
        )
        self._last = np.full((b, n), -1, dtype=np.int64)

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Greedy actions [B, N] for obs [B, N, D], with acting.act_step at ε = 0."""
        k, rows, _ = self._h.shape
        shape = (k, rows // obs.shape[1], obs.shape[1])  # [K, E, N]: the B envs as runs or rows
        actions = np.empty(obs.shape[:2], np.int64)
        act_step(
            obs.reshape(*shape, -1),
            self._last.reshape(shape),
            self._h,
            *self._weights,
            *self._greedy,
            self._q,
            actions.reshape(shape),
        )
        self._last = actions
        return actions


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


class QTrainer(PopulationTrainer):
    """Trains one population of runs of a QAlgorithm and turns it into RunResults."""

    # 2: the learner statistics' curves; 3: numerics 2 (a numerics-1 partial cannot resume).
    PARTIAL_TRAINER, PARTIAL_VERSION = "q-population", 3
    BUFFERED = True

    def __init__(
        self,
        algo: QAlgorithm,
        specs: list,
        device,
        progress,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
    ) -> None:
        cfg = algo.config(specs[0])
        if cfg.numerics != NUMERICS:
            fail(
                type(cfg).__name__,
                "numerics",
                cfg.numerics,
                f"{NUMERICS} (numerics {cfg.numerics} is the earlier Q code of stored runs: they "
                "load and report, but this code trains only its own numerics)",
            )
        if cfg.episodes % cfg.envs_per_run:
            fail(type(cfg).__name__, "envs_per_run", cfg.envs_per_run, "a divisor of episodes")
        self.game = cfg.game
        super().__init__(
            algo.name,
            **spec_runs(specs, cfg),
            batch=cfg.envs_per_run,
            progress=progress,
            checkpoint_dir=checkpoint_dir,
            checkpoint_every=checkpoint_every,
        )
        self.cfg = cfg
        self.buffer_dir = (
            None if checkpoint_dir is None else buffer_dir(checkpoint_dir, self.members)
        )
        self.envs = [self._make_env(TRAIN_STREAM + e) for e in range(cfg.envs_per_run)]
        env = self.envs[0]
        self.n, self.n_actions, self.t_max = env.n_agents, env.n_actions, env.max_steps
        gamma = (
            [env_gamma(env)] * self.k if not self.search else [e.gamma for e in self.env_configs]
        )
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
        # Published games have no discovery step; every env reports the other episode keys.
        keys = [k for k in EPISODE_KEYS if self.search or k != "discovery_step"]
        # SPEC §7's values in the protocols only: the controller's training records lack them.
        self.ckpt = {key: [] for key in (*keys, *beyond_keys(self.env_configs))}
        zeros = np.zeros((self.k, cfg.episodes))
        self.curves = typed_episodes({key: zeros for key in keys if key != "success"})
        # PyMARL's learner statistics, of the train step after each collected episode.
        for key in ("loss",) + LEARNER_STATS:
            self.curves[key] = np.full((self.k, cfg.episodes), np.nan)
        self.t_env = np.zeros(self.k)

    def _make_env(self, stream: int):
        if not self.search:
            from mtsearch.games import make_env

            return make_env(self.game, num_envs=self.k)
        from mtsearch.env import BatchedSearchEnv

        return BatchedSearchEnv(self.env_configs, seed=self.seeds, stream=stream)

    def _train_batch(self, episode: int) -> None:
        cfg, e_run = self.cfg, self.batch
        eps = epsilon_at(cfg.epsilon_start, cfg.epsilon_finish, cfg.epsilon_anneal_time, self.t_env)
        noise = None
        if self.noise_dim:
            noise = np.stack([g.integers(self.noise_dim, size=e_run) for g in self.rngs["noise"]])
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
                loss = self.learner.train_step(batch, episode + j + 1)
                self.curves["loss"][:, episode + j] = loss
                for key in LEARNER_STATS:
                    self.curves[key][:, episode + j] = self.learner.last_stats[key]

    def _policy(self, runs) -> QGreedyPolicy:
        runs = list(runs)
        return QGreedyPolicy(self.learner, [self.seeds[r] for r in runs], runs=runs)

    def _evaluate(self, policy, stream: int, n_episodes: int, runs) -> dict:
        if not self.search:
            return _play_game(policy, self.game, len(runs), n_episodes)
        return super()._evaluate(policy, stream, n_episodes, runs)

    def _weights(self, r: int) -> dict[str, np.ndarray]:
        return self.learner.run_weights(r)

    # Partial state: the replay buffer lives in memmaps of the task's buffer folder ---------------

    def _model_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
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
        if self.search:
            for e, env in enumerate(self.envs):
                arrays[f"env.{e}.rng"] = env.get_rng_state()
        arrays["t_env"] = self.t_env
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

    def _restore_model(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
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
        if self.search:
            for e, env in enumerate(self.envs):
                env.set_rng_state(arrays[f"env.{e}.rng"])
        self.t_env[...] = arrays["t_env"]
        for r, m in enumerate(self.members):
            for name in _RNGS:
                self.rngs[name][r].bit_generator.state = meta["rngs"][m][name]
        self.buffer.set_state(
            meta["buffer"], {n[7:]: v for n, v in arrays.items() if n.startswith("buffer.")}
        )

    def _start_fresh(self) -> None:
        self.buffer.attach(self.buffer_dir, self.members)

    def _resumed(self, first: int) -> None:
        self.buffer.attach(self.buffer_dir, self.members, resume=True)
        self.buffer.rollback(first, self.next_save(first) - first)

    def _before_save(self, done: int) -> None:
        if done < self.episodes:
            self.buffer.save_undo(done, self.next_save(done) - done)

    def _after_save(self, done: int) -> None:
        if done == self.episodes:
            self.buffer.detach()
        else:
            self.buffer.prune(done)


class QAlgorithm(PopulationAlgorithm):
    """Registry object of one value-based baseline: its mixer class."""

    trainer_cls = QTrainer

    def __init__(self, name: str, mixer_cls: type, noise: bool = False):
        super().__init__(name)
        self.mixer_cls = mixer_cls
        self.noise = noise

    def make_trainer(self, specs: list, device, progress, **resume) -> QTrainer:
        return QTrainer(self, specs, device, progress, **resume)
