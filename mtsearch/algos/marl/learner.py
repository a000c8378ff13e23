"""One train step for every value-based baseline: target networks, double Q, masked TD.

K runs of one algorithm train in lockstep (the episode loop is mtsearch.algos.marl.trainer):
one batched train step per collected episode. Runs share no parameters and their losses are
summed, so each run gets its own gradients; grad clipping is per run. Each train step leaves
PyMARL's learner statistics per run in `last_stats`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from mtsearch.algos.marl.agent import Params, RNNAgent
from mtsearch.algos.marl.config import QConfig
from mtsearch.algos.marl.controller import Controller
from mtsearch.algos.marl.mixers import AgentOut, Batch
from mtsearch.algos.marl.recurrence import live_rows
from mtsearch.algos.optim import clip_coefficients, per_run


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
        self.last_stats: dict[str, np.ndarray] = {}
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
        # Built step-major ([K, T+1, Bt, N, in]): the recurrence walks the step axis.
        x = self.controller.inputs(batch.obs.transpose(1, 2), last.transpose(1, 2))
        x = x.reshape(k, t1, bt * n, -1)
        head_w = head_w_t = None
        if self.noise_dim:
            head_in = self.controller.head_input(batch.noise, self.noise_dim)
            head_w = self.agent.head_weights(p, head_in).flatten(1, 2)
            with torch.no_grad():
                head_w_t = self.agent.head_weights(p_t, head_in).flatten(1, 2)
        live = live_rows(batch.lengths, n, t1)
        (q, hidden), (q_t, hidden_t) = self.agent.sequence(p, x, live, head_w, (p_t, head_w_t))

        def per_episode(v: torch.Tensor) -> torch.Tensor:
            return v.reshape(k, t1, bt, n, -1).permute(0, 2, 1, 3, 4)

        q, hidden, q_t, hidden_t = map(per_episode, (q, hidden, q_t, hidden_t))
        chosen = q[:, :, :-1].gather(-1, batch.actions[..., None]).squeeze(-1)
        next_actions, target_next = next_q(q[:, :, 1:], q_t[:, :, 1:], self.cfg.double_q)
        return AgentOut(q, hidden, q_t, hidden_t, chosen, next_actions, target_next)

    def losses(
        self,
        batch: Batch,
        runs: slice = slice(None),
        stats: dict[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Per-run loss of one sampled batch ([K], or the block `runs` of a batch of those runs).

        A `stats` dict receives the block's TD statistics (mixers.td_stats).
        """
        out = self.agent_out(batch, runs)
        p = {n: v[runs] for n, v in self.params.items()}
        p_t = {n: v[runs] for n, v in self.target.items()}
        return self.mixer.loss(p, p_t, batch, out, self.gamma[runs], stats)

    def train_step(self, batch: Batch, episode: int) -> np.ndarray:
        """One RMSprop step on every run; returns the per-run loss. Copies targets on schedule."""
        self.optimiser.zero_grad(set_to_none=False)
        parts, blocks = [], []
        for start in range(0, self.k, self.run_block):
            runs = slice(start, start + self.run_block)
            blocks.append({})
            loss = self.losses(batch.select(runs), runs, blocks[-1])
            loss.sum().backward()  # gradients of disjoint runs land in disjoint slices
            parts.append(loss.detach())
        loss = torch.cat(parts)
        grad_norm = self._clip_per_run()
        self.optimiser.step()
        if episode - self.last_target_update >= self.cfg.target_update_interval:
            self.update_targets()
            self.last_target_update = episode
        stats = {"grad_norm": grad_norm}
        stats.update({s: torch.cat([b[s] for b in blocks]) for s in blocks[0]})
        self.last_stats = {s: v.cpu().numpy().astype(np.float64) for s, v in stats.items()}
        return loss.detach().cpu().numpy()

    def _clip_per_run(self) -> torch.Tensor:
        """The stacked trainers' one clipping path (mtsearch.algos.optim), in place, before
        torch's RMSprop; returns the per-run norm before clipping, [K].

        The squares are summed parameter by parameter, then across parameters in one stacked
        sum: the rounding every stored Q run was trained with (optim's running sum rounds
        differently in the last bit).
        """
        params = list(self.params.values())
        sq = torch.stack([p.grad.reshape(self.k, -1).pow(2).sum(1) for p in params]).sum(0)
        norm, coef = clip_coefficients(params, self.cfg.grad_norm_clip, sq.sqrt())
        for p in params:
            p.grad.mul_(per_run(coef, p))
        return norm

    def run_weights(self, r: int) -> dict[str, np.ndarray]:
        return {n: p.detach()[r].cpu().numpy().copy() for n, p in self.params.items()}
