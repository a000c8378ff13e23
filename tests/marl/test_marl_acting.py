"""The rollouts' acting kernel (acting.act_step) against the agent's step in torch ops, its
ε-greedy choice, and Controller.rollout's episode arrays against a hand-stepped env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from mtsearch.algos.gru import gru_cell
from mtsearch.algos.marl.acting import act_step, acting_weights, exploration
from mtsearch.algos.marl.agent import RNNAgent, linear
from mtsearch.algos.marl.config import QMixConfig
from mtsearch.algos.marl.controller import Controller
from mtsearch.algos.marl.learner import QLearner
from mtsearch.algos.marl.mixers import QMixer
from mtsearch.algos.marl.trainer import QGreedyPolicy
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv

K, E, N, A, D, H = 3, 2, 3, 3, 12, 64


def torch_step(p, x, h, head_w=None):
    """The agent's step as torch ops: x [K, R, in], h [K, R, H] → q [K, R, A], new h."""
    gi = linear(p, "rnn_in", torch.relu(linear(p, "fc1", x)))
    h = gru_cell(gi, h, p["rnn_h.w"], p["rnn_h.b"])
    if head_w is None:
        return linear(p, "fc2", h), h
    return torch.einsum("...rah,...rh->...ra", head_w, h), h


def _greedy_args(k, e, n):
    return np.zeros(k), np.zeros((k, e, n)), np.zeros((k, e, n), np.int64)


def _agent_and_params(noise_dim: int):
    agent = RNNAgent(D + N + A, N, A, H, noise_dim)
    p = agent.init_params([5, 6, 7], "cpu")
    ctrl = Controller(agent, K, D, "cpu")
    head_w = None
    if noise_dim:
        z = torch.tensor([[0, 1], [1, 1], [1, 0]])
        with torch.no_grad():
            head_w = agent.head_weights(p, ctrl.head_input(z, noise_dim))
        head_w = head_w.reshape(K, E * N, A, H)
    return agent, p, ctrl, head_w


@pytest.mark.parametrize("noise_dim", [0, 2], ids=["fc2", "maven-head"])
def test_kernel_q_values_and_greedy_actions_equal_the_torch_step(noise_dim):
    agent, p, ctrl, head_w = _agent_and_params(noise_dim)
    weights = acting_weights(agent, p, E * N, head_w)
    rng = np.random.default_rng(0)
    t_len = 60
    obs = (2 * rng.normal(size=(t_len, K, E, N, D))).astype(np.float32)
    last = rng.integers(0, A, size=(t_len, K, E, N))
    last[0] = -1
    h_ref = torch.zeros(K, E * N, H)
    h = np.zeros((K, E * N, H), np.float32)
    q = np.empty((K, E * N, A), np.float32)
    actions = np.empty((K, E, N), np.int64)
    compared = 0
    for t in range(t_len):
        x = ctrl.inputs(torch.from_numpy(obs[t]), torch.from_numpy(last[t]))
        with torch.no_grad():
            q_ref, h_ref = torch_step(p, x.reshape(K, E * N, -1), h_ref, head_w)
        act_step(obs[t], last[t], h, *weights, *_greedy_args(K, E, N), q, actions)
        np.testing.assert_allclose(q, q_ref.numpy(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(h, h_ref.numpy(), rtol=1e-5, atol=1e-6)
        top2 = np.sort(q_ref.numpy(), -1)[..., -2:]
        clear = (top2[..., 1] - top2[..., 0] > 1e-5).reshape(K, E, N)
        ref = q_ref.numpy().argmax(-1).reshape(K, E, N)
        np.testing.assert_array_equal(actions[clear], ref[clear])
        compared += clear.sum()
    assert compared > 0.9 * t_len * K * E * N


def _constant_q_weights(k, rows, best):
    """Weights whose Q-values are the same for every input: only action `best` scores 1."""
    agent = RNNAgent(D + N + A, N, A, H)
    p = agent.init_params(list(range(k)), "cpu")
    with torch.no_grad():
        p["fc2.w"].zero_()
        p["fc2.b"].zero_()
        p["fc2.b"][..., best] = 1.0
    return acting_weights(agent, p, rows)


def test_epsilon_greedy_explores_with_the_drawn_actions_at_rate_epsilon():
    t_len, best = 2000, 2
    eps = np.array([1.0, 0.3, 0.0])
    rngs = [np.random.default_rng(s) for s in (1, 2, 3)]
    u, explore = exploration(rngs, eps, (t_len, 1, N), A)
    weights = _constant_q_weights(3, N, best)
    obs = np.zeros((3, 1, N, D), np.float32)
    last = np.full((3, 1, N), -1)
    h = np.zeros((3, N, H), np.float32)
    q = np.empty((3, N, A), np.float32)
    picks = np.empty((t_len, 3, 1, N), np.int64)
    for t in range(t_len):
        act_step(obs, last, h, *weights, eps, u[:, t], explore[:, t], q, picks[t])
    picks = picks.transpose(1, 0, 2, 3)  # [K, T, E, N], as the draws
    drawn = u < eps[:, None, None, None]
    np.testing.assert_array_equal(picks, np.where(drawn, explore, best))
    # ε = 1: uniform over the actions.
    counts = np.bincount(picks[0].ravel(), minlength=A)
    assert stats.chisquare(counts).pvalue > 1e-3
    # ε = 0.3: explores on a fraction ε of the agent-steps (binomial, 5 σ).
    n_draws = drawn[1].size
    assert abs(drawn[1].mean() - 0.3) < 5 * np.sqrt(0.3 * 0.7 / n_draws)
    # ε = 0: always greedy, and nothing drawn from its generator.
    assert (picks[2] == best).all()
    assert rngs[2].random() == np.random.default_rng(3).random()


def _learner(seeds):
    env = BatchedSearchEnv(EnvConfig(), num_envs=len(seeds), seed=seeds)
    cfg = QMixConfig()
    return QLearner(
        QMixer, cfg, 3, 3, env.observation_dim, env.state_dim, seeds, [0.95] * len(seeds)
    )


def _envs(seeds, stream):
    # Object 0 runs into the time limit; object 1's two targets are in range from the start,
    # so its episodes end early and at different steps.
    cut = EnvConfig(max_steps=25, n_targets=2)
    found = EnvConfig(max_steps=25, n_targets=2, detection_radius=200.0)
    return [
        BatchedSearchEnv([cut] * len(seeds), seed=seeds, stream=stream),
        BatchedSearchEnv([found] * len(seeds), seed=seeds, stream=stream + 1),
    ]


def _rollout(seeds, eps):
    lr = QLearner(QMixer, QMixConfig(), 3, 3, 12, 4 * 3 + 3 * 2 + 1, seeds, [0.95] * len(seeds))
    rngs = [np.random.default_rng([s, 11]) for s in seeds]
    envs = _envs(seeds, 7)
    ep, rec = lr.controller.rollout(lr.params, envs, eps, rngs)
    return lr, ep, rec


def test_rollout_episode_arrays_match_a_hand_stepped_env():
    seeds = [3, 4]
    eps = np.array([0.0, 0.5])
    lr, ep, rec = _rollout(seeds, eps)
    twins = _envs(seeds, 7)
    t_max = twins[0].max_steps
    lengths, total = np.zeros((2, 2), int), np.zeros((2, 2))
    for j, env in enumerate(twins):
        obs = env.reset()
        np.testing.assert_array_equal(ep["obs"][:, j, 0], obs.astype(np.float32))
        np.testing.assert_array_equal(ep["state"][:, j, 0], env.state().astype(np.float32))
        live = np.ones(2, bool)
        for t in range(t_max):
            np.testing.assert_array_equal(ep["mask"][:, j, t], live)
            lengths[:, j] += live
            obs, r, term, trunc, _ = env.step(ep["actions"][:, j, t])
            r = np.where(live, r, 0.0)
            total[:, j] += r
            np.testing.assert_array_equal(ep["reward"][:, j, t], r.astype(np.float32))
            np.testing.assert_array_equal(ep["terminated"][:, j, t], live & term)
            np.testing.assert_array_equal(ep["obs"][:, j, t + 1], obs.astype(np.float32))
            np.testing.assert_array_equal(ep["state"][:, j, t + 1], env.state().astype(np.float32))
            live &= ~(term | trunc)
    np.testing.assert_array_equal(rec["length"], lengths)
    np.testing.assert_array_equal(rec["reward"], total)
    assert (lengths[:, 0] == t_max).all() and (lengths[:, 1] < t_max).all()
    assert ep["terminated"][:, 1].sum() == 2 and ep["terminated"][:, 0].sum() == 0
    # Run 0 plays greedily: its actions are the torch step's argmax on the recorded inputs.
    ctrl = lr.controller
    p = {n: v.detach()[:1] for n, v in lr.params.items()}
    h = torch.zeros(1, E * N, H)
    for t in range(int(lengths[0].max())):
        last = ep["actions"][:1, :, t - 1] if t else np.full((1, E, N), -1)
        x = ctrl.inputs(torch.from_numpy(ep["obs"][:1, :, t]), torch.from_numpy(last))
        with torch.no_grad():
            q, h = torch_step(p, x.reshape(1, E * N, -1), h)
        q = q.numpy().reshape(E, N, A)
        top2 = np.sort(q, -1)[..., -2:]
        clear = (top2[..., 1] - top2[..., 0] > 1e-5) & (ep["mask"][0, :, t] > 0)[:, None]
        np.testing.assert_array_equal(ep["actions"][0, :, t][clear], q.argmax(-1)[clear])


def test_rollout_takes_its_exploration_from_one_block_per_episode():
    seeds = [3, 4]
    _, ep, _ = _rollout(seeds, np.ones(2))
    rngs = [np.random.default_rng([s, 11]) for s in seeds]
    _, explore = exploration(rngs, np.ones(2), (25, E, N), A)
    live = ep["mask"][..., None] > 0  # [K, E, T, 1]
    drawn = explore.transpose(0, 2, 1, 3)  # [K, E, T, N]
    np.testing.assert_array_equal(np.where(live, ep["actions"], 0), np.where(live, drawn, 0))


def test_rollout_is_deterministic():
    a = _rollout([3, 4], np.array([0.2, 0.7]))[1]
    b = _rollout([3, 4], np.array([0.2, 0.7]))[1]
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("runs", [[0, 1, 1], [1, 1]], ids=["per-env-runs", "one-run"])
def test_greedy_policy_acts_with_the_kernel_as_the_torch_step(runs):
    lr = _learner([3, 4])
    policy = QGreedyPolicy(lr, [3, 4, 4][: len(runs)], runs=runs)
    policy.reset(np.arange(len(runs)))
    sel = torch.as_tensor(runs)
    p = {n: v.detach()[sel] for n, v in lr.params.items()}
    rng = np.random.default_rng(1)
    h = torch.zeros(len(runs), N, H)
    last = torch.full((len(runs), N), -1)
    for _ in range(30):
        obs = rng.normal(size=(len(runs), N, D))
        acts = policy.act(obs, np.ones(len(runs), bool))
        x = lr.controller.inputs(torch.as_tensor(obs, dtype=torch.float32), last)
        with torch.no_grad():
            q, h = torch_step(p, x, h)
        top2 = np.sort(q.numpy(), -1)[..., -2:]
        clear = top2[..., 1] - top2[..., 0] > 1e-5
        np.testing.assert_array_equal(acts[clear], q.numpy().argmax(-1)[clear])
        last = torch.as_tensor(acts)
