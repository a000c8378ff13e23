"""The agents' GRU: one cell step (`gru_cell`, for acting) and whole episodes as one autograd
op (`gru_sequence`, for learning), both torch.nn.GRUCell's equations; every trainer uses these.

Recording the cell step by step leaves ~20 tiny autograd nodes per step, so the forward runs
all T steps without a graph and the backward is the hand-written BPTT. The op starts from the
cell's input a = relu(fc1(x)) and does the input projection gi = a·W_ih + b_ih itself, a chunk
of steps at a time: the [K, T, R, 3H] projections and their gradients then never exist whole,
and the working set stays in cache. The backward's per-step pass over the gates is one numba
call on CPU and the same arithmetic in torch ops on other devices. (The Q-learners' own
whole-episode op, with their target networks riding along, is mtsearch.algos.marl.recurrence.)
"""

from __future__ import annotations

import torch
from numba import njit
from torch.autograd.function import once_differentiable

# Rows (steps × R) per chunk of the input projection: a few MB, so it stays in cache.
_CHUNK_ROWS = 2048

Weights = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]


def gru_cell(gi: torch.Tensor, h: torch.Tensor, w_hh: torch.Tensor, b_hh: torch.Tensor):
    """One update of stacked hidden states h [K, R, H] from the input pre-activations
    gi = x·W_ih + b_ih [K, R, 3H] (torch's gate order r, z, n)."""
    hd = h.shape[-1]
    gh = torch.baddbmm(b_hh, h, w_hh)
    rz = torch.sigmoid(gi[..., : 2 * hd] + gh[..., : 2 * hd])
    r, z = rz[..., :hd], rz[..., hd:]
    n = torch.tanh(gi[..., 2 * hd :] + r * gh[..., 2 * hd :])
    return n + z * (h - n)


def _chunks(t_len: int, rows: int) -> list[tuple[int, int]]:
    c = max(1, _CHUNK_ROWS // rows)
    return [(t0, min(t0 + c, t_len)) for t0 in range(0, t_len, c)]


def _split(weights: Weights) -> tuple[torch.Tensor, ...]:
    """W_ih, b_ih with b_hh's r|z part folded in (both add before the sigmoid), W_hh's r|z
    and n columns, and b_hh's n part (it sits inside r·(…))."""
    w_ih, b_ih, w_hh, b_hh = weights
    hd = w_hh.shape[1]
    b_in = torch.cat([b_ih[..., : 2 * hd] + b_hh[..., : 2 * hd], b_ih[..., 2 * hd :]], -1)
    w_rz, w_n = w_hh[..., : 2 * hd].contiguous(), w_hh[..., 2 * hd :].contiguous()
    return w_ih, b_in, w_rz, w_n, b_hh[..., 2 * hd :]


def _forward(a: torch.Tensor, weights: Weights, save: bool) -> tuple:
    """hidden [K, T, R, H]; with `save` also r|z, n and h·W_hn + b_hn of every step
    (step-major, so a step's slice is one block)."""
    w_ih, b_in, w_rz, w_n, b_hn = _split(weights)
    k, hd = w_ih.shape[0], w_n.shape[1]
    _, t_len, rows, _ = a.shape
    hidden = a.new_empty(k, t_len, rows, hd)
    slots = t_len if save else 1
    rz = hidden.new_empty(slots, k, rows, 2 * hd)
    n = hidden.new_empty(slots, k, rows, hd)
    ghn = hidden.new_empty(slots, k, rows, hd)
    h = hidden.new_zeros(k, rows, hd)
    chunk = _Chunk(hidden, k, rows, 3 * hd)
    for t0, t1 in _chunks(t_len, rows):
        gi = chunk(t1 - t0)
        torch.baddbmm(b_in, _flat(a[:, t0:t1]), w_ih, out=_flat(gi))
        for t in range(t0, t1):
            s, gi_t = (t if save else 0), gi[:, t - t0]
            torch.baddbmm(gi_t[..., : 2 * hd], h, w_rz, out=rz[s]).sigmoid_()
            torch.baddbmm(b_hn, h, w_n, out=ghn[s])
            torch.addcmul(gi_t[..., 2 * hd :], rz[s, ..., :hd], ghn[s], out=n[s]).tanh_()
            torch.lerp(n[s], h, rz[s, ..., hd:], out=hidden[:, t])  # n + z·(h − n)
            h = hidden[:, t]
    return hidden, rz, n, ghn


def _flat(v: torch.Tensor) -> torch.Tensor:
    return v.reshape(v.shape[0], -1, v.shape[-1])


class _Chunk:
    """A [K, steps, R, width] buffer per chunk: one for the full chunks, one for the last."""

    def __init__(self, like: torch.Tensor, k: int, rows: int, width: int) -> None:
        self.like, self.shape, self.buffers = like, (k, rows, width), {}

    def __call__(self, steps: int) -> torch.Tensor:
        if steps not in self.buffers:
            k, rows, width = self.shape
            self.buffers[steps] = self.like.new_empty(k, steps, rows, width)
        return self.buffers[steps]


@njit(cache=True, error_model="numpy")
def _grads_numba(t, c, d_hidden, carry, rz, n, ghn, hidden, dgi, dgh, dh_z):
    """Step t of BPTT (row c of the chunks dgi, dgh) for the first K sets (K = d_hidden's
    runs); carry = dgh_{t+1}·W_hhᵀ + dh_{t+1}·z_{t+1} arrives from step t + 1.

    With a_x the pre-activation of gate x: da_n = dh·(1 − z)(1 − n²),
    da_z = dh·(h_prev − n)·z(1 − z), da_r = da_n·(h·W_hn + b_hn)·r(1 − r);
    dgi = (da_r, da_z, da_n), dgh = (da_r, da_z, da_n·r).
    """
    k_runs, _, rows, hd = d_hidden.shape
    for k in range(k_runs):
        for i in range(rows):
            # Row views keep the inner loop on contiguous memory (it vectorizes).
            dh_in, up, g = d_hidden[k, t, i], carry[k, i], ghn[t, k, i]
            r_row, z_row, n_row = rz[t, k, i, :hd], rz[t, k, i, hd:], n[t, k, i]
            h_row = hidden[k, max(t - 1, 0), i]
            gi_row, gh_row, out = dgi[k, c, i], dgh[k, c, i], dh_z[k, i]
            for j in range(hd):
                dh = dh_in[j] + up[j]
                r, z, nn = r_row[j], z_row[j], n_row[j]
                h_prev = h_row[j] if t > 0 else 0.0
                dan = dh * (1 - z) * (1 - nn * nn)
                daz = dh * (h_prev - nn) * z * (1 - z)
                dar = dan * g[j] * r * (1 - r)
                gi_row[j] = dar
                gi_row[hd + j] = daz
                gi_row[2 * hd + j] = dan
                gh_row[j] = dar
                gh_row[hd + j] = daz
                gh_row[2 * hd + j] = dan * r
                out[j] = dh * z


def _grads_torch(t, c, d_hidden, carry, rz, n, ghn, hidden, dgi, dgh, dh_z):
    k, hd = d_hidden.shape[0], d_hidden.shape[-1]
    r, z, nn = rz[t, :k, :, :hd], rz[t, :k, :, hd:], n[t, :k]
    h_prev = torch.zeros_like(nn) if t == 0 else hidden[:k, t - 1]
    dh = d_hidden[:, t] + carry
    dan = dh * (1 - z) * (1 - nn * nn)
    dar = dan * ghn[t, :k] * r * (1 - r)
    daz = dh * (h_prev - nn) * z * (1 - z)
    dgi[:, c] = torch.cat([dar, daz, dan], dim=-1)
    dgh[:, c] = torch.cat([dar, daz, dan * r], dim=-1)
    torch.mul(dh, z, out=dh_z)


def chunk_grads(t0, t1, a, hidden, dgi, dgh, w_ih_t, grads) -> None:
    """Add the chunk of steps t0..t1 − 1 (dgi, dgh [K, steps, R, 3H]) to the weight and bias
    gradients and write its da, all as matmuls over the chunk's rows; grads = (da, dW_ih, db_ih,
    dW_hh, db_hh), updated in place."""
    da, d_wih, d_bi, d_whh, d_bh = grads
    k, _, rows, _ = dgi.shape
    lo = max(t0, 1)  # dW_hh = Σ_t h_{t−1}ᵀ·dgh_t, and h_{−1} = 0
    h_prev = _flat(hidden[:k, lo - 1 : t1 - 1]).transpose(1, 2)
    d_whh.baddbmm_(h_prev, _flat(dgh[:, lo - t0 :]))
    dgi_c, dgh_c = _flat(dgi), _flat(dgh)
    d_bi += dgi_c.sum(1, keepdim=True)
    d_bh += dgh_c.sum(1, keepdim=True)
    d_wih.baddbmm_(_flat(a[:, t0:t1]).transpose(1, 2), dgi_c)  # dW_ih = Σ aᵀ·dgi
    da[:, t0:t1] = torch.bmm(dgi_c, w_ih_t).view(k, t1 - t0, rows, -1)


class GRUSequence(torch.autograd.Function):
    """a [K, T, R, H_in] (the cell's input of every step), W_ih [K, H_in, 3H], b_ih [K, 1, 3H],
    W_hh [K, H, 3H], b_hh [K, 1, 3H], h_0 = 0 → hidden states [K, T, R, H]."""

    @staticmethod
    def forward(ctx, a, w_ih, b_ih, w_hh, b_hh, fused):
        a = a.contiguous()
        hidden, rz, n, ghn = _forward(a, (w_ih, b_ih, w_hh, b_hh), save=True)
        ctx.fused = fused
        ctx.save_for_backward(a, w_ih, w_hh, hidden, rz, n, ghn)
        return hidden

    @staticmethod
    @once_differentiable
    def backward(ctx, d_hidden):
        a, w_ih, w_hh, hidden, rz, n, ghn = ctx.saved_tensors
        k, t_len, rows, hd = d_hidden.shape
        chunk, chunk_h = _Chunk(a, k, rows, 3 * hd), _Chunk(a, k, rows, 3 * hd)
        da = torch.empty_like(a)
        d_wih, d_whh = torch.zeros_like(w_ih), torch.zeros_like(w_hh)
        d_bi, d_bh = a.new_zeros(k, 1, 3 * hd), a.new_zeros(k, 1, 3 * hd)
        carry, dh_z = a.new_zeros(k, rows, hd), a.new_empty(k, rows, hd)
        w_hh_t, w_ih_t = w_hh.transpose(1, 2).contiguous(), w_ih.transpose(1, 2).contiguous()
        grads = _grads_numba if ctx.fused else _grads_torch
        d_hidden = d_hidden.contiguous()
        for t0, t1 in reversed(_chunks(t_len, rows)):
            dgi, dgh = chunk(t1 - t0), chunk_h(t1 - t0)
            tensors = (d_hidden, carry, rz, n, ghn, hidden, dgi, dgh, dh_z)
            arrays = tuple(v.numpy() for v in tensors) if ctx.fused else tensors
            for t in range(t1 - 1, t0 - 1, -1):
                grads(t, t - t0, *arrays)
                torch.baddbmm(dh_z, dgh[:, t - t0], w_hh_t, out=carry)
            chunk_grads(t0, t1, a, hidden, dgi, dgh, w_ih_t, (da, d_wih, d_bi, d_whh, d_bh))
        return da, d_wih, d_bi, d_whh, d_bh, None


def gru_sequence(a: torch.Tensor, weights: Weights, fused: bool | None = None) -> torch.Tensor:
    """Hidden states of every step for `a` with weights (W_ih, b_ih, W_hh, b_hh). `fused`
    (default: on CPU) picks the numba backward kernel.

    Nothing is saved for a backward when no input needs a gradient.
    """
    fused = a.device.type == "cpu" if fused is None else fused
    if torch.is_grad_enabled() and any(v.requires_grad for v in (a, *weights)):
        return GRUSequence.apply(a, *weights, fused)
    with torch.no_grad():
        return _forward(a, weights, save=False)[0]
