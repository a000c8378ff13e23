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
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numba import njit

from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
    PartialStateError,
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
from mtsearch.algos.selection import SELECTIONS, Selector
from mtsearch.config import EnvConfig
from mtsearch.protocol import (
    CHECKPOINT_STREAM,
    TRAIN_STREAM,
    checkpoint_episodes,
    episode_summary,
    final_protocol,
    run_episodes,
)
from mtsearch.runs import build_result, typed_episodes
from mtsearch.validation import check_choice, check_int, check_real, fail, reject_unknown

CURVE_KEYS = ("targets_found", "reward", "length", "discovery_step", "wall_ms")
# Partial files (mtsearch.algos.partial) of this trainer; bump when their contents change or
# the numerics do (2: the fused numba forward rounds differently, so a task never resumes
# across the change half in one rounding and half in the other).
PARTIAL_TRAINER, PARTIAL_VERSION = "reinforce-population", 2


@dataclass(frozen=True)
class ReinforceConfig:
    """Improved REINFORCE hyper-parameters (paper Table 1 and SPEC §2)."""

    episodes: int = 10000  # M_e
    omega2: float = 0.95  # ω₂ of Eq. 21
    selection: str = "preference"  # Algorithm 2; "sample" = plain REINFORCE; "greedy"
    eps_start: float = 0.5  # ε at the first training episode
    eps_end: float = 0.0  # ε at the last; linear in between
    lr: float = 1e-4
    rmsprop_alpha: float = 0.99  # torch default
    rmsprop_eps: float = 1e-8  # torch default
    grad_clip: float = 10.0  # max global grad norm per run
    hidden: int = 64
    checkpoints: int = 51  # paper protocol: before training and after every M_e/50 episodes
    final_episodes: int = 500  # final protocol: greedy episodes of the trained policy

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
        check_real(o, "grad_clip", self.grad_clip, 0.0, lo_open=True)
        check_int(o, "hidden", self.hidden, 1, 4096)
        check_int(o, "checkpoints", self.checkpoints, 2, self.episodes + 1)
        check_int(o, "final_episodes", self.final_episodes, 1, 10**7)

    def epsilon(self, episode: int) -> float:
        """ε of a training episode: linear from eps_start (first) to eps_end (last), SPEC §2."""
        frac = episode / (self.episodes - 1) if self.episodes > 1 else 1.0
        return self.eps_start + (self.eps_end - self.eps_start) * frac

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReinforceConfig:
        if not isinstance(data, dict):
            fail(cls.__name__, "from_dict", data, "a mapping of field names to values")
        reject_unknown(cls.__name__, data, [f.name for f in dataclasses.fields(cls)])
        return cls(**data)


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


def reinforce_loss(
    logits: torch.Tensor,
    actions: torch.Tensor,
    returns: torch.Tensor,
    lengths: torch.Tensor,
    eps: torch.Tensor,
) -> torch.Tensor:
    """Per-run loss [K] = −(1/T_k) Σ_t Σ_i G_t·log p(a_ti) over the run's T_k steps (Eq. 19).

    returns [K, T] must be zero after each run's episode end (that is the mask).
    """
    logp = mixed_log_prob(logits, actions, eps)
    return -(returns.unsqueeze(-1) * logp).sum(dim=(1, 2)) / lengths  # Eq. 19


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


class StackedRMSprop:
    """RMSprop with per-run hyper-parameters on stacked [K, ...] parameters, with per-run
    global grad-norm clipping (as torch's clip_grad_norm_ applied to each run alone)."""

    def __init__(self, params: list[torch.Tensor], lr, alpha, eps, max_norm) -> None:
        self.params = params
        k = params[0].shape[0]
        dev = params[0].device

        def per_run(v) -> torch.Tensor:
            return torch.as_tensor(np.asarray(v, dtype=np.float32), device=dev).reshape(k)

        self.lr, self.alpha, self.eps = per_run(lr), per_run(alpha), per_run(eps)
        self.max_norm = per_run(max_norm)
        self.square_avg = [torch.zeros_like(p) for p in params]

    def grad_norms(self) -> torch.Tensor:
        """Global grad norm of each run [K]."""
        total = None
        for p in self.params:
            s = p.grad.pow(2).sum(dim=tuple(range(1, p.ndim)))
            total = s if total is None else total + s
        return total.sqrt()

    @torch.no_grad()
    def step(self) -> torch.Tensor:
        norms = self.grad_norms()
        coef = (self.max_norm / (norms + 1e-6)).clamp(max=1.0)
        for p, sq in zip(self.params, self.square_avg, strict=True):
            shape = (-1,) + (1,) * (p.ndim - 1)
            g = p.grad * coef.view(shape)
            sq.mul_(self.alpha.view(shape)).addcmul_(g, g * (1.0 - self.alpha).view(shape))
            p.sub_(self.lr.view(shape) * g / (sq.sqrt() + self.eps.view(shape)))
            p.grad = None
        return norms


class StackGreedyPolicy:
    """Greedy (ε = 0, argmax h) play of a PolicyStack's runs, for the evaluation protocols."""

    def __init__(self, stack: PolicyStack) -> None:
        self.stack = stack
        self._play: PolicyStack | None = None

    def reset(self, runs: np.ndarray) -> None:
        runs = np.asarray(runs)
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
        actions = logits.argmax(dim=-1).reshape(b, n).cpu().numpy().astype(np.int64)
        self._last = actions
        return actions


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
            max_norm=[c.grad_clip for c in self.configs],
        )
        self.env = BatchedSearchEnv(self.env_configs, seed=self.seeds, stream=TRAIN_STREAM)
        self.selector = Selector(
            self.seeds,
            [c.selection for c in self.configs],
            [c.omega2 for c in self.configs],
            self.n,
            self.n_act,
        )
        self.gamma = np.array([e.gamma for e in self.env_configs])
        self.curves = {key: np.zeros((self.k, self.episodes)) for key in CURVE_KEYS}
        self.ckpt_at = checkpoint_episodes(self.episodes, c0.checkpoints)
        self.ckpt = {key: [] for key in CURVE_KEYS + ("success",)}
        self.grad_norm = np.zeros((self.k, self.episodes))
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
        state["curve.grad_norm"] = self.grad_norm
        for key, cols in self.ckpt.items():
            arr = typed_episodes({key: np.zeros((self.k, len(self.ckpt_at)))})[key]
            for c, col in enumerate(cols[:ckpt]):
                arr[:, c] = col
            state[f"checkpoint.{key}"] = arr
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
        self.grad_norm[...] = state["curve.grad_norm"]
        for key in self.ckpt:
            self.ckpt[key] = [state[f"checkpoint.{key}"][:, c].copy() for c in range(ckpt)]
        return first, ckpt, wall

    def _checkpoint(self, c: int) -> None:
        res = run_episodes(
            StackGreedyPolicy(self.stack),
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
        rewards = np.zeros((k, t_max))
        probs = np.zeros((k, n, self.n_act))
        reward = np.empty(k)
        last = np.full((k, n), -1, dtype=np.int64)
        h = None if self.fast else self.stack.initial_hidden(n)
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
                last = self.selector(probs, eps, active)
                acts[:, t] = last
                self.env.step_into(last, obs, reward)
                rewards[:, t] = reward
                np.logical_not(done, out=active)
                t += 1
        lengths = np.asarray(self.env.t, dtype=np.int64).copy()
        returns = np.empty((k, t_max))
        discounted_returns(rewards, lengths, self.gamma, returns)

        def loss_fn(logits: torch.Tensor) -> torch.Tensor:
            return reinforce_loss(
                logits,
                torch.from_numpy(acts).to(dev),
                torch.from_numpy(returns.astype(np.float32)).to(dev),
                torch.from_numpy(lengths.astype(np.float32)).to(dev),
                torch.from_numpy(eps.astype(np.float32)).to(dev),
            ).sum()

        if self.fast:
            self.stack.accumulate_grads(xs, self.rec, lengths, loss_fn)
        else:
            loss_fn(self.stack.sequence(torch.from_numpy(xs).to(dev))).backward()
        self.grad_norm[:, ep] = self.opt.step().cpu().numpy()
        wall = time.perf_counter() - t0
        res = episode_summary(self.env, rewards.sum(axis=1), wall)
        for key in CURVE_KEYS:
            self.curves[key][:, ep] = res[key]

    def results(self, specs) -> Iterator:
        """Final protocol per run, then its RunResult (yielded one run at a time)."""
        checkpoints = {key: np.stack(v, axis=1) for key, v in self.ckpt.items()}
        for r, spec in enumerate(specs):
            with single_thread():
                yield self._result(r, spec, checkpoints)

    def _result(self, r: int, spec, checkpoints: dict[str, np.ndarray]):
        start = time.perf_counter()
        env_cfg, cfg = self.env_configs[r], self.configs[r]
        policy = StackGreedyPolicy(self.stack.select([r]))
        final, trajectory = final_protocol(policy, env_cfg, self.seeds[r], cfg.final_episodes)
        curves = {key: v[r] for key, v in self.curves.items()}
        curves["grad_norm"] = self.grad_norm[r].copy()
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
