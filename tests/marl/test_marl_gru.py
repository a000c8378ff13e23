"""The fused GRU sequence op against autograd through the step-by-step cell it replaces."""

import pytest
import torch

from mtsearch.algos import gru
from mtsearch.algos.gru import GRUSequence, gru_cell, gru_sequence


def _inputs(k, t, rows, hd, dtype, seed=0):
    """a, W_ih, b_ih, W_hh, b_hh; weights at GRUCell's init scale (larger ones make 401 steps
    chaotic)."""
    g = torch.Generator().manual_seed(seed)
    shapes = ((k, t, rows, hd), (k, hd, 3 * hd), (k, 1, 3 * hd), (k, hd, 3 * hd), (k, 1, 3 * hd))
    scales = (1.0, hd**-0.5, hd**-0.5, hd**-0.5, hd**-0.5)
    return [
        (torch.randn(s, generator=g, dtype=dtype) * c).requires_grad_()
        for s, c in zip(shapes, scales, strict=True)
    ]


def _stepwise(a, w_ih, b_ih, w_hh, b_hh):
    gi = torch.baddbmm(b_ih, a.flatten(1, 2), w_ih).reshape(*a.shape[:-1], -1)
    h, hs = a.new_zeros(a.shape[0], a.shape[2], w_hh.shape[1]), []
    for gi_t in gi.unbind(1):
        h = gru_cell(gi_t, h, w_hh, b_hh)
        hs.append(h)
    return torch.stack(hs, dim=1)


@pytest.mark.parametrize("fused", [True, False])
def test_backward_passes_gradcheck_in_float64(fused, monkeypatch):
    monkeypatch.setattr(gru, "_CHUNK_ROWS", 6)  # chunks of 2 steps and a last one of 1
    args = _inputs(2, 5, 3, 4, torch.float64)
    assert torch.autograd.gradcheck(lambda *a: GRUSequence.apply(*a, fused), args)


@pytest.mark.parametrize("fused", [True, False])
def test_matches_autograd_of_the_step_cell_on_a_realistic_shape(fused):
    args = _inputs(2, 401, 96, 64, torch.float32)
    d_out = torch.randn(2, 401, 96, 64, generator=torch.Generator().manual_seed(1))
    ref = _stepwise(*args)
    ref_grads = torch.autograd.grad(ref, args, d_out)
    out = gru_sequence(args[0], args[1:], fused=fused)
    grads = torch.autograd.grad(out, args, d_out)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    names = ("a", "w_ih", "b_ih", "w_hh", "b_hh")
    for name, g, r in zip(names, grads, ref_grads, strict=True):
        scale = r.abs().max().item()
        torch.testing.assert_close(g / scale, r / scale, rtol=0, atol=2e-5, msg=name)


def test_numba_and_torch_backward_agree_and_no_grad_forward_matches():
    args = _inputs(3, 40, 7, 8, torch.float32, seed=2)
    d_out = torch.randn(3, 40, 7, 8, generator=torch.Generator().manual_seed(3))
    fused = torch.autograd.grad(gru_sequence(args[0], args[1:], fused=True), args, d_out)
    plain = torch.autograd.grad(gru_sequence(args[0], args[1:], fused=False), args, d_out)
    for g, p in zip(fused, plain, strict=True):
        torch.testing.assert_close(g, p, rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        forward_only = gru_sequence(args[0], args[1:])
    torch.testing.assert_close(forward_only, _stepwise(*args).detach(), rtol=1e-5, atol=1e-6)
