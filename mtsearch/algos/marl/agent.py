"""PyMARL RNN agent (fc → ReLU → GRUCell(64) → fc) for a population of K runs at once.

Parameters are plain tensors with a leading run axis, so K runs cost one batched matmul per
layer; each run draws its initial weights from its own generator, so a run starts from the
same weights whatever population it trains in.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mtsearch.algos.marl.recurrence import gru_episodes

Params = dict[str, torch.Tensor]


def run_generators(seeds: list[int], salt: int) -> list[torch.Generator]:
    """One CPU generator per run; `salt` separates the agent, mixer, discriminator draws."""
    gens = []
    for s in seeds:
        g = torch.Generator()
        g.manual_seed((int(s) * 1_000_003 + salt) % (2**63 - 1))
        gens.append(g)
    return gens


def init_linear(
    params: Params,
    name: str,
    gens: list[torch.Generator],
    fan_in: int,
    fan_out: int,
    device: torch.device | str,
) -> None:
    """torch.nn.Linear's init U(±1/√fan_in), per run: weight [K, in, out], bias [K, 1, out]."""
    bound = 1.0 / math.sqrt(fan_in)
    w = torch.stack([torch.rand(fan_in, fan_out, generator=g) for g in gens])
    b = torch.stack([torch.rand(1, fan_out, generator=g) for g in gens])
    params[name + ".w"] = ((w * 2 - 1) * bound).to(device).requires_grad_()
    params[name + ".b"] = ((b * 2 - 1) * bound).to(device).requires_grad_()


# Outputs up to this wide (the Q head's actions, the mixers' scalar V and Q) take NarrowLinear.
_NARROW = 8


class NarrowLinear(torch.autograd.Function):
    """y = x·W + b for a layer with a few output columns, x [K, M, in], W [K, in, out].

    MKL runs x·W with W [in, out] of 3 columns at about 1 G multiply-adds/s, and x·(Wᵀ)ᵀ with
    Wᵀ contiguous several times faster; the weight gradient likewise as (dyᵀ·x)ᵀ, not xᵀ·dy.
    """

    @staticmethod
    def forward(ctx, x, w, b):
        w_t = w.transpose(1, 2).contiguous()
        ctx.save_for_backward(x, w_t)
        return torch.baddbmm(b, x, w_t.transpose(1, 2))

    @staticmethod
    def backward(ctx, dy):
        x, w_t = ctx.saved_tensors
        dx = torch.bmm(dy, w_t) if ctx.needs_input_grad[0] else None
        dw = torch.bmm(dy.transpose(1, 2), x).transpose(1, 2)
        return dx, dw, dy.sum(1, keepdim=True)


def linear(p: Params, name: str, x: torch.Tensor) -> torch.Tensor:
    """x [K, ..., in] → [K, ..., out] with run k's weights."""
    w, b = p[name + ".w"], p[name + ".b"]
    shape = x.shape
    flat = x if x.dim() == 3 else x.reshape(shape[0], -1, shape[-1])
    y = NarrowLinear.apply(flat, w, b) if w.shape[-1] <= _NARROW else torch.baddbmm(b, flat, w)
    return y if x.dim() == 3 else y.reshape(*shape[:-1], w.shape[-1])


class RNNAgent:
    """Shared agent network; with noise_dim > 0 the output layer is MAVEN's hypernetwork head."""

    def __init__(
        self, input_dim: int, n_agents: int, n_actions: int, hidden_dim: int, noise_dim: int = 0
    ) -> None:
        self.input_dim = input_dim
        self.n_agents = n_agents
        self.n_actions = n_actions
        self.hidden_dim = hidden_dim
        self.noise_dim = noise_dim

    def init_params(self, seeds: list[int], device: torch.device | str) -> Params:
        gens = run_generators(seeds, salt=1)
        hd, p = self.hidden_dim, {}
        init_linear(p, "fc1", gens, self.input_dim, hd, device)
        # GRUCell init: every weight and bias U(±1/√hidden), and both projections have fan_in hd.
        init_linear(p, "rnn_in", gens, hd, 3 * hd, device)
        init_linear(p, "rnn_h", gens, hd, 3 * hd, device)
        if self.noise_dim:
            # MAVEN hyper head: W(z, id) ∈ R^{A×H} from the latent and the agent id.
            init_linear(
                p, "hyper", gens, self.noise_dim + self.n_agents, self.n_actions * hd, device
            )
        else:
            init_linear(p, "fc2", gens, hd, self.n_actions, device)
        return p

    def head_weights(self, p: Params, head_in: torch.Tensor) -> torch.Tensor:
        """MAVEN: head_in [K, R, noise_dim + N] → per-row output weights [K, R, A, H]."""
        w = linear(p, "hyper", head_in)
        return w.reshape(*head_in.shape[:-1], self.n_actions, self.hidden_dim)

    def sequence(
        self,
        p: Params,
        x: torch.Tensor,
        live: np.ndarray,
        head_w: torch.Tensor | None = None,
        target: tuple[Params, torch.Tensor | None] | None = None,
    ) -> tuple[tuple[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor] | None]:
        """Whole episodes: x [K, T, R, in] → (q [K, T, R, A], hidden states [K, T, R, H]), the
        recurrence on the rows `live` keeps (recurrence.live_rows); with target = (target
        params, their head weights) also the target network's, gradient-free.

        fc1 of all steps is one matmul; the input projection and the recurrence of both
        networks are one fused op.
        """
        a = torch.relu(linear(p, "fc1", x))
        if target is None:
            hidden, _ = gru_episodes(a, self._rnn(p), live)
            return (self._seq_out(p, hidden, head_w), hidden), None
        p_t, head_w_t = target
        with torch.no_grad():
            a_t = torch.relu(linear(p_t, "fc1", x))
        hidden, hidden_t = gru_episodes(a, self._rnn(p), live, (a_t, self._rnn(p_t)))
        with torch.no_grad():
            q_t = self._seq_out(p_t, hidden_t, head_w_t)
        return (self._seq_out(p, hidden, head_w), hidden), (q_t, hidden_t)

    @staticmethod
    def _rnn(p: Params) -> tuple[torch.Tensor, ...]:
        return p["rnn_in.w"], p["rnn_in.b"], p["rnn_h.w"], p["rnn_h.b"]

    def _seq_out(self, p: Params, hidden: torch.Tensor, head_w: torch.Tensor | None):
        if head_w is None:
            return linear(p, "fc2", hidden)
        return torch.einsum("krah,ktrh->ktra", head_w, hidden)
