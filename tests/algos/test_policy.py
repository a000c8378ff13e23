"""The stacked policy against torch's own Linear/GRUCell layers."""

import numpy as np
import torch

from mtsearch.algos.policy import (
    PolicyStack,
    RecurrentPolicy,
    build_inputs,
    input_dim,
    new_records,
)


def _reference(stack, k):
    net = RecurrentPolicy(stack.in_dim, stack.hidden, stack.n_actions)
    net.load_state_dict({n: torch.from_numpy(v) for n, v in stack.run_weights(k).items()})
    return net


def test_step_matches_torch_layers():
    stack = PolicyStack.init([1, 2, 3], in_dim=7, hidden=16, n_actions=3)
    g = torch.Generator().manual_seed(0)
    xs = torch.randn(5, 3, 4, 7, generator=g)
    h = stack.initial_hidden(4)
    refs = [_reference(stack, k) for k in range(3)]
    hr = [torch.zeros(4, 16) for _ in range(3)]
    with torch.no_grad():
        for t in range(5):
            logits, h = stack.step(xs[t], h)
            for k in range(3):
                lr, hr[k] = refs[k](xs[t, k], hr[k])
                torch.testing.assert_close(logits[k], lr, rtol=1e-5, atol=1e-6)
                torch.testing.assert_close(h[k], hr[k], rtol=1e-5, atol=1e-6)


def test_sequence_matches_step_loop_and_gradients_flow():
    stack = PolicyStack.init([4, 5], in_dim=6, hidden=8, n_actions=3)
    xs = torch.randn(2, 7, 3, 6, generator=torch.Generator().manual_seed(1))
    h = stack.initial_hidden(3)
    with torch.no_grad():
        steps = []
        for t in range(7):
            lg, h = stack.step(xs[:, t], h)
            steps.append(lg)
    seq = stack.sequence(xs)
    torch.testing.assert_close(seq.detach(), torch.stack(steps, 1), rtol=1e-5, atol=1e-6)
    seq[1].sum().backward()
    # Run 1's loss must not reach run 0's parameters.
    for p in stack.params.values():
        assert p.grad[0].abs().max() == 0 and p.grad[1].abs().max() > 0


def test_init_depends_on_seed_only():
    a = PolicyStack.init([7, 8], 5, 8, 3)
    b = PolicyStack.init([8], 5, 8, 3)
    for name, w in b.run_weights(0).items():
        np.testing.assert_array_equal(a.run_weights(1)[name], w)
        assert not np.array_equal(a.run_weights(0)[name], w)
    c = PolicyStack.from_weights([a.run_weights(1)])
    for name, w in c.run_weights(0).items():
        np.testing.assert_array_equal(w, b.run_weights(0)[name])


def test_init_bounds_are_torch_defaults():
    w = PolicyStack.init([0], 10, 64, 3).run_weights(0)
    assert np.abs(w["fc.weight"]).max() <= 1 / np.sqrt(10)
    assert np.abs(w["gru.weight_hh"]).max() <= 1 / 8
    assert np.abs(w["gru.weight_hh"]).max() > 0.9 / 8


def test_build_inputs_one_hots():
    obs = np.arange(2 * 3 * 4, dtype=np.float64).reshape(2, 3, 4)
    last = np.array([[-1, 0, 2], [1, 1, -1]])
    x = build_inputs(obs, last, 3)
    assert x.shape == (2, 3, input_dim(4, 3, 3))
    np.testing.assert_array_equal(x[:, :, :4], obs)
    np.testing.assert_array_equal(x[0, :, 4:7], np.eye(3))
    np.testing.assert_array_equal(x[1, :, 7:], [[0, 1, 0], [0, 1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(x[0, :, 7:], [[0, 0, 0], [1, 0, 0], [0, 0, 1]])


def _grads(stack):
    out = {n: p.grad.clone() for n, p in stack.params.items()}
    for p in stack.params.values():
        p.grad = None
    return out


def test_hand_bptt_matches_autograd():
    """rollout_probs + accumulate_grads (hand BPTT) against autograd through `sequence`, with
    padded rows whose records hold stale values (as a population's ended runs do)."""
    stack = PolicyStack.init([3, 4, 5], in_dim=6, hidden=8, n_actions=3)
    k, t, r = 3, 9, 2
    g = torch.Generator().manual_seed(2)
    xs = torch.randn(k, t, r, 6, generator=g)
    lengths = torch.tensor([9, 5, 7])
    mask = (torch.arange(t)[None, :] < lengths[:, None]).float()
    xs = xs * mask[:, :, None, None]
    weights = torch.randn(k, t, r, 3, generator=g) * mask[:, :, None, None]

    def loss_fn(logits):
        return (torch.log_softmax(logits, -1) * weights).sum()

    ref_logits = stack.sequence(xs)
    loss_ref = loss_fn(ref_logits)
    ref_probs = torch.softmax(ref_logits.detach(), -1)
    loss_ref.backward()
    ref = _grads(stack)
    rec = {n: np.full_like(v, 0.5) for n, v in new_records(k, t, r, 8, 3).items()}
    probs = np.zeros((k, r, 3))
    for s in range(t):
        active = (lengths > s).numpy()
        stack.rollout_probs(xs[:, s].numpy(), active, rec, s, probs)
        np.testing.assert_allclose(probs[active], ref_probs[active, s], rtol=1e-5, atol=1e-6)
    loss = stack.accumulate_grads(xs.numpy(), rec, lengths.numpy(), loss_fn)
    got = _grads(stack)
    torch.testing.assert_close(loss, loss_ref.detach(), rtol=1e-5, atol=1e-5)
    for name in ref:
        torch.testing.assert_close(got[name], ref[name], rtol=1e-4, atol=1e-5, msg=name)


def test_fill_inputs_matches_build_inputs():
    from mtsearch.algos.policy import fill_inputs

    g = np.random.default_rng(3)
    obs = g.random((4, 3, 12))
    last = g.integers(-1, 3, size=(4, 3))
    active = np.array([True, False, True, True])
    out = np.full((4, 3, input_dim(12, 3, 3)), 7.0, dtype=np.float32)
    fill_inputs(obs, last, active, out)
    expected = build_inputs(obs, last, 3)
    expected[~active] = 0.0
    np.testing.assert_array_equal(out, expected)
