"""PyMARL's learner statistics (QLearner.last_stats), and that computing them changes no number."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtsearch.algos.marl.config import MavenConfig, QConfig, QMixConfig, QTranConfig
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.marl.mixers import MavenMixer, NoMixer, QMixer, QTranBase, VDNMixer
from tests.marl.test_marl_units import A, D, N, S, _batch, _episodes

CASES = {
    "iql": (NoMixer, QConfig, 0),
    "vdn": (VDNMixer, QConfig, 0),
    "qmix": (QMixer, QMixConfig, 0),
    "qtran": (QTranBase, QTranConfig, 0),
    "maven": (MavenMixer, MavenConfig, 2),
}
STATS = ("grad_norm", "td_error_abs", "q_taken_mean", "target_mean")


def _learner(name: str, **kw) -> QLearner:
    mixer, cfg_cls, noise = CASES[name]
    cfg = cfg_cls(rnn_hidden_dim=8, grad_norm_clip=0.5, target_update_interval=2)
    return QLearner(mixer, cfg, N, A, D, S, [3, 4], [0.9, 0.8], noise_dim=noise, **kw)


def _step_batch(step: int):
    return _batch(_episodes(2, 3, [[2, 5, 6], [6, 1, 3]], [[1, 0, 1], [0, 1, 0]], seed=step))


@pytest.mark.parametrize("name", sorted(CASES))
def test_train_step_equals_the_step_without_statistics_bit_for_bit(name):
    # The step as it was, from the public pieces: losses() without a stats dict computes none.
    stepped, bare = _learner(name), _learner(name)
    for step in range(1, 4):
        batch = _step_batch(step)
        loss = stepped.train_step(batch, step)
        bare.optimiser.zero_grad(set_to_none=False)
        bare_loss = bare.losses(batch)
        bare_loss.sum().backward()
        bare._clip_per_run()
        bare.optimiser.step()
        if step - bare.last_target_update >= bare.cfg.target_update_interval:
            bare.update_targets()
            bare.last_target_update = step
        np.testing.assert_array_equal(loss, bare_loss.detach().numpy())
    for n, p in stepped.params.items():
        assert torch.equal(p, bare.params[n]), n


def _by_hand(name: str, lr: QLearner, batch) -> dict[str, np.ndarray]:
    """PyMARL q_learner.py's formulas on this batch, in float64, one run at a time."""
    out = lr.agent_out(batch)
    p, p_t = lr.params, lr.target
    r = batch.reward.double()
    gamma = lr.gamma.double()
    alive = 1 - batch.terminated.double()
    mask = batch.mask.double()
    with torch.no_grad():
        if name == "iql":
            taken = out.chosen.double()
            y = r[..., None] + gamma[..., None] * alive[..., None] * out.target_next.double()
            mask = mask[..., None].expand_as(taken)
        elif name == "qtran":
            mx = lr.mixer
            s, s1 = batch.state[:, :, :-1], batch.state[:, :, 1:]
            taken = mx.joint(p, s, out.hidden[:, :, :-1], batch.actions).double()
            nxt = mx.joint(p_t, s1, out.hidden_target[:, :, 1:], out.next_actions).double()
            y = r + gamma * alive * nxt
        else:
            mx = lr.mixer
            taken = mx.mix(p, out.chosen, batch.state[:, :, :-1], batch).double()
            nxt = mx.mix(p_t, out.target_next, batch.state[:, :, 1:], batch).double()
            y = r + gamma * alive * nxt
    lr.losses(batch).sum().backward()
    grad_sq = sum(v.grad.double().reshape(lr.k, -1).pow(2).sum(1) for v in p.values())
    expected = {s: np.zeros(lr.k) for s in STATS}
    for k in range(lr.k):
        elems = mask[k].sum().item()  # PyMARL's mask_elems: mask expanded like td_error
        err = (taken[k] - y[k]) * mask[k]
        expected["td_error_abs"][k] = err.abs().sum().item() / elems
        expected["q_taken_mean"][k] = (taken[k] * mask[k]).sum().item() / (elems * N)
        expected["target_mean"][k] = (y[k] * mask[k]).sum().item() / (elems * N)
        expected["grad_norm"][k] = grad_sq[k].sqrt().item()
    return expected


@pytest.mark.parametrize("name", sorted(CASES))
def test_statistics_follow_pymarl_definitions(name):
    batch = _step_batch(1)
    hand = _learner(name)
    # Targets that differ from the online network, so target_mean reads the target side.
    hand.params = {n: v.detach().add(0.05).requires_grad_() for n, v in hand.params.items()}
    lr = _learner(name)
    lr.params = {n: v.detach().add(0.05).requires_grad_() for n, v in lr.params.items()}
    lr.optimiser = torch.optim.RMSprop(list(lr.params.values()), lr=lr.cfg.lr)
    expected = _by_hand(name, hand, batch)
    lr.train_step(batch, 1)
    for s in STATS:
        assert lr.last_stats[s].dtype == np.float64 and lr.last_stats[s].shape == (2,)
        np.testing.assert_allclose(lr.last_stats[s], expected[s], rtol=2e-5, err_msg=s)
    assert expected["grad_norm"].min() > 0.5  # above the clip: the norm is the one before clipping


def test_statistics_ignore_padding_and_do_not_depend_on_run_blocks():
    one, all_ = _learner("qmix", run_block=1), _learner("qmix")
    batch = _step_batch(2)
    one.train_step(batch, 1)
    all_.train_step(batch, 1)
    for s in STATS:
        np.testing.assert_allclose(one.last_stats[s], all_.last_stats[s], rtol=1e-5)
    ep = _episodes(2, 3, [[2, 5, 6], [6, 1, 3]], [[1, 0, 1], [0, 1, 0]], seed=2)
    ep["reward"][0, 0, 2:] = 1e3  # padding of run 0's first episode (2 steps long)
    moved = _learner("qmix")
    moved.train_step(_batch(ep), 1)
    np.testing.assert_allclose(moved.last_stats["target_mean"], all_.last_stats["target_mean"])
    ep["reward"][0, 0, 0] += 1e3  # a real step does move it: the test can fail
    moved = _learner("qmix")
    moved.train_step(_batch(ep), 1)
    assert moved.last_stats["target_mean"][0] > all_.last_stats["target_mean"][0] + 1
