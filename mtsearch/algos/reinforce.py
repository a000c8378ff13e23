"""Improved REINFORCE (paper §4, Algorithms 1-2, Eq. 19), trained as a population.

K runs that share n_agents, n_targets, max_steps and the episode budget train in one batched
computation: per step one forward for all K policies (stacked weights; on the CPU one numba
call, `PolicyStack.rollout_probs`, elsewhere torch), then the numba selection and env step;
after the episode one update for all K runs (runs' parameters are disjoint, so each run gets
its own gradient): on the CPU a hand BPTT from the rollout's records
(`PolicyStack.accumulate_grads`), elsewhere autograd through a recompute-forward; then
per-run grad-norm clipping and RMSprop. Every per-run quantity (env stream, selection stream,
initial weights, optimizer state, buffer shapes) depends only on that run, so a run gives the
same numbers, bit for bit, alone or in any population.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numba import njit

from mtsearch import rng
from mtsearch.algos.optim import StackedRMSprop
from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
    PartialStateError,
    TrainingDiverged,
    checkpoint_arrays,
    checkpoint_columns,
    load_partial,
    partial_path,
    save_partial,
)
from mtsearch.algos.policy import (
    PolicyStack,
    build_inputs,
    fill_inputs,
    input_dim,
    new_records,
)
from mtsearch.algos.registry import population_specs
from mtsearch.algos.selection import GREEDY, SAMPLE, SELECTIONS, Selector, select_actions
from mtsearch.config import EnvConfig
from mtsearch.config_mixin import ConfigMixin
from mtsearch.protocol import (
    CHECKPOINT_STREAM,
    TRAIN_STREAM,
    checkpoint_episodes,
    episode_summary,
    final_protocol,
    run_episodes,
)
from mtsearch.runs import build_result
from mtsearch.validation import check_choice, check_int, check_real, fail

CURVE_KEYS = ("targets_found", "reward", "length", "discovery_step", "wall_ms")
# Learner diagnostics per training episode (SPEC §2.1): mean entropy of softmax(h) over the
# agent steps, share of steps with G_t > 0, G_0, and the grad norm before clipping.
DIAGNOSTIC_KEYS = ("entropy", "positive_return_share", "return0", "grad_norm")
READING_CHOICES = {
    "preference_action": ("argmax", "sample"),
    "log_prob": ("p", "behaviour"),
    "eval_action": ("argmax", "sample"),
    "eps_schedule": ("linear", "decay"),
    "loss_norm": ("steps", "steps_agents"),
    "returns": ("raw", "centred"),
}
READING_DEFAULTS = {
    **{name: allowed[0] for name, allowed in READING_CHOICES.items()},
    "eps_decay": 0.00064,
    "eps_min": 0.02,
}
# Partial files (mtsearch.algos.partial) of this trainer; bump when their contents change or
# the numerics do (2: the fused numba forward rounds differently, so a task never resumes
# across the change half in one rounding and half in the other; 3: the diagnostics curves).
PARTIAL_TRAINER, PARTIAL_VERSION = "reinforce-population", 3
# S2's evaluation draws: stream key (seed, EVAL_SAMPLE_STREAM + the episode's env stream), above
# every env and selection stream.
EVAL_SAMPLE_STREAM = 1 << 32


@dataclass(frozen=True)
class ReinforceConfig(ConfigMixin):
    """Improved REINFORCE hyper-parameters (paper Table 1 and SPEC §2)."""

    READING_DEFAULTS = READING_DEFAULTS

    episodes: int = 10000  # M_e
    omega2: float = 0.95  # ω₂ of Eq. 21
    selection: str = "preference"  # Algorithm 2; "sample" = plain REINFORCE; "greedy"
    eps_start: float = 0.5  # ε at the first training episode
    eps_end: float = 0.0  # ε at the last; linear in between
    lr: float = 1e-4
    rmsprop_alpha: float = 0.99  # torch default
    rmsprop_eps: float = 1e-8  # torch default
    grad_clip: float | None = 10.0  # max global grad norm per run; None: no clipping (S4)
    hidden: int = 64
    checkpoints: int = 51  # paper protocol: before training and after every M_e/50 episodes
    final_episodes: int = 500  # final protocol: greedy episodes of the trained policy
    # The readings SPEC §2.1 leaves open; each default is SPEC §2's reading.
    preference_action: str = "argmax"  # S1: argmax of Eq. 21's score, or a sample of it
    log_prob: str = "p"  # S1: the loss's log-probability: of p, or of the sampled score
    eval_action: str = "argmax"  # S2: protocols play argmax p, or sample p (at ε = 0)
    eps_schedule: str = "linear"  # S3: linear eps_start → eps_end, or a per-episode decay
    eps_decay: float = 0.00064  # S3 "decay": ε falls this much per episode ...
    eps_min: float = 0.02  # ... to this floor
    loss_norm: str = "steps"  # S4: Eq. 19's sum divided by T, or by T·N_R
    returns: str = "raw"  # S5: G_t as is, or centred on the episode's mean G_t

    def __post_init__(self) -> None:
        o = type(self).__name__
        check_int(o, "episodes", self.episodes, 1, 10**8)
        check_real(o, "omega2", self.omega2, 0.0, 1.0)
        check_choice(o, "selection", self.selection, SELECTIONS)
        check_real(o, "eps_start", self.eps_start, 0.0, 1.0)
        check_real(o, "eps_end", self.eps_end, 0.0, 1.0)
        check_real(o, "lr", self.lr, 0.0, 1.0, lo_open=True)
        check_real(o, "rmsprop_alpha", self.rmsprop_alpha, 0.0, 1.0, hi_open=True)
        check_real(o, "rmsprop_eps", self.rmsprop_eps, 0.0, 1.0, lo_open=True)
        if self.grad_clip is not None:
            check_real(o, "grad_clip", self.grad_clip, 0.0, lo_open=True)
        check_int(o, "hidden", self.hidden, 1, 4096)
        check_int(o, "checkpoints", self.checkpoints, 2, self.episodes + 1)
        check_int(o, "final_episodes", self.final_episodes, 1, 10**7)
        for name, allowed in READING_CHOICES.items():
            check_choice(o, name, getattr(self, name), allowed)
        check_real(o, "eps_decay", self.eps_decay, 0.0, 1.0)
        check_real(o, "eps_min", self.eps_min, 0.0, 1.0)
        if self.selection != "preference":
            for name in ("preference_action", "log_prob"):
                if getattr(self, name) != READING_CHOICES[name][0]:
                    fail(
                        o,
                        name,
                        getattr(self, name),
                        f"{READING_CHOICES[name][0]!r} with selection {self.selection!r} "
                        "(a reading of Algorithm 2's preference selection only)",
                    )
        if self.log_prob == "behaviour" and self.preference_action == "argmax":
            fail(
                o,
                "log_prob",
                self.log_prob,
                "'p' with preference_action 'argmax' (an argmax has no probability of its own)",
            )

    def epsilon(self, episode: int) -> float:
        """ε of a training episode: linear from eps_start (first) to eps_end (last), SPEC §2;
        or (S3 "decay") eps_start less eps_decay per episode, down to eps_min."""
        if self.eps_schedule == "decay":
            return max(self.eps_min, self.eps_start - self.eps_decay * episode)
        frac = episode / (self.episodes - 1) if self.episodes > 1 else 1.0
        return self.eps_start + (self.eps_end - self.eps_start) * frac


@dataclass(frozen=True)
class PlainReinforceConfig(ReinforceConfig):
    """The sampling ablation: a ~ p (plain REINFORCE), everything else as ReinforceConfig."""

    selection: str = "sample"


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


def centre_returns(returns: np.ndarray, lengths: np.ndarray, rows: np.ndarray) -> None:
    """S5: G_t less the mean G_t of the episode's steps, in place, for the runs `rows`; steps
    after an episode's end stay zero."""
    for k in np.flatnonzero(rows):
        n = lengths[k]
        if n > 0:
            returns[k, :n] -= returns[k, :n].mean()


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


def check_device(device) -> torch.device:
    """A usable torch device, or one ValueError naming the allowed values."""
    allowed = "'cpu' or an available accelerator such as 'cuda' / 'cuda:0'"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        fail("train", "device", device, allowed)
    if dev.type == "cuda" and not torch.cuda.is_available():
        fail("train", "device", device, allowed + " (no CUDA device is available here)")
    return dev


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """torch on one intra-op thread: its matrices here are tiny, so threads only add waits."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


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


class Reinforce:
    """The registry object of "reinforce-ap" / "reinforce" (same trainer, other defaults)."""

    def __init__(self, name: str, config_cls: type[ReinforceConfig]) -> None:
        self.name = name
        self.config_cls = config_cls

    def population_key(self, spec) -> tuple:
        cfg = self.config_cls.from_dict(dict(spec.algo_config))
        env = spec.env
        return (
            "reinforce",
            env.n_agents,
            env.n_targets,
            env.max_steps,
            env.n_actions,
            cfg.episodes,
            cfg.hidden,
            cfg.checkpoints,
            cfg.final_episodes,
        )

    def train(
        self,
        specs,
        device="cpu",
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
        configs = [self.config_cls.from_dict(dict(s.algo_config)) for s in specs]
        trainer = PopulationTrainer(
            [s.env for s in specs],
            configs,
            [s.seed for s in specs],
            check_device(device),
            progress,
            checkpoint_dir=checkpoint_dir,
            checkpoint_every=checkpoint_every,
            members=[s.key for s in specs],
        )
        trainer.train()
        yield from trainer.results(specs)


class PopulationTrainer:
    """Trains K runs (env config, ReinforceConfig, seed) together; see the module docstring.

    With a checkpoint_dir, train() saves the complete state (weights, optimizer, RNG streams,
    curves, checkpoint-protocol episodes) to the task's partial file after every
    checkpoint_every training episodes and once trained, and resumes from that file when it
    exists: the numbers are the same, bit for bit, as without the interruption. `members`
    names the runs (RunSpec keys; by default a hash of each run's configs and seed).
    """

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

        self.env_configs, self.configs = list(env_configs), list(configs)
        self.seeds = [int(s) for s in seeds]
        self.device = torch.device(device)
        self.progress = progress
        check_int("PopulationTrainer", "checkpoint_every", checkpoint_every, 1)
        self.checkpoint_every = checkpoint_every
        if members is None:
            members = [
                _run_identity(e, c, s)
                for e, c, s in zip(self.env_configs, self.configs, self.seeds, strict=True)
            ]
        self.members = [str(m) for m in members]
        if len(self.members) != len(self.seeds):
            fail("PopulationTrainer", "members", members, f"{len(self.seeds)} names, one per run")
        self.partial = None
        if checkpoint_dir is not None:
            if len(set(self.members)) != len(self.members):
                fail("PopulationTrainer", "members", members, "distinct runs to checkpoint")
            self.partial = partial_path(checkpoint_dir, self.members)
        e0, c0 = self.env_configs[0], self.configs[0]
        self.k = len(self.seeds)
        self.n, self.t_max, self.n_act = e0.n_agents, e0.max_steps, e0.n_actions
        self.episodes = c0.episodes
        self.stack = PolicyStack.init(
            self.seeds,
            input_dim(observation_dim(self.n), self.n, self.n_act),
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
        self.curves = {
            key: np.zeros((self.k, self.episodes)) for key in CURVE_KEYS + DIAGNOSTIC_KEYS
        }
        self.ckpt_at = checkpoint_episodes(self.episodes, c0.checkpoints)
        self.ckpt = {key: [] for key in CURVE_KEYS + ("success",)}
        self.eval_sample = np.array([c.eval_action == "sample" for c in self.configs])
        self.behaviour = np.array([c.log_prob == "behaviour" for c in self.configs])
        self.centred = np.array([c.returns == "centred" for c in self.configs])
        self.loss_steps = np.array(
            [self.n if c.loss_norm == "steps_agents" else 1 for c in self.configs]
        )
        self.omega2 = np.array([c.omega2 for c in self.configs], dtype=np.float32)
        self.wall_s = 0.0
        # On the CPU: hand BPTT from rollout records; elsewhere: autograd through `sequence`.
        self.fast = self.device.type == "cpu"
        self.rec = (
            new_records(self.k, self.t_max, self.n, c0.hidden, self.n_act) if self.fast else None
        )

    def train(self) -> None:
        with single_thread():
            self._train()

    def _train(self) -> None:
        start = time.perf_counter()
        first, ckpt, before = self._resume()
        if first and self.progress is not None:
            self.progress(self.k * first)
        for ep in range(first, self.episodes):
            while ckpt < len(self.ckpt_at) and self.ckpt_at[ckpt] == ep:
                self._checkpoint(ckpt)
                ckpt += 1
            self._episode(ep)
            if (ep + 1) % self.checkpoint_every == 0 and ep + 1 < self.episodes:
                self._save(ep + 1, ckpt, before + time.perf_counter() - start)
            if self.progress is not None:
                self.progress(self.k)
        while ckpt < len(self.ckpt_at):
            self._checkpoint(ckpt)
            ckpt += 1
        self.wall_s = before + time.perf_counter() - start
        if first < self.episodes:
            # Trained: a kill during the final protocol (results) then costs no training.
            self._save(self.episodes, ckpt, self.wall_s)

    def _state(self, ckpt: int) -> dict[str, np.ndarray]:
        """Everything that carries from one training episode to the next, per run."""
        state = {f"param.{n}": t.detach().cpu().numpy() for n, t in self.stack.params.items()}
        for i, sq in enumerate(self.opt.square_avg):
            state[f"rmsprop.{i}"] = sq.cpu().numpy()
        state["env.rng"] = self.env.get_rng_state()
        for name, arr in self.selector.get_rng_state().items():
            state[f"selector.{name}"] = arr
        for key, v in self.curves.items():
            state[f"curve.{key}"] = v
        done = {key: cols[:ckpt] for key, cols in self.ckpt.items()}
        state.update(checkpoint_arrays(done, self.k, len(self.ckpt_at)))
        return state

    def _save(self, next_episode: int, ckpt: int, wall_s: float) -> None:
        if self.partial is None:
            return
        meta = {"episode": next_episode, "checkpoints_done": ckpt, "wall_s": wall_s}
        save_partial(
            self.partial, PARTIAL_TRAINER, PARTIAL_VERSION, self.members, meta, self._state(ckpt)
        )

    def _resume(self) -> tuple[int, int, float]:
        """(first training episode, checkpoints done, wall seconds so far) from the partial
        file, its state restored; (0, 0, 0.0) without one."""
        if self.partial is None:
            return 0, 0, 0.0
        loaded = load_partial(
            self.partial, PARTIAL_TRAINER, PARTIAL_VERSION, self.members, self._state(0)
        )
        if loaded is None:
            return 0, 0, 0.0
        meta, state = loaded
        first, ckpt, wall = meta.get("episode"), meta.get("checkpoints_done"), meta.get("wall_s")
        due = np.searchsorted(self.ckpt_at, first, side="left") if isinstance(first, int) else -1
        if not (
            isinstance(first, int)
            and 0 < first <= self.episodes
            and ckpt == (len(self.ckpt_at) if first == self.episodes else due)
            and isinstance(wall, float)
        ):
            raise PartialStateError(f"{self.partial}: inconsistent progress fields {meta!r}")
        with torch.no_grad():
            for n, t in self.stack.params.items():
                t.copy_(torch.from_numpy(state[f"param.{n}"]))
            for i, sq in enumerate(self.opt.square_avg):
                sq.copy_(torch.from_numpy(state[f"rmsprop.{i}"]))
        self.env.set_rng_state(state["env.rng"])
        self.selector.set_rng_state(
            {"states": state["selector.states"], "actions": state["selector.actions"]}
        )
        for key in self.curves:
            self.curves[key][...] = state[f"curve.{key}"]
        self.ckpt = checkpoint_columns(state, list(self.ckpt), ckpt)
        return first, ckpt, wall

    def _checkpoint(self, c: int) -> None:
        res = run_episodes(
            StackGreedyPolicy(self.stack, self.eval_sample),
            self.env_configs,
            self.seeds,
            CHECKPOINT_STREAM + c,
            1,
        )
        for key in self.ckpt:
            self.ckpt[key].append(res[key][:, 0])

    def _episode(self, ep: int) -> None:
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
        if self.centred.any():
            centre_returns(returns, lengths, self.centred)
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
        try:
            diagnostics["grad_norm"] = self.opt.step().cpu().numpy()
        except TrainingDiverged as err:
            raise self._diverged(err.runs, ep) from None
        wall = time.perf_counter() - t0
        res = episode_summary(self.env, rewards.sum(axis=1), wall)
        res.update(diagnostics)
        for key in self.curves:
            self.curves[key][:, ep] = res[key]

    def _diverged(self, runs: list[int], ep: int) -> TrainingDiverged:
        """One line: which run, which episode, its last finite norm, where its state is kept."""
        r = runs[0]
        finite = self.curves["grad_norm"][r, :ep]
        last = f"{finite[-1]:.3g}" if ep > 0 else "none (first episode)"
        kept = f"; its last saved state is kept in {self.partial}" if self.partial else ""
        return TrainingDiverged(
            runs,
            f"run {self.members[r]} diverged at training episode {ep}: its gradient norm is not "
            f"finite (last finite norm {last}); no update applied{kept}",
        )

    def results(self, specs) -> Iterator:
        """Final protocol per run, then its RunResult (yielded one run at a time)."""
        checkpoints = {key: np.stack(v, axis=1) for key, v in self.ckpt.items()}
        for r, spec in enumerate(specs):
            with single_thread():
                yield self._result(r, spec, checkpoints)

    def _result(self, r: int, spec, checkpoints: dict[str, np.ndarray]):
        start = time.perf_counter()
        env_cfg, cfg = self.env_configs[r], self.configs[r]
        policy = StackGreedyPolicy(self.stack.select([r]), self.eval_sample[r : r + 1])
        final, trajectory = final_protocol(policy, env_cfg, self.seeds[r], cfg.final_episodes)
        curves = {key: v[r].copy() for key, v in self.curves.items()}
        ckpt = {key: v[r] for key, v in checkpoints.items()}
        ckpt["episode"] = self.ckpt_at.copy()
        # A population's training time is shared evenly between its runs.
        wall = self.wall_s / self.k + (time.perf_counter() - start)
        return build_result(
            spec,
            curves=curves,
            checkpoints=ckpt,
            final_episodes=final,
            trajectory=trajectory,
            weights=self.stack.run_weights(r),
            wall_time_s=wall,
            episodes=self.episodes,
        )


def _run_identity(env_config: EnvConfig, config: ReinforceConfig, seed: int) -> str:
    text = json.dumps(
        {"env": env_config.to_dict(), "algo": config.to_dict(), "seed": seed}, sort_keys=True
    )
    return hashlib.sha256(text.encode()).hexdigest()[:20]


REINFORCE_AP = Reinforce("reinforce-ap", ReinforceConfig)
REINFORCE = Reinforce("reinforce", PlainReinforceConfig)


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
    trainer = PopulationTrainer([env_config] * len(runs), configs, [seed for _, seed in runs])
    trainer.train()
    out = {}
    for i, s in enumerate(selections):
        rows = slice(i * len(seeds), (i + 1) * len(seeds))
        out[s] = {key: v[rows].copy() for key, v in trainer.curves.items()}
    return out
