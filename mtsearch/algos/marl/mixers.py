"""What differs between IQL, VDN, QMIX, QTRAN-base and MAVEN: the mixer and its loss.

Every loss returns one value per run, [K]: runs share no parameters, so summing these before
backward gives each run exactly the gradient it would get alone. Given a `stats` dict, a loss
also fills in PyMARL's learner statistics of its TD part (td_stats), outside the graph.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
import torch.nn.functional as F

from mtsearch.algos.marl.agent import Params, init_linear, linear, run_generators


@dataclass
class Batch:
    """Sampled episodes, run axis first: T steps, T + 1 observation/state slots. The recurrence
    drops rows whose episode has ended when each run's episodes come longest first (as the
    buffer samples them); `lengths` defaults to the mask's."""

    obs: torch.Tensor  # [K, Bt, T+1, N, D]
    state: torch.Tensor  # [K, Bt, T+1, S]
    actions: torch.Tensor  # [K, Bt, T, N] int64
    reward: torch.Tensor  # [K, Bt, T]
    terminated: torch.Tensor  # [K, Bt, T], 1 only on a true (not time-limit) ending
    mask: torch.Tensor  # [K, Bt, T], 1 on real steps, 0 on padding
    noise: torch.Tensor  # [K, Bt] int64, MAVEN's latent (zeros for the others)
    lengths: np.ndarray | None = None  # [K, Bt] int64, steps of each episode

    def __post_init__(self) -> None:
        if self.lengths is None:
            self.lengths = self.mask.sum(-1).cpu().numpy().astype(np.int64)

    def select(self, runs: slice) -> Batch:
        """The same episodes for a block of runs only."""
        return Batch(**{f.name: getattr(self, f.name)[runs] for f in fields(self)})


@dataclass
class AgentOut:
    """Agent Q-values for every slot, online and target networks, plus the double-Q pieces."""

    q: torch.Tensor  # [K, Bt, T+1, N, A]
    hidden: torch.Tensor  # [K, Bt, T+1, N, H]
    q_target: torch.Tensor
    hidden_target: torch.Tensor
    chosen: torch.Tensor  # [K, Bt, T, N]: Q_i(τ_t, u_t)
    next_actions: torch.Tensor  # [K, Bt, T, N]: argmax used for the target at t + 1
    target_next: torch.Tensor  # [K, Bt, T, N]: target Q_i at t + 1 of next_actions


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over real steps only, per run: x, mask [K, ...] → [K]."""
    dims = tuple(range(1, x.dim()))
    return (x * mask).sum(dims) / mask.sum(dims).clamp(min=1.0)


def td_stats(
    q_taken: torch.Tensor, y: torch.Tensor, mask: torch.Tensor, n_agents: int
) -> dict[str, torch.Tensor]:
    """PyMARL q_learner's logged statistics, per run [K]: q_taken, y, mask of equal shape.

    As in PyMARL, the two means divide by mask elements × n_agents, whatever the mixer.
    """
    with torch.no_grad():
        return {
            "td_error_abs": masked_mean((q_taken - y).abs(), mask),
            "q_taken_mean": masked_mean(q_taken, mask) / n_agents,
            "target_mean": masked_mean(y, mask) / n_agents,
        }


def td_target(batch: Batch, next_value: torch.Tensor, gamma: torch.Tensor) -> torch.Tensor:
    """y = r + γ·(1 − terminated)·V(s'): a time-limit ending keeps its bootstrap."""
    r, done = batch.reward, batch.terminated
    if next_value.dim() == r.dim() + 1:  # IQL: one target per agent, same team reward
        r, done, gamma = r[..., None], done[..., None], gamma[..., None]
    return r + gamma * (1 - done) * next_value


def _mlp(p: Params, prefix: str, x: torch.Tensor, n_layers: int) -> torch.Tensor:
    for i in range(n_layers - 1):
        x = torch.relu(linear(p, f"{prefix}.{i}", x))
    return linear(p, f"{prefix}.{n_layers - 1}", x)


def _init_mlp(p, prefix, gens, sizes, device) -> None:
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        init_linear(p, f"{prefix}.{i}", gens, a, b, device)


class NoMixer:
    """IQL: each agent regresses its own Q_i on the team reward."""

    def __init__(self, n_agents: int, n_actions: int, state_dim: int, cfg) -> None:
        self.n_agents = n_agents

    def init_params(self, seeds: list[int], device) -> Params:
        return {}

    def loss(self, p, p_target, batch: Batch, out: AgentOut, gamma, stats=None) -> torch.Tensor:
        y = td_target(batch, out.target_next, gamma).detach()
        mask = batch.mask[..., None].expand_as(y)
        if stats is not None:
            stats.update(td_stats(out.chosen, y, mask, self.n_agents))
        return masked_mean((out.chosen - y) ** 2, mask)


class VDNMixer(NoMixer):
    """VDN: Q_tot = Σ_i Q_i."""

    def mix(self, p, q: torch.Tensor, state: torch.Tensor, batch: Batch) -> torch.Tensor:
        return q.sum(-1)

    def loss(self, p, p_target, batch: Batch, out: AgentOut, gamma, stats=None) -> torch.Tensor:
        q_tot = self.mix(p, out.chosen, batch.state[:, :, :-1], batch)
        target = self.mix(p_target, out.target_next, batch.state[:, :, 1:], batch)
        y = td_target(batch, target, gamma).detach()
        if stats is not None:
            stats.update(td_stats(q_tot, y, batch.mask, self.n_agents))
        return masked_mean((q_tot - y) ** 2, batch.mask)


# QMIX layers that read the state (one matmul on their stacked weights).
_STATE_LAYERS = ("hyper_w1.0", "hyper_wf.0", "V.0", "hyper_b1")


class QMixer(VDNMixer):
    """QMIX: monotonic mixing, hypernetwork weights |W(s)|, ELU hidden layer, V(s) bias."""

    def __init__(self, n_agents: int, n_actions: int, state_dim: int, cfg) -> None:
        self.n_agents = n_agents
        self.embed = cfg.mixing_embed_dim
        self.hyper = cfg.hypernet_embed
        self.state_in = state_dim

    def init_params(self, seeds: list[int], device) -> Params:
        gens, p = run_generators(seeds, salt=2), {}
        s, e, h, n = self.state_in, self.embed, self.hyper, self.n_agents
        _init_mlp(p, "hyper_w1", gens, (s, h, n * e), device)
        init_linear(p, "hyper_b1", gens, s, e, device)
        _init_mlp(p, "hyper_wf", gens, (s, h, e), device)
        _init_mlp(p, "V", gens, (s, e, 1), device)
        return p

    def mixer_state(self, state: torch.Tensor, batch: Batch) -> torch.Tensor:
        return state

    def mix(self, p, q: torch.Tensor, state: torch.Tensor, batch: Batch) -> torch.Tensor:
        """q [K, Bt, T, N], state [K, Bt, T, S] → Q_tot [K, Bt, T]."""
        k, bt, t, n = q.shape
        s = self.mixer_state(state, batch).reshape(k, bt * t, -1)
        first = torch.baddbmm(
            torch.cat([p[f"{m}.b"] for m in _STATE_LAYERS], -1),
            s,
            torch.cat([p[f"{m}.w"] for m in _STATE_LAYERS], -1),
        )
        h_w1, h_wf, h_v, b1 = first.split([self.hyper, self.hyper, self.embed, self.embed], -1)
        w1 = linear(p, "hyper_w1.1", torch.relu(h_w1)).abs().reshape(k, bt * t, n, self.embed)
        w_final = linear(p, "hyper_wf.1", torch.relu(h_wf)).abs()
        v = linear(p, "V.1", torch.relu(h_v)).squeeze(-1)
        # N and E are tiny: broadcast products beat one 1×N·N×E matmul per row.
        hidden = F.elu((q.reshape(k, bt * t, n, 1) * w1).sum(-2) + b1)
        return ((hidden * w_final).sum(-1) + v).reshape(k, bt, t)


class QTranBase:
    """QTRAN-base: joint Q(s, u) on summed (hidden, action) encodings, V(s); TD + opt + nopt."""

    def __init__(self, n_agents: int, n_actions: int, state_dim: int, cfg) -> None:
        self.n_agents, self.n_actions, self.state_dim = n_agents, n_actions, state_dim
        self.embed = cfg.mixing_embed_dim
        self.ae = cfg.rnn_hidden_dim + n_actions
        self.lambda_opt = cfg.opt_loss
        self.lambda_nopt = cfg.nopt_min_loss

    def init_params(self, seeds: list[int], device) -> Params:
        gens, p, e = run_generators(seeds, salt=3), {}, self.embed
        _init_mlp(p, "ae", gens, (self.ae, self.ae, self.ae), device)
        _init_mlp(p, "Q", gens, (self.state_dim + self.ae, e, e, 1), device)
        _init_mlp(p, "V", gens, (self.state_dim, e, e, 1), device)
        return p

    def joint(self, p, state, hidden, actions) -> torch.Tensor:
        """state [K,Bt,T,S], hidden [K,Bt,T,N,H], actions [K,Bt,T,N] → Q_jt [K,Bt,T]."""
        onehot = F.one_hot(actions, self.n_actions).to(hidden.dtype)
        enc = _mlp(p, "ae", torch.cat([hidden, onehot], dim=-1), 2).sum(dim=-2)
        return _mlp(p, "Q", torch.cat([state, enc], dim=-1), 3).squeeze(-1)

    def loss(self, p, p_target, batch: Batch, out: AgentOut, gamma, stats=None) -> torch.Tensor:
        s, s_next = batch.state[:, :, :-1], batch.state[:, :, 1:]
        h = out.hidden[:, :, :-1]
        joint_q = self.joint(p, s, h, batch.actions)
        v = _mlp(p, "V", s, 3).squeeze(-1)
        max_q, greedy = out.q[:, :, :-1].max(dim=-1)
        # Both joint values are targets only: without a graph they cost no activation memory.
        with torch.no_grad():
            target_q = self.joint(p_target, s_next, out.hidden_target[:, :, 1:], out.next_actions)
            greedy_joint_q = self.joint(p, s, h, greedy)
        y = td_target(batch, target_q, gamma)
        if stats is not None:  # the TD part's joint Q is QTRAN's Q_tot
            stats.update(td_stats(joint_q, y, batch.mask, self.n_agents))
        td = masked_mean((joint_q - y) ** 2, batch.mask)
        opt = max_q.sum(-1) - greedy_joint_q + v  # L_opt: Σ max Q_i + V = Q_jt(ū)
        nopt = (out.chosen.sum(-1) - joint_q.detach() + v).clamp(max=0.0)  # L_nopt: ≥ Q_jt(u)
        return (
            td
            + self.lambda_opt * masked_mean(opt**2, batch.mask)
            + self.lambda_nopt * masked_mean(nopt**2, batch.mask)
        )


class MavenMixer(QMixer):
    """MAVEN: QMIX whose hypernetworks also see z, plus a discriminator predicting z (MI loss)."""

    def __init__(self, n_agents: int, n_actions: int, state_dim: int, cfg) -> None:
        super().__init__(n_agents, n_actions, state_dim + cfg.noise_dim, cfg)
        self.noise_dim = cfg.noise_dim
        self.n_actions = n_actions
        self.mi_loss = cfg.mi_loss
        self.discrim_sizes = (
            (n_agents * n_actions + state_dim,)
            + (cfg.discrim_size,) * cfg.discrim_layers
            + (cfg.noise_dim,)
        )

    def init_params(self, seeds: list[int], device) -> Params:
        p = super().init_params(seeds, device)
        _init_mlp(p, "discrim", run_generators(seeds, salt=4), self.discrim_sizes, device)
        return p

    def mixer_state(self, state: torch.Tensor, batch: Batch) -> torch.Tensor:
        z = F.one_hot(batch.noise, self.noise_dim).to(state.dtype)
        z = z[:, :, None, :].expand(*state.shape[:-1], self.noise_dim)
        return torch.cat([state, z], dim=-1)

    def loss(self, p, p_target, batch: Batch, out: AgentOut, gamma, stats=None) -> torch.Tensor:
        td = super().loss(p, p_target, batch, out, gamma, stats)
        soft = torch.softmax(out.q[:, :, :-1], dim=-1).flatten(-2)
        logits = _mlp(
            p, "discrim", torch.cat([soft, batch.state[:, :, :-1]], -1), len(self.discrim_sizes) - 1
        )
        z = batch.noise[:, :, None].expand(batch.mask.shape)
        ce = F.cross_entropy(logits.flatten(0, 2), z.flatten(), reduction="none")
        return td + self.mi_loss * masked_mean(ce.reshape(batch.mask.shape), batch.mask)
