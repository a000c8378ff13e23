"""Acting: the agent forward and ε-greedy choice of K runs × E envs × N agents for one step,
as one numba call on numpy arrays (no torch dispatch per step).

The network is RNNAgent.step's: fc1 on obs ⊕ one-hot id ⊕ one-hot last action → ReLU →
GRUCell (torch's gate order r, z, n) → output layer. The output layer is given per row as
W [K, R, A, H] and b [K, A]: fc2's weights repeated over the rows, or MAVEN's per-episode
hypernetwork head W(z, id) with b = 0. Weights are float32 CPU arrays (`acting_weights`).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from mtsearch.algos.marl.agent import Params, RNNAgent
from mtsearch.algos.vecmath import sigmoid, tanh

F32 = np.float32


def _cpu(t: torch.Tensor) -> np.ndarray:
    """A float32 C-contiguous numpy array of t: a view of a CPU tensor, else a copy."""
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=F32)


def acting_weights(
    agent: RNNAgent, p: Params, rows: int, head_w: torch.Tensor | None = None
) -> tuple[np.ndarray, ...]:
    """The arrays `act_step` reads, for R = rows agent rows per run; head_w [K, R, A, H] is
    MAVEN's head (`RNNAgent.head_weights`). Parameters off the CPU are copied here, once per
    episode: the step's forward is too small to pay for a device round trip."""
    w_out = head_w
    if w_out is None:
        w = p["fc2.w"].detach().transpose(1, 2)  # [K, A, H]: each Q-value is one dot product
        w_out = w[:, None].expand(w.shape[0], rows, *w.shape[1:])
        b_out = _cpu(p["fc2.b"][:, 0])
    else:
        b_out = np.zeros((w_out.shape[0], agent.n_actions), F32)
    names = ("fc1.w", "fc1.b", "rnn_in.w", "rnn_in.b", "rnn_h.w", "rnn_h.b")
    return (*(_cpu(p[n]) for n in names), _cpu(w_out), b_out)


@njit(cache=True, fastmath=True)
def _affine(out, bias, x, w, k):
    """out [R, O] = bias[k, 0] + x [R, I] @ w[k] for the few rows of one run.

    Four rows of w at a time, each used for every row of x while in L1; out is read and
    written once per four. Direct 3-D indexing (no row views) keeps the inner loop SIMD.
    """
    rows, n_in = x.shape
    n_out = out.shape[1]
    for r in range(rows):
        for j in range(n_out):
            out[r, j] = bias[k, 0, j]
    i = 0
    while i + 4 <= n_in:
        for r in range(rows):
            a0, a1, a2, a3 = x[r, i], x[r, i + 1], x[r, i + 2], x[r, i + 3]
            for j in range(n_out):
                out[r, j] += (a0 * w[k, i, j] + a1 * w[k, i + 1, j]) + (
                    a2 * w[k, i + 2, j] + a3 * w[k, i + 3, j]
                )
        i += 4
    while i < n_in:
        for r in range(rows):
            a0 = x[r, i]
            for j in range(n_out):
                out[r, j] += a0 * w[k, i, j]
        i += 1


@njit(cache=True, fastmath=True)
def _fc1(z, obs, last, w, b, k):
    """z [R, H] = relu(fc1(obs ⊕ one-hot id ⊕ one-hot last action)) of run k; the one-hots'
    products are the id's and the last action's rows of w (no last action: −1)."""
    _, n_env, n_ag, d = obs.shape
    n_out = z.shape[1]
    for e in range(n_env):
        for i in range(n_ag):
            r = e * n_ag + i
            a = last[k, e, i]
            for j in range(n_out):
                z[r, j] = b[k, 0, j] + w[k, d + i, j]
            if a >= 0:
                for j in range(n_out):
                    z[r, j] += w[k, d + n_ag + a, j]
            for c in range(d):
                x = F32(obs[k, e, i, c])
                for j in range(n_out):
                    z[r, j] += x * w[k, c, j]
            for j in range(n_out):
                z[r, j] = max(z[r, j], F32(0.0))


@njit(cache=True, fastmath=True)
def _q_values(q, h, w_out, b_out, k):
    """q[k] [R, A] = b_out[k] + per-row W [A, H] · h[k] [R, H]."""
    rows, n_act = q.shape[1], q.shape[2]
    hd = h.shape[2]
    for r in range(rows):
        for a in range(n_act):
            acc = F32(0.0)
            for j in range(hd):
                acc += w_out[k, r, a, j] * h[k, r, j]
            q[k, r, a] = acc + b_out[k, a]


@njit(cache=True, error_model="numpy")
def _gru(h, h_prev, gi, gh, k):
    """h[k] = GRUCell(h_prev) from gi = x·W_ih + b_ih and gh = h_prev·W_hh + b_hh.

    Not fastmath: vecmath's exp reduction needs its rounding as written.
    """
    rows, hd = h_prev.shape
    for r in range(rows):
        for j in range(hd):
            rg = sigmoid(gi[r, j] + gh[r, j])
            zg = sigmoid(gi[r, hd + j] + gh[r, hd + j])
            n = tanh(gi[r, 2 * hd + j] + rg * gh[r, 2 * hd + j])
            h[k, r, j] = n + zg * (h_prev[r, j] - n)


@njit(cache=True)
def act_step(
    obs,
    last,
    h,
    w_fc1,
    b_fc1,
    w_ih,
    b_ih,
    w_hh,
    b_hh,
    w_out,
    b_out,
    epsilon,
    explore_u,
    explore_a,
    q,
    actions,
):
    """One step of every run: obs [K, E, N, D] and last actions [K, E, N] (−1: none) in,
    h [K, E·N, H] updated in place, Q-values into q [K, E·N, A], actions into [K, E, N].

    Agent (k, e, i) takes explore_a[k, e, i] where explore_u[k, e, i] < epsilon[k], else
    its first greedy action (numpy's argmax). Rows are r = e·N + i.
    """
    k_runs, n_env, n_ag, _ = obs.shape
    hd = h.shape[2]
    n_act = q.shape[2]
    rows = n_env * n_ag
    z = np.empty((rows, hd), F32)
    h_prev = np.empty((rows, hd), F32)
    gi = np.empty((rows, 3 * hd), F32)
    gh = np.empty((rows, 3 * hd), F32)
    for k in range(k_runs):
        _fc1(z, obs, last, w_fc1, b_fc1, k)
        for r in range(rows):
            for j in range(hd):
                h_prev[r, j] = h[k, r, j]
        _affine(gi, b_ih, z, w_ih, k)
        _affine(gh, b_hh, h_prev, w_hh, k)
        _gru(h, h_prev, gi, gh, k)
        _q_values(q, h, w_out, b_out, k)
        for e in range(n_env):
            for i in range(n_ag):
                r = e * n_ag + i
                best = 0
                for a in range(1, n_act):
                    if q[k, r, a] > q[k, r, best]:
                        best = a
                if explore_u[k, e, i] < epsilon[k]:
                    best = explore_a[k, e, i]
                actions[k, e, i] = best


def exploration(
    rngs, epsilon: np.ndarray, shape: tuple[int, ...], n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """One episode's exploration draws [K, *shape] (shape = (T_max, E, N)): for each run k with
    epsilon[k] > 0, rngs[k].random(shape) then rngs[k].integers(0, n_actions, shape); a run
    with ε = 0 draws nothing (uniforms 1, never below its ε)."""
    k = len(rngs)
    u = np.ones((k, *shape))
    a = np.zeros((k, *shape), np.int64)
    for i, g in enumerate(rngs):
        if epsilon[i] > 0:
            u[i] = g.random(shape)
            a[i] = g.integers(0, n_actions, size=shape)
    return u, a
