"""MAPPO (Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent
Games"), trained as a population beside the paper's six algorithms.

A recurrent actor (MLP → GRU → categorical head) shared by a run's agents, on the inputs of the
REINFORCE policy (observation, one-hot agent id, one-hot last action); a centralised critic
V(s) on the env's global state; GAE(γ, λ) on the team reward; the clipped surrogate objective
with an entropy bonus; a clipped Huber value loss on ValueNorm-normalised returns; per-network
grad-norm clipping and Adam; `ppo_epoch` epochs over each batch of episodes, the GRU trained
on chunks of `data_chunk_length` steps from the hidden states the rollout saw (MAPPO's
recurrent generator with one mini-batch). Defaults are MAPPO's (onpolicy/config.py); see
docs/interpretations.md for each value's source and where this task differs.

K runs (seeds) that share the env shapes and the config train in one population: their
parameters are stacked on a leading axis [K, ...], so one batched matmul serves every run
and runs' gradients stay disjoint. Each run plays `rollout_threads` episodes per batch (its
n_rollout_threads envs), all K·E envs in one numba BatchedSearchEnv, one torch call per step.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mtsearch import rng
from mtsearch.algos.gru import gru_cell
from mtsearch.algos.mappo_config import MappoConfig
from mtsearch.algos.optim import StackedAdam
from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
)
from mtsearch.algos.policy import fill_inputs, input_dim
from mtsearch.algos.population import PopulationAlgorithm, PopulationTrainer, spec_runs
from mtsearch.games import make_env
from mtsearch.protocol import (
    TRAIN_STREAM,
    beyond_keys,
    episode_summary,
)

CURVE_KEYS = ("targets_found", "reward", "length", "discovery_step", "wall_ms")
# Learner diagnostics of each PPO batch, stored on each of the batch's episodes.
DIAGNOSTIC_KEYS = ("policy_loss", "value_loss", "entropy", "actor_grad_norm", "critic_grad_norm")
# Action draws of a training batch: a generator keyed (seed, SAMPLE_STREAM, batch), so the
# draws need no state of their own to checkpoint.
SAMPLE_STREAM = 3 << 20


# Networks -----------------------------------------------------------------------------------
# Parameters of K runs stacked on a leading axis; linear weights stored [K, in, out] so that
# torch.baddbmm applies every run's layer to its own rows [K, R, in] at once.


def _orthogonal(g: torch.Generator, out_dim: int, in_dim: int, gain: float) -> np.ndarray:
    w = torch.empty(out_dim, in_dim)
    torch.nn.init.orthogonal_(w, gain=gain, generator=g)
    return w.T.numpy()  # [in, out]


def _mlp_base(g, prefix: str, in_dim: int, hidden: int) -> dict[str, np.ndarray]:
    """MAPPO's MLPBase with layer_N = 1: LayerNorm(input), then two Linear → ReLU → LayerNorm
    (orthogonal init, gain calculate_gain('relu') = √2, zero biases)."""
    relu = math.sqrt(2.0)
    return {
        f"{prefix}.norm_in.w": np.ones((1, in_dim), np.float32),
        f"{prefix}.norm_in.b": np.zeros((1, in_dim), np.float32),
        f"{prefix}.fc1.w": _orthogonal(g, hidden, in_dim, relu),
        f"{prefix}.fc1.b": np.zeros((1, hidden), np.float32),
        f"{prefix}.norm1.w": np.ones((1, hidden), np.float32),
        f"{prefix}.norm1.b": np.zeros((1, hidden), np.float32),
        f"{prefix}.fc2.w": _orthogonal(g, hidden, hidden, relu),
        f"{prefix}.fc2.b": np.zeros((1, hidden), np.float32),
        f"{prefix}.norm2.w": np.ones((1, hidden), np.float32),
        f"{prefix}.norm2.b": np.zeros((1, hidden), np.float32),
    }


def init_weights(seed: int, in_dim: int, state_dim: int, hidden: int, n_actions: int, gain):
    """One run's (actor, critic) parameters, drawn from a generator seeded by the run's seed."""
    g = torch.Generator().manual_seed(int(seed))
    actor = _mlp_base(g, "base", in_dim, hidden)
    actor.update(
        {
            # RNNLayer: nn.GRU with orthogonal weights and zero biases, then a LayerNorm.
            "gru.w_ih": _orthogonal(g, 3 * hidden, hidden, 1.0),
            "gru.b_ih": np.zeros((1, 3 * hidden), np.float32),
            "gru.w_hh": _orthogonal(g, 3 * hidden, hidden, 1.0),
            "gru.b_hh": np.zeros((1, 3 * hidden), np.float32),
            "gru.norm.w": np.ones((1, hidden), np.float32),
            "gru.norm.b": np.zeros((1, hidden), np.float32),
            "head.w": _orthogonal(g, n_actions, hidden, gain),
            "head.b": np.zeros((1, n_actions), np.float32),
        }
    )
    critic = _mlp_base(g, "base", state_dim, hidden)
    critic.update(
        {"v_out.w": _orthogonal(g, 1, hidden, 1.0), "v_out.b": np.zeros((1, 1), np.float32)}
    )
    return actor, critic


def _stack(weights: list[dict[str, np.ndarray]], device) -> dict[str, torch.Tensor]:
    return {
        n: torch.tensor(np.stack([w[n] for w in weights]), device=device).requires_grad_(True)
        for n in weights[0]
    }


def _linear(p: dict[str, torch.Tensor], name: str, x: torch.Tensor) -> torch.Tensor:
    return torch.baddbmm(p[f"{name}.b"], x, p[f"{name}.w"])


def _norm(p: dict[str, torch.Tensor], name: str, x: torch.Tensor) -> torch.Tensor:
    return torch.addcmul(p[f"{name}.b"], F.layer_norm(x, x.shape[-1:]), p[f"{name}.w"])


def base_features(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """MLPBase features [K, R, H] of inputs [K, R, D]."""
    x = _norm(p, "base.norm_in", x)
    x = _norm(p, "base.norm1", torch.relu(_linear(p, "base.fc1", x)))
    return _norm(p, "base.norm2", torch.relu(_linear(p, "base.fc2", x)))


def gru_step(p: dict[str, torch.Tensor], gi: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """The actor's GRU step from input pre-activations gi [K, R, 3H]."""
    return gru_cell(gi, h, p["gru.w_hh"], p["gru.b_hh"])


def actor_step(p, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Logits [K, R, A] and the next hidden state for one step of inputs x [K, R, I]."""
    gi = torch.baddbmm(p["gru.b_ih"], base_features(p, x), p["gru.w_ih"])
    h = gru_step(p, gi, h)
    return _linear(p, "head", _norm(p, "gru.norm", h)), h


def actor_chunks(p, xs: torch.Tensor, h0: torch.Tensor) -> torch.Tensor:
    """Logits [K, L, R, A] of chunks xs [K, L, R, I] that start from hidden states h0 [K, R, H]."""
    k, length, r, i = xs.shape
    gi = torch.baddbmm(p["gru.b_ih"], base_features(p, xs.reshape(k, length * r, i)), p["gru.w_ih"])
    h, hs = h0, []
    for g in gi.reshape(k, length, r, -1).unbind(1):
        h = gru_step(p, g, h)
        hs.append(h)
    out = _norm(p, "gru.norm", torch.cat(hs, dim=1))
    return _linear(p, "head", out).reshape(k, length, r, -1)


def critic_values(p, states: torch.Tensor) -> torch.Tensor:
    """Normalised values [K, R] of global states [K, R, S]."""
    return _linear(p, "v_out", base_features(p, states)).squeeze(-1)


def matmul_precision(device: torch.device, precision: str):
    """The context every network call runs in: bfloat16 matmuls, or plain float32."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bfloat16")


# Learner parts ------------------------------------------------------------------------------


class ValueNorm:
    """MAPPO's ValueNorm per run: debiased running mean and mean square of the returns
    (β = 0.99999, one update per mini-batch), variance clamped at 1e-2."""

    beta, epsilon = 0.99999, 1e-5

    def __init__(self, k: int, device) -> None:
        self.mean = torch.zeros(k, device=device)
        self.mean_sq = torch.zeros(k, device=device)
        self.debias = torch.zeros(k, device=device)

    def update(self, returns: torch.Tensor, mask: torch.Tensor) -> None:
        """returns, mask [K, ...]: each run's masked batch mean and mean square."""
        dims = tuple(range(1, returns.ndim))
        count = mask.sum(dim=dims)
        self.mean.mul_(self.beta).add_((returns * mask).sum(dim=dims) / count * (1 - self.beta))
        self.mean_sq.mul_(self.beta).add_(
            (returns.square() * mask).sum(dim=dims) / count * (1 - self.beta)
        )
        self.debias.mul_(self.beta).add_(1 - self.beta)

    def _mean_std(self, ndim: int) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.mean / self.debias.clamp(min=self.epsilon)
        var = (self.mean_sq / self.debias.clamp(min=self.epsilon) - mean.square()).clamp(min=1e-2)
        shape = (-1,) + (1,) * (ndim - 1)
        return mean.view(shape), var.sqrt().view(shape)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._mean_std(x.ndim)
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._mean_std(x.ndim)
        return x * std + mean


def gae(rewards, values, valid, gamma, lam) -> torch.Tensor:
    """GAE advantages [K, T, E] from rewards, denormalised values and the valid mask [K, T, E]
    (γ [K]); the value after an episode's last step is 0 (every end is terminal: the global
    state carries t / T_max, so the time limit is part of the state)."""
    t_max = rewards.shape[1]
    g = gamma.view(-1, 1)
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[:, 0])
    for t in range(t_max - 1, -1, -1):
        nxt = values[:, t + 1] * valid[:, t + 1] if t + 1 < t_max else torch.zeros_like(last)
        delta = rewards[:, t] + g * nxt - values[:, t]
        live_next = valid[:, t + 1] if t + 1 < t_max else torch.zeros_like(last)
        last = (delta + g * lam * live_next * last) * valid[:, t]
        adv[:, t] = last
    return adv


def huber(e: torch.Tensor, delta: float) -> torch.Tensor:
    a = e.abs()
    return torch.where(a <= delta, 0.5 * e.square(), delta * (a - 0.5 * delta))


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-run mean [K] of x over the entries where mask is 1."""
    dims = tuple(range(1, x.ndim))
    return (x * mask).sum(dim=dims) / mask.sum(dim=dims).clamp(min=1.0)


# Greedy play for the protocols --------------------------------------------------------------


class MappoGreedyPolicy:
    """argmax of the actor's logits, for the evaluation protocols (protocol.GreedyPolicy)."""

    def __init__(self, actor: dict[str, torch.Tensor], n_actions: int, precision: str) -> None:
        self.actor = {n: t.detach() for n, t in actor.items()}
        self.n_actions, self.precision = n_actions, precision

    def reset(self, runs: np.ndarray) -> None:
        runs = np.asarray(runs)
        # One run in all envs: its weights once, rows [1, B·N]; else per-env weights [B, N].
        self._flat = bool(np.all(runs == runs[0]))
        idx = torch.as_tensor(runs[:1] if self._flat else runs)
        self._p = {n: t[idx.to(t.device)] for n, t in self.actor.items()}
        self._h = None
        self._last = None
        self._x = None

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        b, n, d = obs.shape
        if self._last is None:
            self._last = np.full((b, n), -1, dtype=np.int64)
            self._x = np.zeros((b, n, input_dim(d, n, self.n_actions)), dtype=np.float32)
        fill_inputs(obs, self._last, np.ones(b, dtype=np.bool_), self._x)
        shape = (1, b * n, self._x.shape[-1]) if self._flat else self._x.shape
        dev = self._p["head.w"].device
        x = torch.from_numpy(self._x.reshape(shape)).to(dev)
        if self._h is None:
            self._h = torch.zeros(shape[0], shape[1], self._p["gru.w_hh"].shape[1], device=dev)
        with torch.no_grad(), matmul_precision(dev, self.precision):
            logits, self._h = actor_step(self._p, x, self._h)
        self._last = logits.argmax(dim=-1).reshape(b, n).cpu().numpy().astype(np.int64)
        return self._last


def play_game(policy: MappoGreedyPolicy, game: str, runs: np.ndarray, n_episodes: int) -> dict:
    """Greedy episodes [len(runs), n] of a (deterministic) published game; targets_found = 1
    when the return is the game's optimum."""
    start = time.perf_counter()
    b = len(runs) * n_episodes
    env = make_env(game, num_envs=b)
    obs = env.reset()
    policy.reset(np.repeat(runs, n_episodes))
    total = np.zeros(b)
    while not env.done.all():
        obs, reward, _, _, _ = env.step(policy.act(obs, ~env.done))
        total += reward
    found = (total >= env.optimum - 1e-6).astype(np.int64)
    out = {
        "targets_found": found,
        "reward": total,
        "length": env.t,
        "wall_ms": np.full(b, 1000.0 * (time.perf_counter() - start) / b),
        "success": found == 1,
    }
    return {key: v.reshape(len(runs), n_episodes) for key, v in out.items()}


# Registry object and trainer ----------------------------------------------------------------


class MappoTrainer(PopulationTrainer):
    """Trains one population of MAPPO runs (see the module docstring)."""

    PARTIAL_TRAINER, PARTIAL_VERSION = "mappo-population", 1
    ONE_THREAD = True

    def __init__(
        self, specs, device, progress, checkpoint_dir=None, checkpoint_every=CHECKPOINT_EVERY
    ) -> None:
        from mtsearch.env import BatchedSearchEnv

        cfg = MappoConfig.from_dict(dict(specs[0].algo_config))
        super().__init__(
            "mappo",
            **spec_runs(specs, cfg),
            batch=cfg.rollout_threads,
            progress=progress,
            checkpoint_dir=checkpoint_dir,
            checkpoint_every=checkpoint_every,
        )
        self.specs, self.device, self.cfg = specs, torch.device(device), cfg
        e = cfg.rollout_threads
        if self.search:
            env0 = specs[0].env
            configs = [s.env for s in specs for _ in range(e)]
            # Env (k, e) draws from stream key (seed_k, TRAIN_STREAM + e), one numba env for all.
            self.env = BatchedSearchEnv(configs, seed=[s for s in self.seeds for _ in range(e)])
            streams = np.tile(TRAIN_STREAM + np.arange(e), self.k)
            self.env.set_rng_state(rng.new_streams(np.repeat(self.seeds, e), streams))
            self.n, self.n_act, self.t_max = env0.n_agents, env0.n_actions, env0.max_steps
            gamma = [s.env.gamma for s in specs]
        else:
            self.env = make_env(cfg.game, num_envs=self.k * e)
            self.n, self.n_act, self.t_max = (
                self.env.n_agents,
                self.env.n_actions,
                self.env.max_steps,
            )
            gamma = [self.env.gamma] * self.k
        self.gamma = torch.tensor(gamma, dtype=torch.float32, device=self.device)
        self.state_dim = self.env.state_dim
        self.in_dim = input_dim(self.env.observation_dim, self.n, self.n_act)
        weights = [
            init_weights(s, self.in_dim, self.state_dim, cfg.hidden, self.n_act, cfg.gain)
            for s in self.seeds
        ]
        self.actor = _stack([a for a, _ in weights], self.device)
        self.critic = _stack([c for _, c in weights], self.device)
        self.actor_opt = StackedAdam(
            list(self.actor.values()), cfg.lr, cfg.opti_eps, cfg.max_grad_norm
        )
        self.critic_opt = StackedAdam(
            list(self.critic.values()), cfg.critic_lr, cfg.opti_eps, cfg.max_grad_norm
        )
        self.value_norm = ValueNorm(self.k, self.device)
        # Published games have no discovery step.
        self.curve_keys = tuple(k for k in CURVE_KEYS if self.search or k != "discovery_step")
        self.curve_keys += beyond_keys(self.env_configs)  # SPEC §7's task records them too
        self.curves = {
            key: np.zeros((self.k, cfg.episodes)) for key in self.curve_keys + DIAGNOSTIC_KEYS
        }
        self.ckpt = {key: [] for key in self.curve_keys + ("success",)}

    # Training loop ---------------------------------------------------------------------------

    def _rollout(self, episode: int) -> dict[str, Any]:
        """Play one batch: E episodes per run, actions sampled from the actor."""
        k, e, n, dev, t_max = self.k, self.cfg.rollout_threads, self.n, self.device, self.t_max
        chunk = self.cfg.data_chunk_length
        t_pad = -(-t_max // chunk) * chunk  # whole chunks; steps past T_max are invalid
        rows = e * n
        # Each run's uniforms for its whole batch, from a generator keyed on (seed, batch).
        batch = episode // e
        u = np.stack(
            [
                np.random.default_rng([s, SAMPLE_STREAM, batch]).random((t_max, rows))
                for s in self.seeds
            ]
        )
        xs = np.zeros((k, t_pad, rows, self.in_dim), dtype=np.float32)
        h0 = torch.zeros(k, t_pad // chunk, rows, self.cfg.hidden, device=dev)
        acts = np.zeros((k, t_pad, rows), dtype=np.int64)
        logp = torch.zeros(k, t_pad, rows, device=dev)
        states = np.zeros((k, t_pad, e, self.state_dim), dtype=np.float32)
        rewards = np.zeros((k, t_pad, e), dtype=np.float32)
        valid = np.zeros((k, t_pad, e), dtype=np.float32)
        obs = self.env.reset()
        last = np.full((k * e, n), -1, dtype=np.int64)
        step_x = np.zeros((k * e, n, self.in_dim), dtype=np.float32)
        h = torch.zeros(k, rows, self.cfg.hidden, device=dev)
        total = np.zeros(k * e)
        with torch.no_grad(), matmul_precision(dev, self.cfg.matmul_precision):
            for t in range(t_max):
                active = ~np.asarray(self.env.done)
                if not active.any():
                    break
                fill_inputs(obs, last, active, step_x)
                xs[:, t] = step_x.reshape(k, rows, -1)
                states[:, t] = self.env.state().reshape(k, e, -1)
                valid[:, t] = active.reshape(k, e)
                if t % chunk == 0:
                    h0[:, t // chunk] = h
                logits, h = actor_step(self.actor, torch.from_numpy(xs[:, t]).to(dev), h)
                logp_all = torch.log_softmax(logits.float(), dim=-1)
                cdf = logp_all.exp().cumsum(dim=-1).cpu().numpy()
                a = (cdf < u[:, t, :, None]).sum(axis=-1).clip(max=self.n_act - 1)
                acts[:, t] = a
                logp[:, t] = logp_all.gather(-1, torch.from_numpy(a).to(dev)[..., None])[..., 0]
                last = a.reshape(k * e, n)
                obs, reward, _, _, _ = self.env.step(last)
                rewards[:, t] = reward.reshape(k, e)
                total += reward
            # The critic reads no hidden state: all steps' values in one call.
            states_t = torch.from_numpy(states).to(dev)
            values = critic_values(self.critic, states_t.reshape(k, -1, self.state_dim)).float()
        return {
            "xs": torch.from_numpy(xs).to(dev),
            "h0": h0,
            "acts": torch.from_numpy(acts).to(dev),
            "logp": logp,
            "states": states_t,
            "values": values.reshape(k, t_pad, e),
            "rewards": torch.from_numpy(rewards).to(dev),
            "valid": torch.from_numpy(valid).to(dev),
            "total": total,
        }

    def _train_batch(self, episode: int) -> None:
        t0 = time.perf_counter()
        cfg, k, e, n = self.cfg, self.k, self.cfg.rollout_threads, self.n
        b = self._rollout(episode)
        valid = b["valid"]  # [K, T, E]
        with torch.no_grad():
            v_old = self.value_norm.denormalize(b["values"])
            adv = gae(b["rewards"], v_old, valid, self.gamma, cfg.gae_lambda)
            returns = adv + v_old
            # MAPPO normalises the advantages over the whole batch (here: each run's).
            mean = masked_mean(adv, valid).view(-1, 1, 1)
            std = (masked_mean((adv - mean).square(), valid).sqrt()).view(-1, 1, 1)
            adv_n = (adv - mean) / (std + 1e-5)
        # Per agent row (e, i): the team's advantage; chunks of L steps, time-major within.
        agent_valid = valid.repeat_interleave(n, dim=2)  # [K, T, E·N]
        agent_adv = adv_n.repeat_interleave(n, dim=2)
        chunks = b["h0"].shape[1]

        def by_chunk(x: torch.Tensor) -> torch.Tensor:
            """[K, C·L, R, ...] → [K, L, C·R, ...]: chunk c's rows after chunk c-1's."""
            shape = x.shape
            x = x.reshape(k, chunks, cfg.data_chunk_length, *shape[2:]).transpose(1, 2)
            return x.reshape(k, cfg.data_chunk_length, chunks * shape[2], *shape[3:])

        xs, acts, logp_old = by_chunk(b["xs"]), by_chunk(b["acts"]), by_chunk(b["logp"])
        mask, advantage = by_chunk(agent_valid), by_chunk(agent_adv)
        h0 = b["h0"].reshape(k, -1, cfg.hidden)
        flat = (k, -1)
        states = b["states"].reshape(k, -1, b["states"].shape[-1])
        v_mask, v_pred_old, ret = (
            valid.reshape(flat),
            b["values"].reshape(flat),
            returns.reshape(flat),
        )
        stats = {key: torch.zeros(k, device=self.device) for key in DIAGNOSTIC_KEYS}
        for _ in range(cfg.ppo_epoch):
            # Actor: clipped surrogate and entropy bonus over the valid agent steps.
            with matmul_precision(self.device, cfg.matmul_precision):
                logits = actor_chunks(self.actor, xs, h0).float()
            logp_all = torch.log_softmax(logits, dim=-1)
            logp_new = logp_all.gather(-1, acts[..., None])[..., 0]
            ratio = torch.exp(logp_new - logp_old)
            surr = torch.min(
                ratio * advantage,
                ratio.clamp(1.0 - cfg.clip_param, 1.0 + cfg.clip_param) * advantage,
            )
            policy_loss = -masked_mean(surr, mask)
            entropy = masked_mean(-(logp_all.exp() * logp_all).sum(dim=-1), mask)
            (policy_loss - cfg.entropy_coef * entropy).sum().backward()
            actor_norm = self.actor_opt.step()
            # Critic: clipped Huber loss on the ValueNorm-normalised returns.
            self.value_norm.update(ret, v_mask)
            target = self.value_norm.normalize(ret)
            with matmul_precision(self.device, cfg.matmul_precision):
                v = critic_values(self.critic, states).float()
            v_clipped = v_pred_old + (v - v_pred_old).clamp(-cfg.clip_param, cfg.clip_param)
            loss = torch.max(
                huber(target - v, cfg.huber_delta), huber(target - v_clipped, cfg.huber_delta)
            )
            value_loss = masked_mean(loss, v_mask)
            (cfg.value_loss_coef * value_loss).sum().backward()
            critic_norm = self.critic_opt.step()
            for key, val in zip(
                DIAGNOSTIC_KEYS,
                (policy_loss, value_loss, entropy, actor_norm, critic_norm),
                strict=True,
            ):
                stats[key] += val.detach() / cfg.ppo_epoch
        wall = time.perf_counter() - t0
        if self.search:
            res = episode_summary(self.env, b["total"], wall)
        else:
            res = {
                "targets_found": (b["total"] >= self.env.optimum - 1e-6).astype(np.int64),
                "reward": b["total"],
                "length": self.env.t,
                "wall_ms": np.full(k * e, 1000.0 * wall / (k * e)),
            }
        cols = slice(episode, episode + e)
        for key in self.curve_keys:
            self.curves[key][:, cols] = np.asarray(res[key]).reshape(k, e)
        for key, val in stats.items():
            self.curves[key][:, cols] = val.cpu().numpy()[:, None]

    # Protocols and results -------------------------------------------------------------------

    def _policy(self, runs):
        policy = MappoGreedyPolicy(self.actor, self.n_act, self.cfg.matmul_precision)
        runs = list(runs)
        # run_episodes plays the policy's run 0 when it plays one run: make that runs[0].
        return _OneRun(policy, runs[0]) if len(runs) == 1 else policy

    def _evaluate(self, policy, stream: int, n_episodes: int, runs) -> dict:
        if not self.search:
            return play_game(policy, self.cfg.game, np.asarray(list(runs)), n_episodes)
        return super()._evaluate(policy, stream, n_episodes, runs)

    def _weights(self, r: int) -> dict[str, np.ndarray]:
        weights = {f"actor.{n}": t.detach()[r].cpu().numpy() for n, t in self.actor.items()}
        weights.update({f"critic.{n}": t.detach()[r].cpu().numpy() for n, t in self.critic.items()})
        return weights

    # Partial state ---------------------------------------------------------------------------

    def _nets(self):
        return (("actor", self.actor, self.actor_opt), ("critic", self.critic, self.critic_opt))

    def _model_state(self) -> tuple[dict, dict[str, np.ndarray]]:
        state: dict[str, np.ndarray] = {}
        for net, params, opt in self._nets():
            for i, (name, p) in enumerate(params.items()):
                state[f"{net}.{name}"] = p.detach().cpu().numpy()
                state[f"{net}.adam_m.{name}"] = opt.m[i].cpu().numpy()
                state[f"{net}.adam_v.{name}"] = opt.v[i].cpu().numpy()
            state[f"{net}.adam_t"] = np.full(self.k, opt.t, dtype=np.int64)
        for name in ("mean", "mean_sq", "debias"):
            state[f"value_norm.{name}"] = getattr(self.value_norm, name).cpu().numpy()
        if self.search:
            state["env.rng"] = self.env.get_rng_state().reshape(self.k, -1, 4)
        return {}, state

    def _restore_model(self, meta: dict, state: dict[str, np.ndarray]) -> None:
        if len(set(state["actor.adam_t"].tolist())) != 1:
            raise ValueError("inconsistent Adam step counts")
        with torch.no_grad():
            for net, params, opt in self._nets():
                for i, (name, p) in enumerate(params.items()):
                    p.copy_(torch.from_numpy(state[f"{net}.{name}"]))
                    opt.m[i].copy_(torch.from_numpy(state[f"{net}.adam_m.{name}"]))
                    opt.v[i].copy_(torch.from_numpy(state[f"{net}.adam_v.{name}"]))
                opt.t = int(state[f"{net}.adam_t"][0])
            for name in ("mean", "mean_sq", "debias"):
                getattr(self.value_norm, name).copy_(torch.from_numpy(state[f"value_norm.{name}"]))
        if self.search:
            self.env.set_rng_state(state["env.rng"].reshape(-1, 4))


class _OneRun:
    """A MappoGreedyPolicy that plays run `run` wherever the protocol asks for run 0."""

    def __init__(self, policy: MappoGreedyPolicy, run: int) -> None:
        self.policy, self.run = policy, run

    def reset(self, runs: np.ndarray) -> None:
        self.policy.reset(np.full(len(runs), self.run))

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        return self.policy.act(obs, active)


class Mappo(PopulationAlgorithm):
    """The registry object of "mappo"."""

    trainer_cls = MappoTrainer

    def make_trainer(self, specs: list, device, progress, **resume) -> MappoTrainer:
        return MappoTrainer(specs, device, progress, **resume)


ALGORITHM = Mappo("mappo")
