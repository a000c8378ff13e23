"""Improved REINFORCE (paper §4, Algorithms 1-2, Eq. 19), trained as a population.

K runs that share n_agents, n_targets, max_steps and the episode budget train in one batched
computation: per step one forward for all K policies (stacked weights; on the CPU one numba
call, `PolicyStack.rollout_probs`, elsewhere torch), then the numba selection and env step;
after the episode one update for all K runs (runs' parameters are disjoint, so each run gets
its own gradient): on the CPU a hand BPTT from the rollout's records
(`PolicyStack.accumulate_grads`), elsewhere the shared GRU op over the episode again
(`PolicyStack.sequence`, mtsearch.algos.gru); then
per-run grad-norm clipping and RMSprop. Every per-run quantity (env stream, selection stream,
initial weights, optimizer state, buffer shapes) depends only on that run, so a run gives the
same numbers, bit for bit, alone or in any population.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from numba import njit

from mtsearch import rng
from mtsearch.algos.optim import StackedRMSprop
from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
)
from mtsearch.algos.policy import (
    PolicyStack,
    build_inputs,
    fill_inputs,
    input_dim,
    new_records,
)
from mtsearch.algos.population import PopulationAlgorithm, PopulationTrainer
from mtsearch.algos.reinforce_config import ReinforceConfig
from mtsearch.algos.selection import GREEDY, SAMPLE, SELECTIONS, Selector, select_actions
from mtsearch.config import EnvConfig
from mtsearch.protocol import (
    TRAIN_STREAM,
    beyond_keys,
    episode_summary,
)

CURVE_KEYS = ("targets_found", "reward", "length", "discovery_step", "wall_ms")
# Learner diagnostics per training episode (SPEC §2.1): mean entropy of softmax(h) over the
# agent steps, share of steps with G_t > 0, G_0, and the grad norm before clipping.
DIAGNOSTIC_KEYS = ("entropy", "positive_return_share", "return0", "grad_norm")
# S2's evaluation draws: stream key (seed, EVAL_SAMPLE_STREAM + the episode's env stream), above
# every env and selection stream.
EVAL_SAMPLE_STREAM = 1 << 32


@njit(cache=True)
def discounted_returns(rewards, lengths, gamma, out):
    """G_t = Σ_k γ^k r_{t+k} (Eq. 19, Algorithm 1) per run, zero after each run's episode end.

    rewards [K, T], lengths [K], gamma [K] → out [K, T].
    """
    k_runs, t_max = rewards.shape
    for k in range(k_runs):
        g = 0.0
        for t in range(t_max - 1, -1, -1):
            if t >= lengths[k]:
                out[k, t] = 0.0
                continue
            g = rewards[k, t] + gamma[k] * g  # Eq. 12 / Algorithm 1
            out[k, t] = g


def mixed_log_prob(logits: torch.Tensor, actions: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """log p(a) of the behaviour distribution p = (1 - ε)·softmax(logits) + ε/A (Algorithm 2).

    logits [K, T, R, A], actions [K, T, R] (int64), eps [K] → [K, T, R]; stable at ε = 0 and 1.
    """
    n_act = logits.shape[-1]
    e = eps.view(-1, 1, 1)
    logp = torch.log_softmax(logits, dim=-1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    return torch.logaddexp(logp + torch.log1p(-e), torch.log(e / n_act))


def score_log_prob(
    logits: torch.Tensor,
    actions: torch.Tensor,
    eps: torch.Tensor,
    omega2: torch.Tensor,
    lam: torch.Tensor,
) -> torch.Tensor:
    """log q(a) of the normalised Eq. 21 score q ∝ ω₂·p + (1 − ω₂)·λ_t that S1's "sample"
    reading draws from; λ [K, T, R, A] are the rollout's draws, held fixed."""
    n_act = logits.shape[-1]
    e = eps.view(-1, 1, 1, 1)
    w = omega2.view(-1, 1, 1, 1)
    p = (1.0 - e) * torch.softmax(logits, dim=-1) + e / n_act  # Algorithm 2 step 3
    score = w * p + (1.0 - w) * lam  # Eq. 21
    chosen = score.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    return torch.log(chosen) - torch.log(score.sum(dim=-1))


def reinforce_loss(
    logits: torch.Tensor,
    actions: torch.Tensor,
    returns: torch.Tensor,
    lengths: torch.Tensor,
    eps: torch.Tensor,
    behaviour: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Per-run loss [K] = −(1/T_k) Σ_t Σ_i G_t·log p(a_ti) over the run's T_k steps (Eq. 19).

    returns [K, T] must be zero after each run's episode end (that is the mask); lengths [K]
    is the divisor (T_k, or T_k·N_R under S4). `behaviour` = (on [K] bool, ω₂ [K], λ
    [K, T, R, A]) takes log q of the sampled score instead of log p for the runs `on` (S1).
    """
    logp = mixed_log_prob(logits, actions, eps)
    if behaviour is not None:
        on, omega2, lam = behaviour
        logq = score_log_prob(logits, actions, eps, omega2, lam)
        logp = torch.where(on.view(-1, 1, 1), logq, logp)
    return -(returns.unsqueeze(-1) * logp).sum(dim=(1, 2)) / lengths  # Eq. 19


# The PyTorch REINFORCE example's guard against a zero spread.
STANDARDISE_EPS = float(np.finfo(np.float32).eps)


def centre_returns(returns: np.ndarray, lengths: np.ndarray, rows: np.ndarray) -> None:
    """S5: G_t less the mean G_t of the episode's steps, in place, for the runs `rows`; steps
    after an episode's end stay zero."""
    for k in np.flatnonzero(rows):
        n = lengths[k]
        if n > 0:
            returns[k, :n] -= returns[k, :n].mean()


def standardise_returns(returns: np.ndarray, lengths: np.ndarray, rows: np.ndarray) -> None:
    """S5: (G_t − mean) / (std + eps) over the episode's steps, in place, for the runs `rows`,
    as the PyTorch REINFORCE example has it (torch's std: with Bessel's correction); a
    one-step episode has no spread and is only centred."""
    centre_returns(returns, lengths, rows)
    for k in np.flatnonzero(rows):
        n = lengths[k]
        if n > 1:
            returns[k, :n] /= returns[k, :n].std(ddof=1) + STANDARDISE_EPS


RETURN_READINGS = {"centred": centre_returns, "standardised": standardise_returns}


def shape_returns(
    returns: np.ndarray, lengths: np.ndarray, readings: Sequence[str], active: np.ndarray
) -> None:
    """S5 for every run: each active run's returns as its reading has them, in place."""
    for name, apply in RETURN_READINGS.items():
        rows = active & (np.asarray(readings) == name)
        if rows.any():
            apply(returns, lengths, rows)


def episode_diagnostics(
    logits: np.ndarray, returns: np.ndarray, lengths: np.ndarray
) -> dict[str, np.ndarray]:
    """DIAGNOSTIC_KEYS but grad_norm, per run [K], from the rollout's logits [K, T, R, A] and
    the (uncentred) returns [K, T] of its first lengths[k] steps (later rows may be stale)."""
    t_max = returns.shape[1]
    valid = np.arange(t_max)[None, :] < lengths[:, None]  # [K, T]
    logp = torch.log_softmax(torch.from_numpy(logits).double(), dim=-1)
    ent = -(logp.exp() * logp).sum(dim=-1).mean(dim=-1).numpy()  # [K, T]
    steps = np.maximum(lengths, 1)
    return {
        "entropy": np.where(valid, ent, 0.0).sum(axis=1) / steps,
        "positive_return_share": ((returns > 0) & valid).sum(axis=1) / steps,
        "return0": returns[:, 0].copy(),
    }


class StackGreedyPolicy:
    """ε = 0 play of a PolicyStack's runs, for the evaluation protocols: argmax p, or (runs
    with sample[k], SPEC §2.1 S2) a ~ p drawn from a stream keyed on the episode."""

    def __init__(self, stack: PolicyStack, sample: np.ndarray | None = None) -> None:
        self.stack = stack
        self._play: PolicyStack | None = None
        k = stack.params["w_fc"].shape[0]
        self.sample = np.zeros(k, dtype=bool) if sample is None else np.asarray(sample, bool)
        self._states: np.ndarray | None = None

    def seed_episodes(self, seeds: np.ndarray, streams: np.ndarray) -> None:
        if (self._mode == SAMPLE).any():
            self._states = rng.new_streams(seeds, streams + EVAL_SAMPLE_STREAM)

    def reset(self, runs: np.ndarray) -> None:
        runs = np.asarray(runs)
        self._mode = np.where(self.sample[runs], SAMPLE, GREEDY).astype(np.int64)
        self._states = None
        # One run in all envs: one [1, B·N] matmul; else per-env weights [B, N].
        self._flat = bool(np.all(runs == runs[0]))
        self._play = self.stack.select(runs[:1] if self._flat else runs)
        self._b = len(runs)
        self._h = None
        self._last = None

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        b, n, _ = obs.shape
        if self._last is None:
            self._last = np.full((b, n), -1, dtype=np.int64)
        x = build_inputs(obs, self._last, self.stack.n_actions)
        shape = (1, b * n, x.shape[-1]) if self._flat else x.shape
        xt = torch.from_numpy(x.reshape(shape)).to(self.stack.params["w_fc"].device)
        if self._h is None:
            self._h = self._play.initial_hidden(shape[1])
        with torch.no_grad():
            logits, self._h = self._play.step(xt, self._h)
        self.last_logits = logits.reshape(b, n, -1)
        if self._states is None:
            actions = logits.argmax(dim=-1).reshape(b, n).cpu().numpy().astype(np.int64)
        else:
            probs = torch.softmax(logits.double(), dim=-1).reshape(b, n, -1).cpu().numpy()
            actions = np.zeros((b, n), dtype=np.int64)
            ignored = np.zeros(probs.shape)
            zeros = np.zeros(b)
            select_actions(
                probs,
                zeros,
                zeros,
                self._mode,
                ignored,
                ignored,
                active,
                self._states,
                actions,
                ignored,
            )
        self._last = actions
        return actions


def selector_mode(config: ReinforceConfig) -> str:
    """The Selector mode of a config: its selection, or Algorithm 2 with a sampled score (S1)."""
    if config.selection == "preference" and config.preference_action == "sample":
        return "preference-sample"
    return config.selection


class ReinforceTrainer(PopulationTrainer):
    """Trains K runs (env config, ReinforceConfig, seed) together; see the module docstring.

    `members` names the runs (RunSpec keys; by default a hash of each run's configs and
    seed).
    """

    # Bumped when the partial file's contents change or the numerics do (2: the fused numba
    # forward rounds differently, so a task never resumes across the change half in one
    # rounding and half in the other; 3: the diagnostics curves).
    PARTIAL_TRAINER, PARTIAL_VERSION = "reinforce-population", 3
    ONE_THREAD = True

    def __init__(
        self,
        env_configs: list[EnvConfig],
        configs: list[ReinforceConfig],
        seeds: list[int],
        device="cpu",
        progress: Callable[[int], None] | None = None,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
        members: list[str] | None = None,
    ) -> None:
        from mtsearch.env import BatchedSearchEnv, observation_dim

        configs = list(configs)
        if members is None:
            members = [
                _run_identity(e, c, s) for e, c, s in zip(env_configs, configs, seeds, strict=True)
            ]
        c0 = configs[0]
        super().__init__(
            "ReinforceTrainer",
            members,
            seeds,
            env_configs,
            episodes=c0.episodes,
            checkpoints=c0.checkpoints,
            final_episodes=c0.final_episodes,
            progress=progress,
            checkpoint_dir=checkpoint_dir,
            checkpoint_every=checkpoint_every,
        )
        self.configs = configs
        self.device = torch.device(device)
        e0 = self.env_configs[0]
        self.n, self.t_max, self.n_act = e0.n_agents, e0.max_steps, e0.n_actions
        self.stack = PolicyStack.init(
            self.seeds,
            input_dim(observation_dim(self.n, e0.n_obstacles), self.n, self.n_act),
            c0.hidden,
            self.n_act,
            self.device,
        )
        self.opt = StackedRMSprop(
            list(self.stack.params.values()),
            lr=[c.lr for c in self.configs],
            alpha=[c.rmsprop_alpha for c in self.configs],
            eps=[c.rmsprop_eps for c in self.configs],
            max_norm=[math.inf if c.grad_clip is None else c.grad_clip for c in self.configs],
        )
        self.env = BatchedSearchEnv(self.env_configs, seed=self.seeds, stream=TRAIN_STREAM)
        self.selector = Selector(
            self.seeds,
            [selector_mode(c) for c in self.configs],
            [c.omega2 for c in self.configs],
            self.n,
            self.n_act,
        )
        self.gamma = np.array([e.gamma for e in self.env_configs])
        # SPEC §7's task records its per-episode values too.
        curve_keys = CURVE_KEYS + beyond_keys(self.env_configs)
        self.curves = {
            key: np.zeros((self.k, self.episodes)) for key in curve_keys + DIAGNOSTIC_KEYS
        }
        self.ckpt = {key: [] for key in curve_keys + ("success",)}
        self.eval_sample = np.array([c.eval_action == "sample" for c in self.configs])
        self.behaviour = np.array([c.log_prob == "behaviour" for c in self.configs])
        self.return_readings = [c.returns for c in self.configs]
        self.loss_steps = np.array(
            [self.n if c.loss_norm == "steps_agents" else 1 for c in self.configs]
        )
        self.omega2 = np.array([c.omega2 for c in self.configs], dtype=np.float32)
        # On the CPU: hand BPTT from rollout records; elsewhere: the shared GRU op (`sequence`).
        self.fast = self.device.type == "cpu"
        self.rec = (
            new_records(self.k, self.t_max, self.n, c0.hidden, self.n_act) if self.fast else None
        )

    def _policy(self, runs) -> StackGreedyPolicy:
        runs = list(runs)
        if len(runs) == self.k:
            return StackGreedyPolicy(self.stack, self.eval_sample)
        return StackGreedyPolicy(self.stack.select(runs), self.eval_sample[runs])

    def _weights(self, r: int) -> dict[str, np.ndarray]:
        return self.stack.run_weights(r)

    def _model_state(self) -> tuple[dict, dict[str, np.ndarray]]:
        state = {f"param.{n}": t.detach().cpu().numpy() for n, t in self.stack.params.items()}
        for i, sq in enumerate(self.opt.square_avg):
            state[f"rmsprop.{i}"] = sq.cpu().numpy()
        state["env.rng"] = self.env.get_rng_state()
        for name, arr in self.selector.get_rng_state().items():
            state[f"selector.{name}"] = arr
        return {}, state

    def _restore_model(self, meta: dict, state: dict[str, np.ndarray]) -> None:
        with torch.no_grad():
            for n, t in self.stack.params.items():
                t.copy_(torch.from_numpy(state[f"param.{n}"]))
            for i, sq in enumerate(self.opt.square_avg):
                sq.copy_(torch.from_numpy(state[f"rmsprop.{i}"]))
        self.env.set_rng_state(state["env.rng"])
        self.selector.set_rng_state(
            {"states": state["selector.states"], "actions": state["selector.actions"]}
        )

    def _train_batch(self, ep: int) -> None:
        t0 = time.perf_counter()
        k, n, dev, t_max = self.k, self.n, self.device, self.t_max
        eps = np.array([c.epsilon(ep) for c in self.configs])
        obs = self.env.reset()
        self.selector.reset()
        # Buffers always span T_max, so a run's update has the same shapes in any population.
        xs = np.zeros((k, t_max, n, obs.shape[2] + n + self.n_act), dtype=np.float32)
        acts = np.zeros((k, t_max, n), dtype=np.int64)
        lams = (
            np.zeros((k, t_max, n, self.n_act), dtype=np.float32) if self.behaviour.any() else None
        )
        rewards = np.zeros((k, t_max))
        probs = np.zeros((k, n, self.n_act))
        reward = np.empty(k)
        last = np.full((k, n), -1, dtype=np.int64)
        h = None if self.fast else self.stack.initial_hidden(n)
        step_logits = (
            self.rec["logits"] if self.fast else np.zeros((k, t_max, n, self.n_act), np.float32)
        )
        done = self.env.done  # a live view
        active = ~done
        t = 0
        with torch.no_grad():
            while t < t_max and active.any():
                fill_inputs(obs, last, active, xs[:, t])
                if self.fast:
                    self.stack.rollout_probs(xs[:, t], active, self.rec, t, probs)
                else:
                    logits, h = self.stack.step(torch.from_numpy(xs[:, t]).to(dev), h)
                    probs = torch.softmax(logits, dim=-1).cpu().numpy()
                    step_logits[:, t] = logits.cpu().numpy()
                last = self.selector(probs, eps, active)
                acts[:, t] = last
                if lams is not None:
                    lams[:, t] = self.selector.lam
                self.env.step_into(last, obs, reward)
                rewards[:, t] = reward
                np.logical_not(done, out=active)
                t += 1
        lengths = np.asarray(self.env.t, dtype=np.int64).copy()
        returns = np.empty((k, t_max))
        discounted_returns(rewards, lengths, self.gamma, returns)
        diagnostics = episode_diagnostics(step_logits, returns, lengths)
        shape_returns(returns, lengths, self.return_readings, np.ones(k, dtype=bool))
        behaviour = None
        if lams is not None:
            behaviour = (
                torch.from_numpy(self.behaviour).to(dev),
                torch.from_numpy(self.omega2).to(dev),
                torch.from_numpy(lams).to(dev),
            )

        def loss_fn(logits: torch.Tensor) -> torch.Tensor:
            return reinforce_loss(
                logits,
                torch.from_numpy(acts).to(dev),
                torch.from_numpy(returns.astype(np.float32)).to(dev),
                torch.from_numpy((lengths * self.loss_steps).astype(np.float32)).to(dev),
                torch.from_numpy(eps.astype(np.float32)).to(dev),
                behaviour,
            ).sum()

        if self.fast:
            self.stack.accumulate_grads(xs, self.rec, lengths, loss_fn)
        else:
            loss_fn(self.stack.sequence(torch.from_numpy(xs).to(dev))).backward()
        diagnostics["grad_norm"] = self.opt.step().cpu().numpy()
        wall = time.perf_counter() - t0
        res = episode_summary(self.env, rewards.sum(axis=1), wall)
        res.update(diagnostics)
        for key in self.curves:
            self.curves[key][:, ep] = res[key]


class Reinforce(PopulationAlgorithm):
    """The registry object of "reinforce-ap" / "reinforce" (same trainer, other defaults)."""

    trainer_cls = ReinforceTrainer

    def population_key(self, spec) -> tuple:
        """Runs with other hyper-parameters train together: each run has its own."""
        cfg = self.config(spec)
        env = spec.env
        return (
            "reinforce",
            env.n_agents,
            env.n_targets,
            env.max_steps,
            env.n_actions,
            env.n_obstacles,  # the observation's length (SPEC §7 sensor) and one batched env
            cfg.episodes,
            cfg.hidden,
            cfg.checkpoints,
            cfg.final_episodes,
        )

    def make_trainer(self, specs: list, device, progress, **resume) -> ReinforceTrainer:
        return ReinforceTrainer(
            [s.env for s in specs],
            [self.config(s) for s in specs],
            [s.seed for s in specs],
            device,
            progress,
            members=[s.key for s in specs],
            **resume,
        )


def _run_identity(env_config: EnvConfig, config: ReinforceConfig, seed: int) -> str:
    text = json.dumps(
        {"env": env_config.to_dict(), "algo": config.to_dict(), "seed": seed}, sort_keys=True
    )
    return hashlib.sha256(text.encode()).hexdigest()[:20]


REINFORCE_AP = Reinforce("reinforce-ap")
REINFORCE = Reinforce("reinforce")


def compare_selections(
    env_config: EnvConfig,
    selections: tuple[str, ...] = SELECTIONS,
    seeds: tuple[int, ...] = (0,),
    **config: Any,
) -> dict[str, dict[str, np.ndarray]]:
    """Train every (selection, seed) in one population; training curves per selection
    (CURVE_KEYS → [len(seeds), episodes])."""
    runs = [(s, seed) for s in selections for seed in seeds]
    configs = [ReinforceConfig(**{**config, "selection": s}) for s, _ in runs]
    trainer = ReinforceTrainer([env_config] * len(runs), configs, [seed for _, seed in runs])
    trainer.train()
    out = {}
    for i, s in enumerate(selections):
        rows = slice(i * len(seeds), (i + 1) * len(seeds))
        out[s] = {key: v[rows].copy() for key, v in trainer.curves.items()}
    return out
