"""Unit tests of the value-based baselines' shared parts (buffer, targets, masks, mixers)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mtsearch.algos.marl.buffer import EpisodeBuffer
from mtsearch.algos.marl.config import MavenConfig, QConfig, QMixConfig, QTranConfig
from mtsearch.algos.marl.controller import Controller, epsilon_at
from mtsearch.algos.marl.learner import QLearner, next_q
from mtsearch.algos.marl.mixers import (
    Batch,
    MavenMixer,
    NoMixer,
    QMixer,
    QTranBase,
    VDNMixer,
    td_target,
)
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.games import make_env

N, A, D, S, T = 2, 3, 4, 5, 6


def _episodes(k, e, lengths, terminal, seed=0):
    """Random padded episodes [K, E, ...] whose run/episode (k, j) lasts lengths[k][j] steps."""
    rng = np.random.default_rng(seed)
    ep = {
        "obs": rng.normal(size=(k, e, T + 1, N, D)).astype(np.float32),
        "state": rng.normal(size=(k, e, T + 1, S)).astype(np.float32),
        "actions": rng.integers(0, A, size=(k, e, T, N)),
        "reward": rng.normal(size=(k, e, T)).astype(np.float32),
        "terminated": np.zeros((k, e, T), np.float32),
        "mask": np.zeros((k, e, T), np.float32),
        "noise": rng.integers(0, 2, size=(k, e)),
    }
    for i in range(k):
        for j in range(e):
            n = lengths[i][j]
            ep["mask"][i, j, :n] = 1
            ep["terminated"][i, j, n - 1] = float(terminal[i][j])
            for key in ("reward", "actions"):
                ep[key][i, j, n:] = 0
            ep["obs"][i, j, n + 1 :] = 0
            ep["state"][i, j, n + 1 :] = 0
    return ep


def _batch(ep) -> Batch:
    t = int(ep["mask"].sum(-1).max())
    return Batch(
        obs=torch.as_tensor(ep["obs"][:, :, : t + 1]),
        state=torch.as_tensor(ep["state"][:, :, : t + 1]),
        actions=torch.as_tensor(ep["actions"][:, :, :t]),
        reward=torch.as_tensor(ep["reward"][:, :, :t]),
        terminated=torch.as_tensor(ep["terminated"][:, :, :t]),
        mask=torch.as_tensor(ep["mask"][:, :, :t]),
        noise=torch.as_tensor(ep["noise"]),
    )


def test_buffer_padding_masks_and_ring():
    buf = EpisodeBuffer(2, capacity=3, max_steps=T, n_agents=N, obs_dim=D, state_dim=S)
    ep = _episodes(2, 2, [[2, 4], [3, 1]], [[1, 0], [1, 1]])
    buf.insert(ep)
    assert buf.size == 2 and not buf.can_sample(3)
    np.testing.assert_array_equal(buf.mask[0, 1].numpy(), [1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(buf.mask[1, 1].numpy(), [1, 0, 0, 0, 0, 0])
    assert buf.obs[0, 0, 3:].abs().sum() == 0  # slots after the final observation are zeros
    # Two more episodes: the ring wraps, slot 0 holds the 4th episode.
    ep2 = _episodes(2, 2, [[1, 1], [1, 1]], [[1, 1], [1, 1]], seed=1)
    buf.insert(ep2)
    assert buf.size == 3
    np.testing.assert_allclose(buf.reward[:, 0, 0].numpy(), ep2["reward"][:, 1, 0])
    batch = buf.sample([np.random.default_rng(0), np.random.default_rng(1)], 3)
    # Time is cut to the longest episode in any run's sample (slots 0..2 hold lengths 1, 4, 1).
    assert batch.mask.shape == (2, 3, 4) and batch.obs.shape == (2, 3, 5, N, D)
    np.testing.assert_array_equal(
        np.sort(batch.mask.sum(-1).numpy(), axis=1), [[1, 1, 4], [1, 1, 1]]
    )


def test_time_limit_ending_is_not_terminal_but_game_end_is():
    ctrl_env = BatchedSearchEnv(EnvConfig(max_steps=5), num_envs=2, seed=[3, 4])
    lr = QLearner(
        QMixer,
        QMixConfig(),
        3,
        3,
        ctrl_env.observation_dim,
        ctrl_env.state_dim,
        [3, 4],
        [0.95, 0.95],
    )
    eps = np.ones(2)
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    ep, rec = lr.controller.rollout(lr.params, [ctrl_env], eps, rngs)
    np.testing.assert_array_equal(ep["mask"][:, 0], np.ones((2, 5)))
    np.testing.assert_array_equal(ep["terminated"][:, 0], np.zeros((2, 5)))
    np.testing.assert_array_equal(rec["length"], [[5], [5]])
    # The slot after the last step holds the real final observation, for the bootstrap.
    np.testing.assert_allclose(ep["obs"][:, 0, 5], ctrl_env.observe(), rtol=1e-6)
    game = make_env("two-step", num_envs=2)
    lr2 = QLearner(VDNMixer, QConfig(), 2, 2, 3, 3, [0, 1], [0.99, 0.99])
    ep2, _ = lr2.controller.rollout(lr2.params, [game], eps, rngs)
    np.testing.assert_array_equal(ep2["terminated"][:, 0], [[0, 1], [0, 1]])


def test_td_target_bootstraps_only_non_terminal_steps():
    ep = _episodes(1, 2, [[3, 3]], [[0, 1]])
    b = _batch(ep)
    nxt = torch.full((1, 2, 3), 10.0)
    y = td_target(b, nxt, torch.tensor([[[0.5]]]))
    r = b.reward
    # Episode 0 was cut by the time limit: its last step still adds γ·10; episode 1 ended.
    np.testing.assert_allclose(y[0, 0].numpy(), (r[0, 0] + 5.0).numpy(), rtol=1e-6)
    np.testing.assert_allclose(y[0, 1, 2].item(), r[0, 1, 2].item(), rtol=1e-6)
    np.testing.assert_allclose(y[0, 1, :2].numpy(), (r[0, 1, :2] + 5.0).numpy(), rtol=1e-6)


def test_double_q_target_uses_online_argmax_and_target_value():
    q_online = torch.tensor([[1.0, 5.0, 2.0], [0.0, -1.0, 3.0]])
    q_target = torch.tensor([[10.0, 0.0, 3.0], [7.0, 8.0, -2.0]])
    a, v = next_q(q_online, q_target, double_q=True)
    assert a.tolist() == [1, 2] and v.tolist() == [0.0, -2.0]
    a, v = next_q(q_online, q_target, double_q=False)
    assert a.tolist() == [0, 1] and v.tolist() == [10.0, 8.0]


CASES = [
    (NoMixer, QConfig(), 0),
    (VDNMixer, QConfig(), 0),
    (QMixer, QMixConfig(), 0),
    (QTranBase, QTranConfig(), 0),
    (MavenMixer, MavenConfig(), 2),
]


@pytest.mark.parametrize(("mixer", "cfg", "noise"), CASES, ids=lambda c: getattr(c, "__name__", ""))
def test_masked_losses_ignore_padding(mixer, cfg, noise):
    lr = QLearner(mixer, cfg, N, A, D, S, [0, 1], [0.9, 0.9], noise_dim=noise)
    lengths, terminal = [[2, 5], [6, 1]], [[1, 0], [0, 1]]
    ep = _episodes(2, 2, lengths, terminal)
    base = lr.losses(_batch(ep)).detach()
    rng = np.random.default_rng(5)
    for i in range(2):
        for j in range(2):
            n = lengths[i][j]
            ep["reward"][i, j, n:] = rng.normal(size=T - n) * 100
            ep["actions"][i, j, n:] = rng.integers(0, A, size=(T - n, N))
            ep["terminated"][i, j, n:] = 1.0
            ep["obs"][i, j, n + 1 :] = rng.normal(size=(T - n, N, D)) * 100
            ep["state"][i, j, n + 1 :] = rng.normal(size=(T - n, S)) * 100
    moved = lr.losses(_batch(ep)).detach()
    assert torch.isfinite(base).all() and (base > 0).all()
    np.testing.assert_allclose(moved.numpy(), base.numpy(), rtol=1e-5)
    # A real (unpadded) value does move the loss: the test can fail.
    ep["reward"][0, 1, 0] += 50.0
    assert not np.isclose(lr.losses(_batch(ep))[0].item(), base[0].item())


def test_vdn_loss_is_td_on_the_sum_of_agent_qs():
    lr = QLearner(VDNMixer, QConfig(), N, A, D, S, [7], [0.9])
    ep = _episodes(1, 2, [[3, 6]], [[1, 0]])
    b = _batch(ep)
    out = lr.agent_out(b)
    y = b.reward + 0.9 * (1 - b.terminated) * out.target_next.sum(-1)
    err = (out.chosen.sum(-1) - y) ** 2
    expected = (err * b.mask).sum() / b.mask.sum()
    np.testing.assert_allclose(lr.losses(b).item(), expected.item(), rtol=1e-5)
    q = torch.randn(1, 2, 3, N)
    np.testing.assert_allclose(VDNMixer(N, A, S, QConfig()).mix({}, q, None, b), q.sum(-1))


def test_qmix_is_monotonic_in_every_agent_q():
    mixer = QMixer(3, A, S, QMixConfig())
    p = mixer.init_params([0, 1], "cpu")
    q = (torch.randn(2, 4, 5, 3) * 5).requires_grad_()
    state = torch.randn(2, 4, 5, S) * 3
    q_tot = mixer.mix(p, q, state, None)
    q_tot.sum().backward()
    assert (q.grad >= 0).all() and (q.grad > 0).any()


def test_epsilon_schedule():
    # The ε-greedy choice itself is tested with the acting kernel (test_marl_acting).
    np.testing.assert_allclose(
        epsilon_at(1.0, 0.05, 50_000, np.array([0, 25_000, 10**6])), [1.0, 0.525, 0.05]
    )


def test_agent_inputs_one_hot_id_and_last_action():
    from mtsearch.algos.marl.agent import RNNAgent

    ctrl = Controller(RNNAgent(D + N + A, N, A, 8), 1, D, "cpu")
    obs = torch.zeros(1, N, D)
    x = ctrl.inputs(obs, torch.tensor([[-1, 2]]))
    np.testing.assert_array_equal(x[0, :, D:].numpy(), [[1, 0, 0, 0, 0], [0, 1, 0, 0, 1]])


def test_config_validation_names_field_and_range():
    with pytest.raises(ValueError, match=r"QConfig.lr = -1.0 is invalid"):
        QConfig(lr=-1.0)
    with pytest.raises(ValueError, match=r"batch_size"):
        QConfig(buffer_size=8, batch_size=32)
    with pytest.raises(ValueError, match=r"unknown key\(s\) nope"):
        QMixConfig.from_dict({"nope": 1})
    with pytest.raises(ValueError, match=r"game"):
        QConfig(game="chess")
    assert QTranConfig.from_dict(QTranConfig(opt_loss=2.0).to_dict()).opt_loss == 2.0
    d = QConfig()
    assert (d.buffer_size, d.batch_size, d.target_update_interval, d.lr) == (5000, 32, 200, 5e-4)
    assert (d.optim_alpha, d.optim_eps, d.grad_norm_clip, d.epsilon_anneal_time) == (
        0.99,
        1e-5,
        10.0,
        50_000,
    )


def test_two_step_and_matrix_games_pay_the_published_payoffs():
    g = make_env("two-step", num_envs=4)
    obs = g.reset()
    assert obs.shape == (4, 2, 3) and (obs[:, :, 0] == 1).all()
    _, r, term, trunc, _ = g.step(np.array([[0, 0], [0, 1], [1, 0], [1, 1]]))
    assert (r == 0).all() and not term.any() and not trunc.any()
    np.testing.assert_array_equal(g.state(), [[0, 1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1]])
    _, r, term, _, _ = g.step(np.array([[1, 1], [0, 0], [0, 1], [1, 1]]))
    np.testing.assert_array_equal(r, [7, 7, 1, 8])  # 2A pays 7; 2B pays [[0, 1], [1, 8]]
    assert term.all()
    _, r, _, _, _ = g.step(np.zeros((4, 2), dtype=np.int64))
    assert (r == 0).all()  # no auto-reset: a finished game is a no-op
    m = make_env("matrix-qtran", num_envs=3)
    m.reset()
    _, r, term, _, _ = m.step(np.array([[0, 0], [0, 2], [2, 1]]))
    np.testing.assert_array_equal(r, [8, -12, 0])
    assert term.all()
    with pytest.raises(ValueError, match="games.name"):
        make_env("chess")
    with pytest.raises(ValueError, match="actions"):
        m.step(np.array([[0, 3], [0, 0], [0, 0]]))


def test_train_step_in_blocks_of_runs_equals_all_runs_at_once():
    ep = _episodes(3, 2, [[2, 5], [6, 1], [3, 3]], [[1, 0], [0, 1], [1, 1]])
    learners = [
        QLearner(QMixer, QMixConfig(), N, A, D, S, [0, 1, 2], [0.9] * 3, run_block=b)
        for b in (1, 3)
    ]
    losses = [lr.train_step(_batch(ep), 1) for lr in learners]
    np.testing.assert_allclose(losses[0], losses[1], rtol=1e-5)
    for name, p in learners[0].params.items():
        np.testing.assert_allclose(p.detach(), learners[1].params[name].detach(), atol=1e-6)
    moved = (
        learners[0].params["fc1.w"].detach()
        - QLearner(QMixer, QMixConfig(), N, A, D, S, [0, 1, 2], [0.9] * 3).params["fc1.w"].detach()
    )
    assert moved.abs().max() > 0  # the step did change the weights
