"""Numerics 2 of the Q trainers computes what the plain PyMARL step loop computes.

The reference learner runs the same mixers and losses, but its agent is torch's GRU cell
equations unrolled step by step over every row (ended episodes included, as PyMARL's padded
batches are) and every layer is a plain batched matmul. Both learners start from the same
weights and train on the same batches; losses and Q-values must agree to 1e-5, gradients and
each RMSprop step's update to 1e-3 of their norm (float32 rounding of long sums, see below).
"""

import numpy as np
import pytest
import torch

from mtsearch.algos.marl import agent as agent_module
from mtsearch.algos.marl.agent import RNNAgent
from mtsearch.algos.marl.recurrence import LiveGRU, gru_episodes, live_rows
from mtsearch.bench.floor import ALGOS, filled_buffer
from mtsearch.bench.floor import _learner as bench_learner


def reference_sequence(self, p, x, live, head_w=None, target=None):
    """RNNAgent.sequence as a step loop over all rows (`live` ignored)."""

    def run(params, head):
        a = torch.relu(torch.baddbmm(params["fc1.b"], x.flatten(1, 2), params["fc1.w"]))
        a = a.reshape(*x.shape[:-1], -1)
        hd = self.hidden_dim
        h, hs = a.new_zeros(a.shape[0], a.shape[2], hd), []
        for t in range(a.shape[1]):
            gi = torch.baddbmm(params["rnn_in.b"], a[:, t], params["rnn_in.w"])
            gh = torch.baddbmm(params["rnn_h.b"], h, params["rnn_h.w"])
            r = torch.sigmoid(gi[..., :hd] + gh[..., :hd])
            z = torch.sigmoid(gi[..., hd : 2 * hd] + gh[..., hd : 2 * hd])
            n = torch.tanh(gi[..., 2 * hd :] + r * gh[..., 2 * hd :])
            h = (1 - z) * n + z * h
            hs.append(h)
        hidden = torch.stack(hs, 1)
        return self._seq_out(params, hidden, head), hidden

    online = run(p, head_w)
    if target is None:
        return online, None
    with torch.no_grad():
        return online, run(*target)


def _batches(k: int, rounds: int):
    """Batches of the stored runs' kind: most episodes hit the time limit, some end early."""
    rng = np.random.default_rng(7)
    lengths = np.where(rng.random((k, 32)) < 0.6, 400, rng.integers(40, 400, (k, 32)))
    buf = filled_buffer(lengths)
    rngs = [np.random.default_rng(100 + i) for i in range(k)]
    return [buf.sample(rngs, 32) for _ in range(rounds)]


@pytest.mark.parametrize("algo", list(ALGOS))
def test_first_train_steps_equal_the_step_loop_to_float32_rounding(algo, monkeypatch):
    batches = _batches(5, 3)
    fast = bench_learner(algo, "cpu")
    with monkeypatch.context() as m:
        m.setattr(RNNAgent, "sequence", reference_sequence)
        m.setattr(agent_module, "_NARROW", 0)  # every layer a plain matmul
        ref = bench_learner(algo, "cpu")
        ref_out = [ref.agent_out(batches[0])]
        ref_steps = []
        for i, b in enumerate(batches):
            loss = ref.train_step(b, i + 1)
            grads = {n: p.grad.clone() for n, p in ref.params.items()}
            ref_steps.append((loss, grads, {n: p.detach().clone() for n, p in ref.params.items()}))
    out = fast.agent_out(batches[0])
    mask = batches[0].mask[..., None]  # real steps
    for name in ("chosen", "target_next"):
        got, want = getattr(out, name) * mask, getattr(ref_out[0], name) * mask
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5, msg=name)
    before = {n: p.detach().clone() for n, p in fast.params.items()}
    for i, (b, (loss, grads, params)) in enumerate(zip(batches, ref_steps, strict=True)):
        np.testing.assert_allclose(fast.train_step(b, i + 1), loss, rtol=1e-5)
        for n, p in fast.params.items():
            # In norm: QMIX's |W(s)| may flip the sign of an entry that rounds across 0, a
            # weight gradient sums 10^5 rows that largely cancel (MAVEN's discriminator: 1.5e-4),
            # and RMSprop's first steps divide each gradient by its own size, so an entry near
            # 0 moves by about lr whatever its rounding.
            err = _off(p.grad, grads[n])
            assert err < 1e-3, f"step {i}: gradient of {n} off by {err:.2e} of its norm"
            err = _off(p.detach() - before[n], params[n] - before[n])
            assert err < 1e-3, f"step {i}: update of {n} off by {err:.2e} of its norm"
            before[n] = params[n]
            with torch.no_grad():
                p.copy_(params[n])  # both learners go on from the same weights


def _off(got: torch.Tensor, want: torch.Tensor) -> float:
    return ((got - want).norm() / want.norm().clamp(min=1e-12)).item()


def test_ended_rows_leave_the_recurrence_without_changing_real_rows():
    """The same batch with every episode padded to 400 real steps differs only after each
    episode's end: its real steps' Q-values match the trimmed run's."""
    lr = bench_learner("qmix", "cpu")
    (batch,) = _batches(5, 1)
    live = live_rows(batch.lengths, 3, batch.obs.shape[2])
    assert live[0] == 96 and live[-1] < 96 and np.all(np.diff(live) <= 0)
    full = type(batch)(**{**batch.__dict__, "lengths": np.full_like(batch.lengths, 400)})
    trimmed, padded = lr.agent_out(batch), lr.agent_out(full)
    mask = batch.mask[..., None]
    torch.testing.assert_close(trimmed.chosen * mask, padded.chosen * mask, rtol=1e-5, atol=1e-6)


def _gru_args(k, t, rows, hd, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    shapes = ((k, t, rows, hd), (k, hd, 3 * hd), (k, 1, 3 * hd), (k, hd, 3 * hd), (k, 1, 3 * hd))
    scale = (1.0,) + (hd**-0.5,) * 4
    return [
        (torch.randn(s, generator=g, dtype=dtype) * c).requires_grad_()
        for s, c in zip(shapes, scale, strict=True)
    ]


def test_live_gru_torch_path_passes_gradcheck_with_ended_rows(monkeypatch):
    """The torch ops (other devices) in float64, rows ending at different steps, chunks of 2."""
    from mtsearch.algos import gru

    monkeypatch.setattr(gru, "_CHUNK_ROWS", 12)
    args = _gru_args(2, 5, 6, 3, torch.float64)
    live = np.array([6, 6, 4, 4, 2])
    apply = lambda *a: LiveGRU.apply(*a, live, None, False)[0]  # noqa: E731
    assert torch.autograd.gradcheck(apply, args)


def test_live_gru_numba_kernels_equal_the_torch_path():
    args = _gru_args(3, 40, 12, 8, torch.float32, seed=2)
    target = [v.detach() * 1.5 for v in _gru_args(3, 40, 12, 8, torch.float32, seed=4)]
    live = np.repeat([12, 9, 6, 3], 10)
    d_out = torch.randn(3, 40, 12, 8, generator=torch.Generator().manual_seed(3))
    outs = {}
    for fused in (True, False):
        hidden, hidden_t = gru_episodes(args[0], args[1:], live, (target[0], target[1:]), fused)
        outs[fused] = (hidden, hidden_t, torch.autograd.grad(hidden, args, d_out))
    for got, want in zip(outs[True][:2], outs[False][:2], strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    for got, want in zip(outs[True][2], outs[False][2], strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
