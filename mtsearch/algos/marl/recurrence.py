"""The Q-learners' GRU over whole sampled episodes (numerics 2): one autograd op, with rows
whose episode has ended leaving the recurrence.

Episodes come sorted by length, longest first, so at step t the rows still playing are a
prefix of `live[t]` rows; the recurrence, forward and backward, runs on that prefix only.
Ended rows keep h = 0 and get no gradient, which is what the masked losses give them.

Per step the forward is one matmul h·W_hh (no bias, no copy) and one numba call for the gates
(vecmath's vectorizing sigmoid and tanh); the backward is one numba call for the gates and one
matmul for the carry into step t − 1. The input projection, dW_ih, dW_hh and da are one matmul
per chunk of steps, as in mtsearch.algos.gru, whose helpers this shares. On other devices the
same arithmetic runs as torch ops. The online sets and the target network's (no gradient) run
in one recurrence: 2K sets per matmul instead of two calls of K.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch.autograd.function import once_differentiable

from mtsearch.algos.gru import Weights, _Chunk, _chunks, _flat, chunk_grads
from mtsearch.algos.vecmath import sigmoid, tanh


def live_rows(lengths: np.ndarray, n_agents: int, slots: int) -> np.ndarray:
    """Rows still playing at each of `slots` steps, [slots], for episodes of lengths [K, B]
    (rows b·N … b·N + N − 1 are episode b's); an episode of length L fills slots 0..L (slot L
    bootstraps its last step). Unless every run's episodes come longest first, all rows."""
    if np.any(np.diff(lengths, axis=1) > 0):
        return np.full(slots, lengths.shape[1] * n_agents, dtype=np.int64)
    playing = (lengths[:, :, None] >= np.arange(slots)).sum(1)  # [K, slots]
    return (playing.max(0) * n_agents).astype(np.int64)


def _stacked(sets: list[Weights]) -> tuple[torch.Tensor, ...]:
    """W_ih; b_ih with b_hh's r|z part folded in (both add before the sigmoid); W_hh; b_hh's n
    part (it sits inside r·(…)); each for all sets stacked."""
    w_ih, b_ih, w_hh, b_hh = (torch.cat(v) for v in zip(*sets, strict=True))
    hd = w_hh.shape[1]
    b_in = torch.cat([b_ih[..., : 2 * hd] + b_hh[..., : 2 * hd], b_ih[..., 2 * hd :]], -1)
    return w_ih, b_in, w_hh.contiguous(), b_hh[..., 2 * hd :].contiguous()


@njit(cache=True, error_model="numpy")
def _cell_numba(t, c, s, rows, gi, gh, b_hn, hidden, rz, n, ghn):
    """Gates of step t (row c of chunk gi) for the first `rows` rows; gh = h_{t−1}·W_hh [S, rows,
    3H] (flat-viewed); saved r|z, n and h·W_hn + b_hn go to slot s.

    One short loop per gate: a loop over every gate at once touches too many arrays for LLVM
    to vectorize it, and row views cost a reference count each.
    """
    k_sets, hd = hidden.shape[0], hidden.shape[-1]
    tp, keep = max(t - 1, 0), np.float32(t > 0)  # h_{−1} = 0
    for k in range(k_sets):
        for i in range(rows):
            for j in range(2 * hd):
                rz[s, k, i, j] = sigmoid(gi[k, c, i, j] + gh[k, i, j])
            for j in range(hd):
                ghn[s, k, i, j] = gh[k, i, 2 * hd + j] + b_hn[k, 0, j]
            for j in range(hd):
                n[s, k, i, j] = tanh(gi[k, c, i, 2 * hd + j] + rz[s, k, i, j] * ghn[s, k, i, j])
            for j in range(hd):
                nn = n[s, k, i, j]
                hidden[k, t, i, j] = nn + rz[s, k, i, hd + j] * (keep * hidden[k, tp, i, j] - nn)


def _cell_torch(t, c, s, rows, gi, gh, b_hn, hidden, rz, n, ghn):
    hd = hidden.shape[-1]
    gi_t = gi[:, c, :rows]
    h_prev = hidden[:, t - 1, :rows] if t > 0 else torch.zeros_like(hidden[:, t, :rows])
    rz[s, :, :rows] = torch.sigmoid(gi_t[..., : 2 * hd] + gh[..., : 2 * hd])
    ghn[s, :, :rows] = gh[..., 2 * hd :] + b_hn
    r, z = rz[s, :, :rows, :hd], rz[s, :, :rows, hd:]
    n[s, :, :rows] = torch.tanh(gi_t[..., 2 * hd :] + r * ghn[s, :, :rows])
    hidden[:, t, :rows] = torch.lerp(n[s, :, :rows], h_prev, z)


def _forward(
    inputs: list[torch.Tensor], sets: list[Weights], live: np.ndarray, save: bool, fused: bool
):
    """hidden [S, T, R, H] of the S stacked sets (0 on ended rows); with `save` also r|z, n and
    h·W_hn + b_hn of every step, step-major. `fused`: the numba gate kernel (CPU, float32)."""
    w_ih, b_in, w_hh, b_hn = _stacked(sets)
    k, hd = w_ih.shape[0], w_hh.shape[1]
    _, t_len, rows, _ = inputs[0].shape
    hidden = inputs[0].new_zeros(k, t_len, rows, hd)
    slots = t_len if save else 1
    rz = hidden.new_empty(slots, k, rows, 2 * hd)
    n = hidden.new_empty(slots, k, rows, hd)
    ghn = hidden.new_empty(slots, k, rows, hd)
    gh_flat = hidden.new_zeros(k * rows * 3 * hd)
    chunk = _Chunk(hidden, k, rows, 3 * hd)
    arrays = tuple(v.numpy() for v in (b_hn, hidden, rz, n, ghn)) if fused else None
    for t0, t1 in _chunks(t_len, rows):
        gi, start = chunk(t1 - t0), 0
        for a in inputs:  # each input's sets project into their own contiguous slice
            stop = start + a.shape[0]
            torch.baddbmm(
                b_in[start:stop], _flat(a[:, t0:t1]), w_ih[start:stop], out=_flat(gi[start:stop])
            )
            start = stop
        gi_np = gi.numpy() if fused else gi
        for t in range(t0, t1):
            r = int(live[t])
            gh = gh_flat[: k * r * 3 * hd].view(k, r, 3 * hd)
            if t > 0:
                torch.bmm(hidden[:, t - 1, :r], w_hh, out=gh)
            if fused:
                _cell_numba(t, t - t0, t if save else 0, r, gi_np, gh.numpy(), *arrays)
            else:
                _cell_torch(t, t - t0, t if save else 0, r, gi, gh, b_hn, hidden, rz, n, ghn)
    return hidden, rz, n, ghn


@njit(cache=True, error_model="numpy")
def _grads_numba(t, c, rows, rows_next, d_hidden, carry, dh_z, rz, n, ghn, hidden, dgi, dgh):
    """BPTT step t (row c of the chunks dgi, dgh) of the first K sets on the first `rows` rows.

    From step t + 1 arrive carry = dgh_{t+1}·W_hhᵀ (flat [K, rows_next, H]) and dh_z = dh·z
    (rows ≥ rows_next ended at t: both 0). With a_x the pre-activation of gate x:
    da_n = dh·(1 − z)(1 − n²), da_z = dh·(h_prev − n)·z(1 − z), da_r = da_n·(h·W_hn + b_hn)·
    r(1 − r); dgi = (da_r, da_z, da_n), dgh = (da_r, da_z, da_n·r); ended rows get 0.
    """
    k_runs, _, r_all, hd = d_hidden.shape
    zero = np.float32(0.0)
    for k in range(k_runs):
        for i in range(rows):
            dh_in, g = d_hidden[k, t, i], ghn[t, k, i]
            r_row, z_row, n_row = rz[t, k, i, :hd], rz[t, k, i, hd:], n[t, k, i]
            h_row = hidden[k, max(t - 1, 0), i]
            gi_row, gh_row, dz_row = dgi[k, c, i], dgh[k, c, i], dh_z[k, i]
            keep = i < rows_next
            up = carry[k * rows_next + i] if keep else dh_in
            for j in range(hd):
                dh = dh_in[j] + (up[j] + dz_row[j] if keep else zero)
                r, z, nn = r_row[j], z_row[j], n_row[j]
                h_prev = h_row[j] if t > 0 else zero
                dan = dh * (1 - z) * (1 - nn * nn)
                daz = dh * (h_prev - nn) * z * (1 - z)
                dar = dan * g[j] * r * (1 - r)
                gi_row[j], gi_row[hd + j], gi_row[2 * hd + j] = dar, daz, dan
                gh_row[j], gh_row[hd + j], gh_row[2 * hd + j] = dar, daz, dan * r
                dz_row[j] = dh * z
        for i in range(rows, r_all):
            dgi[k, c, i, :] = zero
            dgh[k, c, i, :] = zero


def _grads_torch(t, c, rows, rows_next, d_hidden, carry, dh_z, rz, n, ghn, hidden, dgi, dgh):
    k, hd = d_hidden.shape[0], d_hidden.shape[-1]
    r, z, nn = rz[t, :k, :rows, :hd], rz[t, :k, :rows, hd:], n[t, :k, :rows]
    h_prev = torch.zeros_like(nn) if t == 0 else hidden[:k, t - 1, :rows]
    dh = d_hidden[:, t, :rows].clone()
    dh[:, :rows_next] += carry.view(k, rows_next, hd) + dh_z[:, :rows_next]
    dan = dh * (1 - z) * (1 - nn * nn)
    dar = dan * ghn[t, :k, :rows] * r * (1 - r)
    daz = dh * (h_prev - nn) * z * (1 - z)
    dgi[:, c] = 0
    dgh[:, c] = 0
    dgi[:, c, :rows] = torch.cat([dar, daz, dan], dim=-1)
    dgh[:, c, :rows] = torch.cat([dar, daz, dan * r], dim=-1)
    dh_z[:, :rows] = dh * z


class LiveGRU(torch.autograd.Function):
    """a [K, T, R, H_in], W_ih [K, H_in, 3H], b_ih [K, 1, 3H], W_hh [K, H, 3H], b_hh [K, 1, 3H],
    h_0 = 0, live [T] → hidden states [K, T, R, H]; with `target` (a second, gradient-free
    group: its input and four weights) also theirs. `fused`: the numba kernels."""

    @staticmethod
    def forward(ctx, a, w_ih, b_ih, w_hh, b_hh, live, target, fused):
        a = a.contiguous()
        sets, inputs = [(w_ih, b_ih, w_hh, b_hh)], [a]
        if target is not None:
            sets.append(target[1:])
            inputs.append(target[0].contiguous())
        hidden, rz, n, ghn = _forward(inputs, sets, live, save=True, fused=fused)
        k = a.shape[0]
        ctx.live, ctx.fused = live, fused
        ctx.save_for_backward(a, w_ih, w_hh, hidden, rz, n, ghn)
        if target is None:
            return hidden, None
        hidden_target = hidden[k:]
        ctx.mark_non_differentiable(hidden_target)
        return hidden[:k], hidden_target

    @staticmethod
    @once_differentiable
    def backward(ctx, d_hidden, _):
        a, w_ih, w_hh, hidden, rz, n, ghn = ctx.saved_tensors
        live = ctx.live
        k, t_len, rows, hd = d_hidden.shape
        chunk, chunk_h = _Chunk(a, k, rows, 3 * hd), _Chunk(a, k, rows, 3 * hd)
        da = torch.empty_like(a)
        d_wih, d_whh = torch.zeros_like(w_ih), torch.zeros_like(w_hh)
        d_bi, d_bh = a.new_zeros(k, 1, 3 * hd), a.new_zeros(k, 1, 3 * hd)
        carry_flat, dh_z = a.new_zeros(k * rows * hd), a.new_zeros(k, rows, hd)
        w_hh_t, w_ih_t = w_hh.transpose(1, 2).contiguous(), w_ih.transpose(1, 2).contiguous()
        d_hidden = d_hidden.contiguous()
        saved = (dh_z, rz, n, ghn, hidden)  # the kernel's arguments after the carry
        rows_next = 0
        for t0, t1 in reversed(_chunks(t_len, rows)):
            dgi, dgh = chunk(t1 - t0), chunk_h(t1 - t0)
            views = tuple(v.numpy() for v in (d_hidden, *saved, dgi, dgh)) if ctx.fused else None
            for t in range(t1 - 1, t0 - 1, -1):
                r = int(live[t])
                carry = carry_flat[: k * rows_next * hd]
                if ctx.fused:
                    up = carry.numpy().reshape(-1, hd)
                    _grads_numba(t, t - t0, r, rows_next, views[0], up, *views[1:])
                else:
                    args = (d_hidden, carry, dh_z, rz, n, ghn, hidden, dgi, dgh)
                    _grads_torch(t, t - t0, r, rows_next, *args)
                if t > 0:
                    out = carry_flat[: k * r * hd].view(k, r, hd)
                    torch.bmm(dgh[:, t - t0, :r], w_hh_t, out=out)
                rows_next = r
            chunk_grads(t0, t1, a, hidden, dgi, dgh, w_ih_t, (da, d_wih, d_bi, d_whh, d_bh))
        return da, d_wih, d_bi, d_whh, d_bh, None, None, None


def gru_episodes(
    a: torch.Tensor,
    weights: Weights,
    live: np.ndarray,
    target: tuple[torch.Tensor, Weights] | None = None,
    fused: bool | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Hidden states of every step for `a` with weights (W_ih, b_ih, W_hh, b_hh) on the rows
    `live` keeps, and with `target` = (a_target, weights_target) those of the target sets
    (never differentiated). `fused` (default: on CPU) picks the numba kernels. Nothing is
    saved for a backward when no input needs a gradient."""
    fused = a.device.type == "cpu" if fused is None else fused
    target_in = None if target is None else (target[0].detach(), *(w.detach() for w in target[1]))
    if torch.is_grad_enabled() and any(v.requires_grad for v in (a, *weights)):
        return LiveGRU.apply(a, *weights, live, target_in, fused)
    inputs, sets = [a], [weights]
    if target_in is not None:
        inputs.append(target_in[0])
        sets.append(target_in[1:])
    with torch.no_grad():
        hidden = _forward(inputs, sets, live, save=False, fused=fused)[0]
    k = a.shape[0]
    return (hidden, None) if target is None else (hidden[:k], hidden[k:])
