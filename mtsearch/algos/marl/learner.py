"""One learner loop for every value-based baseline: target networks, double Q, masked TD.

K runs of one algorithm train in lockstep: one buffer of K rings, one batched agent forward
per rollout step, one batched train step per collected episode. Runs share no parameters and
their losses are summed, so each run gets its own gradients; grad clipping is per run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch

from mtsearch.algos.marl.agent import Params, RNNAgent
from mtsearch.algos.marl.buffer import EpisodeBuffer
from mtsearch.algos.marl.config import QConfig
from mtsearch.algos.marl.controller import Controller, env_gamma, epsilon_at
from mtsearch.algos.marl.mixers import AgentOut, Batch
from mtsearch.validation import fail

_SALT_ACT, _SALT_SAMPLE, _SALT_NOISE, _SALT_EVAL = 11, 12, 13, 14


def run_rng(seed: int, salt: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), salt])


def next_q(
    q_next: torch.Tensor, q_target_next: torch.Tensor, double_q: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bootstrap action and value at t + 1, [..., A] → [...], [...].

    Double Q: the online network picks the action, the target network values it; otherwise
    the target network does both (max over its own values).
    """
    source = q_next if double_q else q_target_next
    actions = source.detach().argmax(-1)
    return actions, q_target_next.gather(-1, actions[..., None]).squeeze(-1)


class QLearner:
    """Agent + mixer parameters of K runs, their target copies, RMSprop, and the train step."""

    def __init__(
        self,
        mixer_cls: type,
        cfg: QConfig,
        n_agents: int,
        n_actions: int,
        obs_dim: int,
        state_dim: int,
        seeds: Sequence[int],
        gamma: Sequence[float],
        device: torch.device | str = "cpu",
        noise_dim: int = 0,
        run_block: int | None = None,
    ) -> None:
        self.cfg = cfg
        self.k = len(seeds)
        self.device = torch.device(device)
        self.noise_dim = noise_dim
        input_dim = obs_dim + n_agents + n_actions
        self.agent = RNNAgent(input_dim, n_agents, n_actions, cfg.rnn_hidden_dim, noise_dim)
        self.mixer = mixer_cls(n_agents, n_actions, state_dim, cfg)
        seeds = [int(s) for s in seeds]
        self.params: Params = self.agent.init_params(seeds, self.device)
        self.params.update(self.mixer.init_params(seeds, self.device))
        self.target: Params = {}
        self.update_targets()
        self.optimiser = torch.optim.RMSprop(
            list(self.params.values()), lr=cfg.lr, alpha=cfg.optim_alpha, eps=cfg.optim_eps
        )
        self.controller = Controller(self.agent, self.k, obs_dim, self.device)
        self.gamma = torch.tensor(list(gamma), dtype=torch.float32, device=self.device)
        self.gamma = self.gamma[:, None, None]
        self.last_target_update = 0
        # Runs per train-step block (default: all K in one computation). Smaller blocks give
        # the same gradients with a smaller working set; make bench compares both.
        self.run_block = self.k if run_block is None else max(1, min(int(run_block), self.k))

    def update_targets(self) -> None:
        self.target = {n: p.detach().clone() for n, p in self.params.items()}

    def agent_out(self, batch: Batch, runs: slice = slice(None)) -> AgentOut:
        """Q-values of online and target agents over all T + 1 slots, and the double-Q target.

        `runs` selects a block of runs (the batch then holds only those runs).
        """
        p = {n: v[runs] for n, v in self.params.items()}
        p_t = {n: v[runs] for n, v in self.target.items()}
        k, bt, t1, n, _ = batch.obs.shape
        last = torch.cat([torch.full_like(batch.actions[:, :, :1], -1), batch.actions], dim=2)
        x = self.controller.inputs(batch.obs, last)  # [K, Bt, T+1, N, in]
        x = x.permute(0, 2, 1, 3, 4).reshape(k, t1, bt * n, -1)
        head_w = head_w_t = None
        if self.noise_dim:
            head_in = self.controller.head_input(batch.noise, self.noise_dim)
            head_w = self.agent.head_weights(p, head_in).flatten(1, 2)
            with torch.no_grad():
                head_w_t = self.agent.head_weights(p_t, head_in).flatten(1, 2)
        q, hidden = self.agent.sequence(p, x, head_w)
        with torch.no_grad():
            q_t, hidden_t = self.agent.sequence(p_t, x, head_w_t)

        def per_episode(v: torch.Tensor) -> torch.Tensor:
            return v.reshape(k, t1, bt, n, -1).permute(0, 2, 1, 3, 4)

        q, hidden, q_t, hidden_t = map(per_episode, (q, hidden, q_t, hidden_t))
        chosen = q[:, :, :-1].gather(-1, batch.actions[..., None]).squeeze(-1)
        next_actions, target_next = next_q(q[:, :, 1:], q_t[:, :, 1:], self.cfg.double_q)
        return AgentOut(q, hidden, q_t, hidden_t, chosen, next_actions, target_next)

    def losses(self, batch: Batch, runs: slice = slice(None)) -> torch.Tensor:
        """Per-run loss of one sampled batch ([K], or the block `runs` of a batch of those runs)."""
        out = self.agent_out(batch, runs)
        p = {n: v[runs] for n, v in self.params.items()}
        p_t = {n: v[runs] for n, v in self.target.items()}
        return self.mixer.loss(p, p_t, batch, out, self.gamma[runs])

    def train_step(self, batch: Batch, episode: int) -> np.ndarray:
        """One RMSprop step on every run; returns the per-run loss. Copies targets on schedule."""
        self.optimiser.zero_grad(set_to_none=False)
        parts = []
        for start in range(0, self.k, self.run_block):
            runs = slice(start, start + self.run_block)
            loss = self.losses(batch.select(runs), runs)
            loss.sum().backward()  # gradients of disjoint runs land in disjoint slices
            parts.append(loss.detach())
        loss = torch.cat(parts)
        self._clip_per_run()
        self.optimiser.step()
        if episode - self.last_target_update >= self.cfg.target_update_interval:
            self.update_targets()
            self.last_target_update = episode
        return loss.detach().cpu().numpy()

    def _clip_per_run(self) -> None:
        """torch's clip_grad_norm_ (coef = max/(norm + 1e-6), at most 1), for each run alone."""
        grads = [p.grad for p in self.params.values()]
        sq = torch.stack([g.reshape(self.k, -1).pow(2).sum(1) for g in grads]).sum(0)
        coef = (self.cfg.grad_norm_clip / (sq.sqrt() + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(coef.reshape(self.k, *([1] * (g.dim() - 1))))

    def run_weights(self, r: int) -> dict[str, np.ndarray]:
        return {n: p.detach()[r].cpu().numpy().copy() for n, p in self.params.items()}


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
    ) -> Iterator:
        specs = list(specs)
        if not specs:
            fail(self.name, "specs", specs, "a non-empty list of RunSpec")
        for s in specs:
            if s.algo != self.name:
                fail(self.name, "spec.algo", s.algo, repr(self.name))
        if len({self.population_key(s) for s in specs}) != 1:
            fail(self.name, "specs", [s.name for s in specs], "runs with one population_key")
        trainer = QTrainer(self, specs, device, progress)
        trainer.train()
        yield from trainer.results()


class QTrainer:
    """Trains one population of runs of a QAlgorithm and turns it into RunResults."""

    def __init__(self, algo: QAlgorithm, specs: list, device, progress) -> None:
        from mtsearch.protocol import TRAIN_STREAM, checkpoint_episodes

        self.algo, self.specs, self.progress = algo, specs, progress
        self.cfg = algo.config_cls.from_dict(dict(specs[0].algo_config))
        self.seeds = [int(s.seed) for s in specs]
        self.k = len(specs)
        self.game = self.cfg.game
        cfg = self.cfg
        if cfg.episodes % cfg.envs_per_run:
            fail(type(cfg).__name__, "envs_per_run", cfg.envs_per_run, "a divisor of episodes")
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
        self.act_rngs = [run_rng(s, _SALT_ACT) for s in self.seeds]
        self.sample_rngs = [run_rng(s, _SALT_SAMPLE) for s in self.seeds]
        self.noise_rngs = [run_rng(s, _SALT_NOISE) for s in self.seeds]
        self.ckpt_at = checkpoint_episodes(cfg.episodes, cfg.checkpoints)
        self.ckpt: dict[str, list] = {}
        self.curves: dict[str, list] = {}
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
        ckpt = 0
        for episode in range(0, cfg.episodes, e_run):
            while ckpt < len(self.ckpt_at) and self.ckpt_at[ckpt] <= episode:
                self._checkpoint(ckpt)
                ckpt += 1
            eps = epsilon_at(
                cfg.epsilon_start, cfg.epsilon_finish, cfg.epsilon_anneal_time, self.t_env
            )
            noise = None
            if self.noise_dim:
                noise = np.stack([g.integers(self.noise_dim, size=e_run) for g in self.noise_rngs])
            ep, records = self.learner.controller.rollout(
                self.learner.params, self.envs, eps, self.act_rngs, noise, self.noise_dim
            )
            self.buffer.insert(ep)
            self.t_env += records["length"].sum(1)
            for key, v in records.items():
                self.curves.setdefault(key, []).append(v)
            for j in range(e_run):
                if self.buffer.can_sample(cfg.batch_size):
                    batch = self.buffer.sample(self.sample_rngs, cfg.batch_size)
                    self.loss[:, episode + j] = self.learner.train_step(batch, episode + j + 1)
            if self.progress is not None:
                self.progress(self.k * e_run)
        while ckpt < len(self.ckpt_at):
            self._checkpoint(ckpt)
            ckpt += 1
        self.wall_s = time.perf_counter() - start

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
        for key, v in res.items():
            self.ckpt.setdefault(key, []).append(v[:, 0])

    def results(self) -> Iterator:
        from mtsearch.protocol import FINAL_STREAM, best_trajectory
        from mtsearch.runs import build_result

        checkpoints = {key: np.stack(v, axis=1) for key, v in self.ckpt.items()}
        curves_all = {key: np.concatenate(v, axis=1) for key, v in self.curves.items()}
        for r, spec in enumerate(self.specs):
            start = time.perf_counter()
            policy = QGreedyPolicy(self.learner, [self.seeds[r]], runs=[r])
            final = self._evaluate(policy, FINAL_STREAM, self.cfg.final_episodes, runs=[r])
            final = {key: v[0] for key, v in final.items()}
            trajectory: dict[str, Any] = {}
            if self.game == "search":
                trajectory = best_trajectory(policy, spec.env, self.seeds[r], final)
            curves = {key: v[r] for key, v in curves_all.items()}
            if "targets_found" not in curves:
                curves["targets_found"] = np.zeros(len(curves["reward"]), dtype=np.int64)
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
