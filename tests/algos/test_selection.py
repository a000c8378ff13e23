"""Action selection (Algorithm 2, Eq. 21): exact rules and a Monte-Carlo check of Eq. 21."""

import numpy as np
import pytest

from mtsearch import rng
from mtsearch.algos.selection import (
    GREEDY,
    PREFERENCE,
    SAMPLE,
    SELECTION_STREAM,
    Selector,
    select_actions,
)


def _run(h, eps, omega2, mode, steps=1, seed=3, alpha=None, beta=None):
    b, n, a = h.shape
    alpha = np.ones((b, n, a)) if alpha is None else alpha
    beta = np.ones((b, n, a)) if beta is None else beta
    states = rng.new_streams([seed + i for i in range(b)], [SELECTION_STREAM] * b)
    out = np.zeros((b, n), dtype=np.int64)
    chosen = []
    for _ in range(steps):
        select_actions(
            h,
            np.full(b, eps),
            np.full(b, omega2),
            np.full(b, mode, dtype=np.int64),
            alpha,
            beta,
            np.ones(b, dtype=np.bool_),
            states,
            out,
            np.zeros((b, n, a)),
        )
        chosen.append(out.copy())
    return np.array(chosen), alpha, beta


def _random_h(b, n, seed=0):
    g = np.random.default_rng(seed)
    h = g.random((b, n, 3)) + 1e-3
    return h / h.sum(axis=-1, keepdims=True)


def test_eps_zero_gives_argmax_of_p():
    h = _random_h(64, 3)
    chosen, _, _ = _run(h, eps=0.0, omega2=0.3, mode=PREFERENCE, steps=5)
    assert (chosen == h.argmax(-1)).all()


def test_omega2_one_gives_argmax_of_p():
    h = _random_h(64, 3)
    chosen, _, _ = _run(h, eps=0.4, omega2=1.0, mode=PREFERENCE, steps=5)
    p = 0.6 * h + 0.4 / 3
    assert (chosen == p.argmax(-1)).all()


def test_omega2_zero_gives_argmax_of_lambda():
    # Replay the same stream outside the kernel: per agent, per action λ then η.
    h = _random_h(4, 2)
    chosen, _, _ = _run(h, eps=0.3, omega2=0.0, mode=PREFERENCE, seed=11)
    for b in range(4):
        state = rng.new_streams([11 + b], [SELECTION_STREAM])[0]
        for i in range(2):
            lam = []
            for _ in range(3):
                lam.append(rng.beta(state, 1.0, 1.0))
                rng.uniform(state)
            assert chosen[0, b, i] == int(np.argmax(lam))


def test_alpha_beta_update_rule():
    h = _random_h(3, 2)
    alpha0 = np.full((3, 2, 3), 2.0)
    beta0 = np.full((3, 2, 3), 5.0)
    _, alpha, beta = _run(h, 0.2, 0.9, PREFERENCE, seed=5, alpha=alpha0.copy(), beta=beta0.copy())
    for b in range(3):
        state = rng.new_streams([5 + b], [SELECTION_STREAM])[0]
        for i in range(2):
            for a in range(3):
                lam = rng.beta(state, 2.0, 5.0)
                eta = rng.uniform(state)
                assert alpha[b, i, a] == 2.0 + (eta < lam)
                assert beta[b, i, a] == 5.0 + (eta >= lam)
    # Each step adds exactly one to α or β of every action.
    assert ((alpha - alpha0) + (beta - beta0) == 1.0).all()


@pytest.mark.parametrize("omega2", [0.5, 0.9, 0.97])
def test_frequencies_match_monte_carlo_of_eq21(omega2):
    """One agent, fixed h, α = β = 1 reset every step: frequencies vs numpy's Generator."""
    h = np.array([0.5, 0.3, 0.2])
    eps = 0.2
    n_rep = 40000
    hb = np.broadcast_to(h, (n_rep, 1, 3)).copy()
    chosen, _, _ = _run(hb, eps, omega2, PREFERENCE, seed=100)
    freq = np.bincount(chosen.ravel(), minlength=3) / n_rep
    g = np.random.default_rng(0)
    p = (1 - eps) * h + eps / 3
    lam = g.beta(1.0, 1.0, size=(400000, 3))
    expected = np.bincount((omega2 * p + (1 - omega2) * lam).argmax(1), minlength=3) / 400000
    assert np.abs(freq - expected).max() < 0.012, (freq, expected)


def test_sample_frequencies_match_p():
    h = np.array([0.6, 0.1, 0.3])
    hb = np.broadcast_to(h, (50000, 1, 3)).copy()
    chosen, _, _ = _run(hb, 0.3, 0.9, SAMPLE, seed=7)
    freq = np.bincount(chosen.ravel(), minlength=3) / 50000
    np.testing.assert_allclose(freq, 0.7 * h + 0.1, atol=0.01)


def test_greedy_ignores_randomness():
    h = _random_h(20, 3)
    chosen, _, _ = _run(h, 0.5, 0.0, GREEDY, steps=3)
    assert (chosen == h.argmax(-1)).all()


def test_inactive_rows_draw_nothing():
    """A finished env must not advance its stream, or a population would change a run."""
    h = _random_h(2, 3)
    sel = Selector([1, 2], ["preference", "preference"], [0.9, 0.9], 3, 3)
    before = sel.states.copy()
    sel(h, np.array([0.5, 0.5]), np.array([True, False]))
    assert (sel.states[1] == before[1]).all()
    assert not (sel.states[0] == before[0]).all()


def test_row_result_independent_of_batch():
    h = _random_h(3, 3, seed=4)
    alone = Selector([9], ["preference"], [0.8], 3, 3)
    together = Selector([7, 9, 8], ["sample", "preference", "greedy"], [0.5, 0.8, 0.9], 3, 3)
    for _ in range(20):
        a1 = alone(h[1:2], np.array([0.3]), np.array([True])).copy()
        a3 = together(h, np.array([0.1, 0.3, 0.2]), np.ones(3, dtype=bool)).copy()
        assert (a1[0] == a3[1]).all()


def test_bad_selection_name_raises():
    with pytest.raises(ValueError, match="selection"):
        Selector([0], ["softmax"], [0.9], 3, 3)


def test_preference_frequencies_limits():
    from mtsearch.algos.selection import preference_frequencies

    h = [0.2, 0.5, 0.3]
    f = preference_frequencies(h, [0.0, 1.0], [0.0, 0.4], n_samples=3000)
    np.testing.assert_array_equal(f[0, 0], [0, 1, 0])  # ε = 0: argmax p whatever ω₂
    np.testing.assert_array_equal(f[1, 1], [0, 1, 0])  # ω₂ = 1: argmax p
    np.testing.assert_allclose(f[1, 0], [1 / 3] * 3, atol=0.03)  # ω₂ = 0: argmax of iid λ


def test_beta_trace_counts():
    from mtsearch.algos.selection import beta_trace

    tr = beta_trace([0.3, 0.3, 0.4], steps=50, eps=0.5, omega2=0.5, seed=2)
    expected = np.repeat(2.0 + np.arange(51)[:, None], 3, axis=1)
    np.testing.assert_array_equal(tr["alpha"] + tr["beta"], expected)
    assert tr["actions"].shape == (50,) and set(tr["actions"].tolist()) <= {0, 1, 2}


def test_bad_omega2_raises():
    with pytest.raises(ValueError, match=r"omega2\[0\] = 1.5"):
        Selector([0], ["preference"], [1.5], 3, 3)
