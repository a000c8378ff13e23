"""The recurrent policy shared by all agents (SPEC §2), for one run or a stacked population.

Linear(input → H) → ReLU → GRUCell(H) → Linear(H → A); h = softmax of the output. The input
is the observation, the agent's one-hot id and its one-hot last action (zero at t = 0).
`PolicyStack` holds K runs' parameters stacked on a leading axis, so one batched matmul
(`torch.baddbmm`) serves the whole population; runs' parameters stay disjoint. Training on
the CPU runs the rollout step as one numba kernel (`policy_forward`) and the update as a hand
BPTT (`PolicyStack.accumulate_grads`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from numba import njit
from torch import nn

from mtsearch.algos.gru import gru_cell, gru_sequence


def input_dim(obs_dim: int, n_agents: int, n_actions: int) -> int:
    return obs_dim + n_agents + n_actions


def build_inputs(obs: np.ndarray, last_action: np.ndarray, n_actions: int) -> np.ndarray:
    """Policy inputs [B, N, I] (float32) from obs [B, N, D] and last actions [B, N] (-1 = none)."""
    b, n, d = obs.shape
    x = np.zeros((b, n, d + n + n_actions), dtype=np.float32)
    x[:, :, :d] = obs
    x[:, np.arange(n), d + np.arange(n)] = 1.0
    bi, ai = np.nonzero(last_action >= 0)
    x[bi, ai, d + n + last_action[bi, ai]] = 1.0
    return x


@njit(cache=True)
def fill_inputs(obs, last_action, active, out):
    """`build_inputs` written into out [B, N, I] in place; rows of inactive envs are zeroed."""
    b_envs, n, d = obs.shape
    out[:] = 0.0
    for b in range(b_envs):
        if not active[b]:
            continue
        for i in range(n):
            for j in range(d):
                out[b, i, j] = obs[b, i, j]
            out[b, i, d + i] = 1.0
            if last_action[b, i] >= 0:
                out[b, i, d + n + last_action[b, i]] = 1.0


class RecurrentPolicy(nn.Module):
    """One run's policy with standard torch layers: the reference for PolicyStack."""

    def __init__(self, in_dim: int, hidden: int = 64, n_actions: int = 3) -> None:
        super().__init__()
        self.fc = nn.Linear(in_dim, hidden)
        self.gru = nn.GRUCell(hidden, hidden)
        self.head = nn.Linear(hidden, n_actions)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.gru(torch.relu(self.fc(x)), h)
        return self.head(h), h


class PolicyStack:
    """K runs' policy parameters, each tensor shaped [K, ...] (weights stored as [K, in, out])."""

    def __init__(self, params: dict[str, torch.Tensor]) -> None:
        self.params = params
        self._work: tuple[np.ndarray, np.ndarray] | None = None  # BPTT buffers, reused
        # numpy views of the (CPU) parameters for the numba rollout; updates are in place.
        self._views: tuple[np.ndarray, ...] | None = None
        self.k, self.in_dim, self.hidden = params["w_fc"].shape
        self.n_actions = params["w_head"].shape[2]

    @classmethod
    def init(
        cls, seeds, in_dim: int, hidden: int = 64, n_actions: int = 3, device="cpu"
    ) -> PolicyStack:
        """torch's default init (U(±1/√fan_in)), each run drawn from its own seeded generator."""
        weights = []
        for seed in seeds:
            g = torch.Generator().manual_seed(int(seed))
            w = {}
            for name, shape, fan_in in (
                ("fc.weight", (hidden, in_dim), in_dim),
                ("fc.bias", (hidden,), in_dim),
                ("gru.weight_ih", (3 * hidden, hidden), hidden),
                ("gru.bias_ih", (3 * hidden,), hidden),
                ("gru.weight_hh", (3 * hidden, hidden), hidden),
                ("gru.bias_hh", (3 * hidden,), hidden),
                ("head.weight", (n_actions, hidden), hidden),
                ("head.bias", (n_actions,), hidden),
            ):
                bound = 1.0 / math.sqrt(fan_in)
                w[name] = (torch.rand(shape, generator=g, dtype=torch.float64) * 2 - 1) * bound
            weights.append({k: v.to(torch.float32).numpy() for k, v in w.items()})
        return cls.from_weights(weights, device)

    @classmethod
    def from_weights(cls, weights: list[dict[str, np.ndarray]], device="cpu") -> PolicyStack:
        """Stack per-run state dicts (RecurrentPolicy names) into one population."""

        def stack(name: str, transpose: bool) -> torch.Tensor:
            arrs = [np.asarray(w[name], dtype=np.float32) for w in weights]
            arrs = [a.T if transpose else a[None, :] for a in arrs]
            t = torch.tensor(np.stack(arrs), device=device)
            return t.contiguous().requires_grad_(True)

        params = {
            "w_fc": stack("fc.weight", True),
            "b_fc": stack("fc.bias", False),
            "w_ih": stack("gru.weight_ih", True),
            "b_ih": stack("gru.bias_ih", False),
            "w_hh": stack("gru.weight_hh", True),
            "b_hh": stack("gru.bias_hh", False),
            "w_head": stack("head.weight", True),
            "b_head": stack("head.bias", False),
        }
        return cls(params)

    def run_weights(self, k: int) -> dict[str, np.ndarray]:
        """Run k's parameters as a RecurrentPolicy state dict (numpy, float32)."""
        p = {n: t.detach()[k].cpu().numpy() for n, t in self.params.items()}
        return {
            "fc.weight": p["w_fc"].T.copy(),
            "fc.bias": p["b_fc"][0].copy(),
            "gru.weight_ih": p["w_ih"].T.copy(),
            "gru.bias_ih": p["b_ih"][0].copy(),
            "gru.weight_hh": p["w_hh"].T.copy(),
            "gru.bias_hh": p["b_hh"][0].copy(),
            "head.weight": p["w_head"].T.copy(),
            "head.bias": p["b_head"][0].copy(),
        }

    def select(self, runs: np.ndarray) -> PolicyStack:
        """A stack of the given runs' current parameters (detached copies)."""
        idx = torch.as_tensor(np.asarray(runs), device=self.params["w_fc"].device)
        return PolicyStack({n: t.detach()[idx].clone() for n, t in self.params.items()})

    def initial_hidden(self, rows: int) -> torch.Tensor:
        dev = self.params["w_fc"].device
        return torch.zeros(self.k, rows, self.hidden, device=dev)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """Input-side GRU pre-activations [K, R, 3H] from inputs [K, R, I]."""
        p = self.params
        z = torch.relu(torch.baddbmm(p["b_fc"], x, p["w_fc"]))
        return torch.baddbmm(p["b_ih"], z, p["w_ih"])

    def recur(self, gi: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One GRUCell update from input pre-activations gi."""
        return gru_cell(gi, h, self.params["w_hh"], self.params["b_hh"])

    def logits(self, h: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.params["b_head"], h, self.params["w_head"])

    def step(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step for inputs x [K, R, I] and hidden h [K, R, H] → (logits [K, R, A], h)."""
        h = self.recur(self.embed(x), h)
        return self.logits(h), h

    def sequence(self, xs: torch.Tensor) -> torch.Tensor:
        """Logits [K, T, R, A] of whole episodes xs [K, T, R, I] from a zero hidden state,
        differentiable through the shared GRU op (the update off the CPU, and the reference
        that `accumulate_grads` is tested against)."""
        p = self.params
        k, t, r, i = xs.shape
        a = torch.relu(torch.baddbmm(p["b_fc"], xs.reshape(k, t * r, i), p["w_fc"]))
        weights = (p["w_ih"], p["b_ih"], p["w_hh"], p["b_hh"])
        hs = gru_sequence(a.reshape(k, t, r, -1), weights)
        return self.logits(hs.reshape(k, t * r, -1)).reshape(k, t, r, -1)

    def rollout_probs(
        self, x: np.ndarray, active: np.ndarray, rec: dict[str, np.ndarray], t: int, probs
    ) -> np.ndarray:
        """softmax(`step`) for inputs x [K, R, I] (float32) at step t, into probs [K, R, A]
        (float64), skipping runs with active[k] False; keeps what the hand BPTT needs in
        step t's records (from `new_records`; the hidden state before step t is
        rec["h"][:, t - 1])."""
        if self._views is None:
            self._views = tuple(self.params[n].detach().numpy() for n in PARAM_NAMES)
        recs = (rec["rz"], rec["n"], rec["ghn"], rec["h"], rec["logits"])
        policy_forward(x, t, active, *self._views, *recs, probs)
        return probs

    def accumulate_grads(
        self,
        xs: np.ndarray,
        rec: dict[str, np.ndarray],
        lengths: np.ndarray,
        loss_fn: Callable[[torch.Tensor], torch.Tensor],
    ) -> torch.Tensor:
        """Set the parameters' .grad to d loss_fn(logits) / d params; returns the loss.

        xs [K, T, R, I] (float32) are an episode's inputs and rec the records `rollout_probs`
        kept; run k's episode is its first lengths[k] steps. Later rows must be zero in xs and
        get zero gradient from loss_fn; their records may hold stale (finite) values.
        Backpropagation through time is by hand (CPU): the sequential part is one numba loop;
        every weight gradient is one matmul batched over all T steps.
        """
        p = {n: t.detach() for n, t in self.params.items()}
        k, t, r, i = xs.shape
        hd = self.hidden
        rows = t * r
        hs = torch.from_numpy(rec["h"]).view(k, rows, hd)
        x = torch.from_numpy(xs).view(k, rows, i)
        # Recomputing z is one small matmul; recording it would cost a record's traffic.
        z = torch.baddbmm(p["b_fc"], x, p["w_fc"]).relu_()
        # autograd only from the recorded logits to the loss; the head is done by hand.
        logits = torch.from_numpy(rec["logits"]).requires_grad_(True)
        loss = loss_fn(logits)
        loss.backward()
        d_logits = logits.grad
        if self._work is None or self._work[0].shape != (k, t, r, 3 * hd):
            self._work = (
                np.empty((k, t, r, 3 * hd), dtype=np.float32),
                np.empty((k, t, r, hd), dtype=np.float32),
                np.empty((2, k, 3 * hd), dtype=np.float32),
            )
        d_gi, d_ghn, d_b = self._work
        gru_backward(
            d_logits.numpy(),
            np.ascontiguousarray(p["w_head"].numpy().transpose(0, 2, 1)),
            rec["rz"],
            rec["n"],
            rec["ghn"],
            rec["h"],
            np.ascontiguousarray(p["w_hh"].numpy().transpose(0, 2, 1)),
            np.asarray(lengths, dtype=np.int64),
            d_gi,
            d_ghn,
            d_b,
        )
        d_gi_t = torch.from_numpy(d_gi).view(k, rows, 3 * hd)
        d_ghn_t = torch.from_numpy(d_ghn).view(k, rows, hd)
        d_z = torch.bmm(d_gi_t, p["w_ih"].transpose(1, 2))
        d_b_fc = np.empty((k, 1, hd), dtype=np.float32)
        relu_backward(z.numpy(), d_z.numpy(), d_b_fc)
        # h_{t-1} of step 0 is zero, so its rows drop out of the products; d gh = d gi on the
        # r and z columns.
        h_prev_t = hs[:, : rows - r].transpose(1, 2)
        d_logits = d_logits.view(k, rows, -1)
        grads = {
            "w_head": torch.bmm(hs.transpose(1, 2), d_logits),
            "b_head": d_logits.sum(dim=1, keepdim=True),
            "w_ih": torch.bmm(z.transpose(1, 2), d_gi_t),
            "b_ih": torch.from_numpy(d_b[0]).unsqueeze(1).clone(),
            "w_hh": torch.cat(
                (
                    torch.bmm(h_prev_t, d_gi_t[:, r:, : 2 * hd]),
                    torch.bmm(h_prev_t, d_ghn_t[:, r:]),
                ),
                dim=2,
            ),
            "b_hh": torch.from_numpy(d_b[1]).unsqueeze(1).clone(),
            "w_fc": torch.bmm(x.transpose(1, 2), d_z),
            "b_fc": torch.from_numpy(d_b_fc),
        }
        for name, g in grads.items():
            self.params[name].grad = g
        return loss.detach()


# The order of PolicyStack.params, as the numba kernels take them.
PARAM_NAMES = ("w_fc", "b_fc", "w_ih", "b_ih", "w_hh", "b_hh", "w_head", "b_head")


def new_records(k: int, t: int, r: int, hidden: int, n_actions: int) -> dict[str, np.ndarray]:
    """Zeroed rollout records (float32) for `PolicyStack.rollout_probs`: time-major [T, K, R, ·]
    "rz" (r and z gates), "n" (candidate) and "ghn" (the candidate's hidden-side
    pre-activation), so each step writes one contiguous slab of each; run-major [K, T, R, ·]
    "h" (the step's output) and "logits" (the head's), which the update reads as they are."""
    sizes = {"rz": 2 * hidden, "n": hidden, "ghn": hidden}
    rec = {n: np.zeros((t, k, r, w), dtype=np.float32) for n, w in sizes.items()}
    rec["h"] = np.zeros((k, t, r, hidden), dtype=np.float32)
    rec["logits"] = np.zeros((k, t, r, n_actions), dtype=np.float32)
    return rec


@njit(cache=True, fastmath=True)
def _affine(out, bias, inputs, w):
    """out [R, O] = bias [O] + inputs [R, I] @ w [I, O]."""
    for r in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[r, j] = bias[j]
    _matmul_acc(out, inputs, w)


@njit(cache=True, fastmath=True)
def _matmul_acc(out, inputs, w):
    """out [R, O] += inputs [R, I] @ w [I, O] for a few rows R (a step's agents).

    Eight rows of w at a time: out is read and written once per eight rows of w (the loop
    is bound by loads and stores, not multiplies) and those rows stay in L1 for every row of
    R; groups of zero inputs are skipped (exact). Plain 2-D indexing, no row views, lets
    the inner loops vectorize.
    """
    rows, n_in = inputs.shape
    n_out = w.shape[1]
    i = 0
    while i + 8 <= n_in:
        for r in range(rows):
            a0, a1, a2, a3 = inputs[r, i], inputs[r, i + 1], inputs[r, i + 2], inputs[r, i + 3]
            a4, a5, a6, a7 = inputs[r, i + 4], inputs[r, i + 5], inputs[r, i + 6], inputs[r, i + 7]
            if (
                a0 == 0.0
                and a1 == 0.0
                and a2 == 0.0
                and a3 == 0.0
                and a4 == 0.0
                and a5 == 0.0
                and a6 == 0.0
                and a7 == 0.0
            ):
                continue
            for j in range(n_out):
                out[r, j] += (
                    a0 * w[i, j] + a1 * w[i + 1, j] + a2 * w[i + 2, j] + a3 * w[i + 3, j]
                ) + (a4 * w[i + 4, j] + a5 * w[i + 5, j] + a6 * w[i + 6, j] + a7 * w[i + 7, j])
        i += 8
    while i < n_in:
        for r in range(rows):
            a0 = inputs[r, i]
            if a0 != 0.0:
                for j in range(n_out):
                    out[r, j] += a0 * w[i, j]
        i += 1


# Cephes expf: Cody-Waite reduction by ln 2 (split in two), then a degree-7 polynomial.
_LOG2E = np.float32(1.4426950408889634)
_LN2_HI, _LN2_LO = np.float32(0.693359375), np.float32(-2.12194440e-4)
_EXP_POLY = tuple(
    np.float32(c)
    for c in (1.9875691500e-4, 1.3981999507e-3, 8.3334519073e-3, 4.1665795894e-2, 1.6666665459e-1)
)


@njit(cache=True)
def _exp_inplace(v, scale):
    """v = exp(v) for a float32 vector (about 1 ulp), with an int32 scratch of v's size.

    libm's expf does not vectorize; this loop does (no fastmath: it would fold the split ln 2).
    """
    p0, p1, p2, p3, p4 = _EXP_POLY
    for j in range(v.shape[0]):
        x = min(max(v[j], np.float32(-87.0)), np.float32(88.0))
        fx = np.floor(x * _LOG2E + np.float32(0.5))
        x = x - fx * _LN2_HI
        x = x - fx * _LN2_LO
        y = ((((p0 * x + p1) * x + p2) * x + p3) * x + p4) * x + np.float32(0.5)
        v[j] = y * x * x + x + np.float32(1.0)
        scale[j] = (np.int32(fx) + np.int32(127)) << np.int32(23)  # the bits of 2^fx
    two_fx = scale.view(np.float32)
    for j in range(v.shape[0]):
        v[j] *= two_fx[j]


@njit(cache=True, fastmath=True)
def policy_forward(
    x,
    t,
    active,
    w_fc,
    b_fc,
    w_ih,
    b_ih,
    w_hh,
    b_hh,
    w_head,
    b_head,
    rec_rz,
    rec_n,
    rec_ghn,
    rec_h,
    rec_logits,
    probs,
):
    """Linear → ReLU → GRUCell (torch's gate order r, z, n) → Linear of step t for the active
    runs, written into the records (`new_records`), and the softmax into probs [K, R, A]."""
    k_runs, rows, n_in = x.shape
    hd = w_hh.shape[1]
    one, two = np.float32(1.0), np.float32(2.0)
    xk = np.empty((rows, n_in), dtype=np.float32)
    z = np.empty((rows, hd), dtype=np.float32)
    h_prev = np.zeros((rows, hd), dtype=np.float32)
    gi = np.empty((rows, 3 * hd), dtype=np.float32)
    gh = np.empty((rows, 3 * hd), dtype=np.float32)
    e_rz = np.empty(rows * 2 * hd, dtype=np.float32)
    e_n = np.empty(rows * hd, dtype=np.float32)
    scale = np.empty(rows * 2 * hd, dtype=np.int32)
    for kk in range(k_runs):
        # Every step reads all K runs' weights, more than L2 holds: alternating the order
        # makes each step start with the runs the previous one left in cache.
        k = kk if t % 2 == 0 else k_runs - 1 - kk
        if not active[k]:
            continue
        for r in range(rows):
            for i in range(n_in):
                xk[r, i] = x[k, r, i]
            if t > 0:
                for j in range(hd):
                    h_prev[r, j] = rec_h[k, t - 1, r, j]
        _affine(z, b_fc[k, 0], xk, w_fc[k])
        for r in range(rows):
            for j in range(hd):
                z[r, j] = max(z[r, j], np.float32(0.0))
        _affine(gi, b_ih[k, 0], z, w_ih[k])
        _affine(gh, b_hh[k, 0], h_prev, w_hh[k])
        for r in range(rows):
            for j in range(2 * hd):
                e_rz[r * 2 * hd + j] = -(gi[r, j] + gh[r, j])
        _exp_inplace(e_rz, scale)
        for r in range(rows):
            for j in range(2 * hd):
                rg = one / (one + e_rz[r * 2 * hd + j])  # r and z: sigmoid
                e_rz[r * 2 * hd + j] = rg
                rec_rz[t, k, r, j] = rg
            for j in range(hd):
                e_n[r * hd + j] = -two * (
                    gi[r, 2 * hd + j] + e_rz[r * 2 * hd + j] * gh[r, 2 * hd + j]
                )
        _exp_inplace(e_n, scale)
        for r in range(rows):
            for j in range(hd):
                n = two / (one + e_n[r * hd + j]) - one  # tanh(a) = 2 sigmoid(2a) - 1
                zg = e_rz[r * 2 * hd + hd + j]
                rec_n[t, k, r, j] = n
                rec_ghn[t, k, r, j] = gh[r, 2 * hd + j]
                rec_h[k, t, r, j] = n + zg * (h_prev[r, j] - n)
        _head_softmax(rec_h[k, t], w_head[k], b_head[k, 0], rec_logits[k, t], probs[k])


@njit(cache=True, fastmath=True)
def _head_softmax(h, w_head, b_head, logits, probs):
    """logits [R, A] = h [R, H] @ w_head [H, A] + b_head, probs [R, A] = their softmax."""
    rows, hd = h.shape
    n_act = w_head.shape[1]
    w_t = np.empty((n_act, hd), dtype=np.float32)  # transposed, so each logit is one dot
    for j in range(hd):
        for a in range(n_act):
            w_t[a, j] = w_head[j, a]
    for r in range(rows):
        for a in range(n_act):
            acc = np.float32(0.0)
            for j in range(hd):
                acc += h[r, j] * w_t[a, j]
            logits[r, a] = acc + b_head[a]
        top = logits[r].max()
        total = np.float32(0.0)
        for a in range(n_act):
            e = np.exp(logits[r, a] - top)
            probs[r, a] = e
            total += e
        for a in range(n_act):
            probs[r, a] /= total


@njit(cache=True, fastmath=True)
def gru_backward(
    d_logits, w_head_t, rec_rz, rec_n, rec_ghn, rec_h, w_hh_t, lengths, d_gi, d_ghn, d_b
):
    """BPTT of the GRUCell from d loss / d logits: gradients of gi [K, T, R, 3H] and of gh,
    which equals d_gi but for its candidate part, d_ghn [K, T, R, H]; and the bias
    gradients d_b [2, K, 3H] (b_ih, b_hh) summed on the way.

    d_logits [K, T, R, A] reach h_t through w_head_t [K, A, H] (the head); the records are
    those of `new_records`; run k's rows from lengths[k] on get zero gradient. Runs are the
    outer loop, so run k's w_hh_t[k] [3H, H] stays in cache over its whole episode.
    """
    k_runs, t_max, rows, n_act = d_logits.shape
    hd = rec_h.shape[3]
    one = np.float32(1.0)
    carry = np.zeros((rows, hd), dtype=np.float32)
    zero = np.zeros((rows, hd), dtype=np.float32)
    d_gh = np.empty((rows, 3 * hd), dtype=np.float32)
    d_b[:] = 0.0
    for k in range(k_runs):
        d_gi[k, lengths[k] :] = 0.0
        d_ghn[k, lengths[k] :] = 0.0
        carry[:] = 0.0
        for s in range(lengths[k] - 1, -1, -1):
            h_prev = rec_h[k, s - 1] if s > 0 else zero
            _matmul_acc(carry, d_logits[k, s], w_head_t[k])  # d h_t through the head
            for i in range(rows):
                # 1-D rows keep the inner loop simple enough to vectorize.
                rz, nn, ghn, hp = rec_rz[s, k, i], rec_n[s, k, i], rec_ghn[s, k, i], h_prev[i]
                c, dgi, dgh = carry[i], d_gi[k, s, i], d_gh[i]
                for j in range(hd):
                    dh = c[j]
                    rg = rz[j]
                    zg = rz[hd + j]
                    n = nn[j]
                    d_n = dh * (one - zg) * (one - n * n)  # through tanh
                    d_r = d_n * ghn[j] * rg * (one - rg)
                    d_z = dh * (hp[j] - n) * zg * (one - zg)
                    dgi[j] = d_r
                    dgi[hd + j] = d_z
                    dgi[2 * hd + j] = d_n
                    dgh[j] = d_r
                    dgh[hd + j] = d_z
                    dgh[2 * hd + j] = d_n * rg
                    c[j] = dh * zg
                for j in range(3 * hd):
                    d_b[0, k, j] += dgi[j]
                    d_b[1, k, j] += dgh[j]
                for j in range(hd):
                    d_ghn[k, s, i, j] = dgh[2 * hd + j]
            _matmul_acc(carry, d_gh, w_hh_t[k])  # d h_{t-1} through the hidden side


@njit(cache=True)
def relu_backward(z, d_z, d_bias):
    """d_z [K, N, H] = 0 where the ReLU output z is 0 (in place); d_bias [K, 1, H] = Σ_n d_z."""
    d_bias[:] = 0.0
    for k in range(z.shape[0]):
        for n in range(z.shape[1]):
            for j in range(z.shape[2]):
                if z[k, n, j] <= 0.0:
                    d_z[k, n, j] = 0.0
                else:
                    d_bias[k, 0, j] += d_z[k, n, j]
