"""The GRU recurrence over whole sequences as one autograd op (torch.nn.GRUCell's equations).

Recording the cell step by step leaves ~20 tiny autograd nodes per step, whose overhead was
the largest single share of a train step. Here the forward runs all T steps without a graph and
the backward is the hand-written BPTT. The forward is a few fused torch ops per step; the
backward's per-step pass over the gates is one numba call on CPU (instead of ~15 torch ops,
and it accumulates db_hh on the way) and the same arithmetic in torch ops on other devices.
"""

from __future__ import annotations

import torch
from numba import njit
from torch.autograd.function import once_differentiable


def _gates(t, s, gi, gh, rz, n, hidden, h0):
    """r, z, n and h_t of step t from gi[:, t] and gh[:, s] = h_{t−1}·W_hh + b_hh."""
    hd = hidden.shape[-1]
    rz_t, n_t, gh_t = rz[s], n[s], gh[s]
    h_prev = h0 if t == 0 else hidden[:, t - 1]
    torch.add(gi[:, t, :, : 2 * hd], gh_t[..., : 2 * hd], out=rz_t).sigmoid_()
    torch.addcmul(gi[:, t, :, 2 * hd :], rz_t[..., :hd], gh_t[..., 2 * hd :], out=n_t).tanh_()
    torch.lerp(n_t, h_prev, rz_t[..., hd:], out=hidden[:, t])  # n + z·(h − n)


@njit(cache=True, error_model="numpy")
def _grads_numba(t, d_hidden, carry, rz, n, gh, hidden, h0, dgi, dgh, dh_z, d_b):
    """Step t of BPTT; carry = dgh_{t+1}·W_hhᵀ + dh_{t+1}·z_{t+1} arrives from step t + 1.

    With a_x the pre-activation of gate x: da_n = dh·(1 − z)(1 − n²),
    da_z = dh·(h_prev − n)·z(1 − z), da_r = da_n·gh_n·r(1 − r);
    dgi = (da_r, da_z, da_n), dgh = (da_r, da_z, da_n·r), and d_b accumulates dgh.
    """
    k_runs, _, rows, hd = hidden.shape
    for k in range(k_runs):
        for i in range(rows):
            for j in range(hd):
                dh = d_hidden[k, t, i, j] + carry[k, i, j]
                r, z, nn = rz[t, k, i, j], rz[t, k, i, hd + j], n[t, k, i, j]
                h_prev = h0[k, i, j] if t == 0 else hidden[k, t - 1, i, j]
                dan = dh * (1 - z) * (1 - nn * nn)
                daz = dh * (h_prev - nn) * z * (1 - z)
                dar = dan * gh[t, k, i, 2 * hd + j] * r * (1 - r)
                dgi[k, t, i, j] = dar
                dgi[k, t, i, hd + j] = daz
                dgi[k, t, i, 2 * hd + j] = dan
                dgh[k, i, j] = dar
                dgh[k, i, hd + j] = daz
                dgh[k, i, 2 * hd + j] = dan * r
                dh_z[k, i, j] = dh * z
                d_b[k, 0, j] += dar
                d_b[k, 0, hd + j] += daz
                d_b[k, 0, 2 * hd + j] += dan * r


def _grads_torch(t, d_hidden, carry, rz, n, gh, hidden, h0, dgi, dgh, dh_z, d_b):
    hd = hidden.shape[-1]
    r, z, nn = rz[t, :, :, :hd], rz[t, :, :, hd:], n[t]
    h_prev = h0 if t == 0 else hidden[:, t - 1]
    dh = d_hidden[:, t] + carry
    dan = dh * (1 - z) * (1 - nn * nn)
    dar = dan * gh[t, :, :, 2 * hd :] * r * (1 - r)
    daz = dh * (h_prev - nn) * z * (1 - z)
    dgi[:, t] = torch.cat([dar, daz, dan], dim=-1)
    torch.cat([dar, daz, dan * r], dim=-1, out=dgh)
    torch.mul(dh, z, out=dh_z)
    d_b += dgh.sum(1, keepdim=True)


def _forward(gi, w_hh, b_hh, h0, save: bool) -> tuple[torch.Tensor, ...]:
    """hidden [K, T, R, H]; with `save` also r|z, n and h·W_hh + b_hh of every step."""
    k, t_len, rows, h3 = gi.shape
    hidden = gi.new_empty(k, t_len, rows, h3 // 3)
    # Step-major, so that each step's slice is one contiguous block whatever K is.
    slots = t_len if save else 1
    gh = gi.new_empty(slots, k, rows, h3)
    rz = gi.new_empty(slots, k, rows, 2 * h3 // 3)
    n = gi.new_empty(slots, k, rows, h3 // 3)
    h = h0
    for t in range(t_len):
        s = t if save else 0
        torch.baddbmm(b_hh, h, w_hh, out=gh[s])
        _gates(t, s, gi, gh, rz, n, hidden, h0)
        h = hidden[:, t]
    return hidden, rz, n, gh


class GRUSequence(torch.autograd.Function):
    """gi [K, T, R, 3H] (x·W_ih + b_ih of every step), W_hh [K, H, 3H], b_hh [K, 1, 3H],
    h0 [K, R, H] → hidden states [K, T, R, H]."""

    @staticmethod
    def forward(ctx, gi, w_hh, b_hh, h0, fused):
        gi, h0 = gi.contiguous(), h0.contiguous()
        hidden, rz, n, gh = _forward(gi, w_hh, b_hh, h0, save=True)
        ctx.fused = fused
        ctx.save_for_backward(w_hh, h0, hidden, rz, n, gh)
        return hidden

    @staticmethod
    @once_differentiable
    def backward(ctx, d_hidden):
        w_hh, h0, hidden, rz, n, gh = ctx.saved_tensors
        k, t_len, rows, hd = hidden.shape
        dgi = gh.new_empty(k, t_len, rows, 3 * hd)
        dgh = gh.new_empty(k, rows, 3 * hd)
        d_w = torch.zeros_like(w_hh)
        d_b = h0.new_zeros(k, 1, 3 * hd)
        carry = h0.new_zeros(h0.shape)
        dh_z = h0.new_empty(h0.shape)
        w_t = w_hh.transpose(1, 2).contiguous()
        grads = _grads_numba if ctx.fused else _grads_torch
        tensors = (d_hidden.contiguous(), carry, rz, n, gh, hidden, h0, dgi, dgh, dh_z, d_b)
        arrays = tuple(v.numpy() for v in tensors) if ctx.fused else tensors
        for t in range(t_len - 1, -1, -1):
            grads(t, *arrays)
            h_prev = h0 if t == 0 else hidden[:, t - 1]
            d_w.baddbmm_(h_prev.transpose(1, 2), dgh)  # dW_hh = Σ_t h_{t−1}ᵀ·dgh_t
            torch.baddbmm(dh_z, dgh, w_t, out=carry)
        return dgi, d_w, d_b, carry, None


def gru_sequence(
    gi: torch.Tensor,
    w_hh: torch.Tensor,
    b_hh: torch.Tensor,
    h0: torch.Tensor,
    fused: bool | None = None,
) -> torch.Tensor:
    """Hidden states of every step; `fused` (default: on CPU) picks the numba backward kernel.

    Nothing is saved for a backward when no input needs a gradient (the target network).
    """
    fused = gi.device.type == "cpu" if fused is None else fused
    if torch.is_grad_enabled() and any(v.requires_grad for v in (gi, w_hh, b_hh, h0)):
        return GRUSequence.apply(gi, w_hh, b_hh, h0, fused)
    return _forward(gi, w_hh, b_hh, h0, save=False)[0]
