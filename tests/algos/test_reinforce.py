"""Improved REINFORCE: returns, loss, optimizer, learning on easy problems, config checks."""

import math

import numpy as np
import pytest
import torch

from mtsearch.algos import get_algorithm
from mtsearch.algos.optim import StackedRMSprop
from mtsearch.algos.policy import PolicyStack
from mtsearch.algos.reinforce import (
    ReinforceTrainer,
    discounted_returns,
    mixed_log_prob,
    reinforce_loss,
)
from mtsearch.algos.reinforce_config import PlainReinforceConfig, ReinforceConfig
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec

EASY = EnvConfig(
    n_agents=1,
    n_targets=1,
    target_mode=2,
    fixed_targets=((50.0, 45.0),),
    detection_radius=5.0,
    odor_edges=(5.0, 10.0, 15.0, 20.0),
    detection_prob=1.0,
    false_alarm_prob=0.0,
    presence_penalty=0.0,
    max_steps=60,
)


def test_discounted_returns_hand_example():
    rewards = np.array([[1.0, 2.0, 3.0, 9.0], [4.0, 0.0, 0.0, 0.0]])
    out = np.full((2, 4), np.nan)
    discounted_returns(rewards, np.array([3, 1]), np.array([0.5, 0.9]), out)
    # Run 0: G_2 = 3, G_1 = 2 + 0.5*3, G_0 = 1 + 0.5*2 + 0.25*3; step 3 is past the end.
    np.testing.assert_allclose(out[0], [2.75, 3.5, 3.0, 0.0])
    np.testing.assert_allclose(out[1], [4.0, 0.0, 0.0, 0.0])


def test_mixed_log_prob_is_log_of_eps_mixture():
    logits = torch.tensor([[[[1.0, 0.0, -2.0]]], [[[0.3, 0.3, 5.0]]]])
    actions = torch.tensor([[[2]], [[0]]])
    for eps in (0.0, 0.25, 1.0):
        got = mixed_log_prob(logits, actions, torch.tensor([eps, eps]))
        for k, a in ((0, 2), (1, 0)):
            z = np.exp(logits[k, 0, 0].numpy().astype(np.float64))
            p = (1 - eps) * z / z.sum() + eps / 3
            assert got[k, 0, 0].item() == pytest.approx(math.log(p[a]), rel=1e-5)


def test_loss_hand_example():
    # One run, two steps, one agent: loss = -(G_0 log p_0 + G_1 log p_1) / 2.
    logits = torch.tensor([[[[0.0, 0.0, 0.0]], [[math.log(2.0), 0.0, 0.0]]]])
    actions = torch.tensor([[[1], [0]]])
    returns = torch.tensor([[3.0, -1.0]])
    loss = reinforce_loss(logits, actions, returns, torch.tensor([2.0]), torch.tensor([0.0]))
    expected = -(3.0 * math.log(1 / 3) - 1.0 * math.log(0.5)) / 2
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def _bandit_prob(reward: float, action: int = 1) -> tuple[float, float]:
    stack = PolicyStack.init([0], in_dim=4, hidden=8, n_actions=3)
    opt = StackedRMSprop(list(stack.params.values()), [1e-2], [0.99], [1e-8], [10.0])
    x = torch.ones(1, 1, 1, 4)

    def prob() -> float:
        with torch.no_grad():
            return torch.softmax(stack.sequence(x), -1)[0, 0, 0, action].item()

    before = prob()
    loss = reinforce_loss(
        stack.sequence(x),
        torch.tensor([[[action]]]),
        torch.tensor([[reward]]),
        torch.tensor([1.0]),
        torch.tensor([0.2]),
    )
    loss.sum().backward()
    opt.step()
    return before, prob()


def test_one_step_bandit_update_moves_rewarded_action():
    before, after = _bandit_prob(+1.0)
    assert after > before
    before, after = _bandit_prob(-1.0)
    assert after < before


def test_stacked_rmsprop_matches_torch_per_run():
    """K = 2 stacked update == torch's clip_grad_norm_ + RMSprop on each run alone."""
    g = torch.Generator().manual_seed(0)
    w0 = torch.randn(2, 3, 4, generator=g)
    grads = [torch.randn(2, 3, 4, generator=g) * 10 for _ in range(3)]
    lr, alpha, eps, clip = [1e-2, 3e-3], [0.99, 0.9], [1e-8, 1e-6], [10.0, 100.0]
    w = w0.clone().requires_grad_(True)
    opt = StackedRMSprop([w], lr, alpha, eps, clip)
    for gr in grads:
        w.grad = gr.clone()
        opt.step()
    for k in range(2):
        ref = w0[k].clone().requires_grad_(True)
        ropt = torch.optim.RMSprop([ref], lr=lr[k], alpha=alpha[k], eps=eps[k])
        for gr in grads:
            ref.grad = gr[k].clone()
            torch.nn.utils.clip_grad_norm_([ref], clip[k])
            ropt.step()
        torch.testing.assert_close(w.detach()[k], ref.detach(), rtol=1e-5, atol=1e-6)


def test_easy_scenario_is_learned():
    """1 agent, 1 target 40 units straight ahead: greedy play must end up finding it."""
    cfg = ReinforceConfig(episodes=200, checkpoints=11, final_episodes=20, lr=1e-2)
    tr = ReinforceTrainer([EASY] * 3, [cfg] * 3, [0, 1, 2])
    tr.train()
    ckpt = np.array(tr.ckpt["targets_found"]).T  # [runs, checkpoints]
    assert (ckpt[:, 0] == 0).any(), "scenario too easy: an untrained policy already solves it"
    assert (ckpt[:, -3:] == 1).all()
    assert (tr.curves["targets_found"][:, -50:].mean(axis=1) >= 0.9).all()


def _short_run(seed, **cfg):
    env = EASY.replace(max_steps=25, fixed_targets=((60.0, 20.0),))
    spec = RunSpec(
        "reinforce-ap",
        env,
        {"episodes": 12, "checkpoints": 4, "final_episodes": 6, "lr": 1e-2, **cfg},
        seed,
    )
    return next(get_algorithm("reinforce-ap").train([spec]))


def test_same_seed_same_numbers():
    a, b = _short_run(5), _short_run(5)
    for group in ("curves", "checkpoints", "final_episodes", "trajectory", "weights"):
        for key, v in getattr(a, group).items():
            if key != "wall_ms":
                np.testing.assert_array_equal(v, getattr(b, group)[key], err_msg=key)
    c = _short_run(6)
    assert not np.array_equal(a.weights["fc.weight"], c.weights["fc.weight"])


def test_result_shapes_and_protocols():
    r = _short_run(1)
    assert r.checkpoints["episode"].tolist() == [0, 4, 8, 12]
    assert r.curves["reward"].shape == (12,)
    assert r.final_episodes["targets_found"].shape == (6,)
    assert set(r.metrics) == {"paper", "final", "train"}
    assert r.metrics["paper"]["n_episodes"] == 4
    traj = r.trajectory
    t = len(traj["reward"])
    assert traj["positions"].shape == (t + 1, 1, 2) and traj["actions"].shape == (t, 1)
    best = int(traj["episode"])
    assert traj["reward"].sum() == pytest.approx(r.final_episodes["reward"][best])


def test_algorithm_objects():
    ap, plain = get_algorithm("reinforce-ap"), get_algorithm("reinforce")
    assert ap.config_cls().selection == "preference"
    assert plain.config_cls().selection == "sample"
    assert plain.config_cls is PlainReinforceConfig
    env = EnvConfig()
    s1 = RunSpec("reinforce-ap", env, {"omega2": 0.9}, 0)
    s2 = RunSpec("reinforce-ap", env.replace(start="centralized"), {"omega2": 0.8}, 3)
    s3 = RunSpec("reinforce-ap", env.replace(n_targets=5), {}, 0)
    assert ap.population_key(s1) == ap.population_key(s2) != ap.population_key(s3)
    with pytest.raises(ValueError, match="population_key"):
        next(ap.train([s1, s3]))


def test_config_defaults_follow_paper():
    c = ReinforceConfig()
    assert (c.episodes, c.omega2, c.lr, c.grad_clip, c.hidden) == (10000, 0.95, 1e-4, 10.0, 64)
    assert (c.checkpoints, c.final_episodes) == (51, 500)
    assert c.epsilon(0) == 0.5 and c.epsilon(9999) == 0.0
    assert c.epsilon(4999) == pytest.approx(0.25, abs=1e-4)
    assert ReinforceConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("episodes", 0),
        ("omega2", 1.5),
        ("selection", "softmax"),
        ("eps_start", -0.1),
        ("lr", 0.0),
        ("rmsprop_alpha", 1.0),
        ("grad_clip", -1.0),
        ("hidden", 0),
        ("checkpoints", 10002),
        ("final_episodes", 0),
        ("episodes", 2.5),
    ],
)
def test_bad_config_values_raise(field, value):
    with pytest.raises(ValueError, match=f"ReinforceConfig.{field} = "):
        ReinforceConfig(**{field: value})


def test_unknown_keys_and_names_raise():
    with pytest.raises(ValueError, match="unknown key.*omega3"):
        ReinforceConfig.from_dict({"omega3": 0.9})
    with pytest.raises(ValueError, match="'reinforce-ap'"):
        get_algorithm("reinforce-xp")


def test_autograd_path_matches_hand_bptt_path():
    """The device-generic update (autograd through `sequence`) agrees with the CPU fast path."""
    env = EASY.replace(max_steps=20, fixed_targets=((70.0, 20.0),))
    cfg = ReinforceConfig(episodes=3, checkpoints=2, final_episodes=1, lr=1e-2)
    grads = {}
    for fast in (True, False):
        tr = ReinforceTrainer([env] * 2, [cfg] * 2, [3, 4])
        tr.fast = fast
        step, seen = tr.opt.step, []

        def record(step=step, seen=seen, tr=tr):
            seen.append({n: p.grad.clone() for n, p in tr.stack.params.items()})
            return step()

        tr.opt.step = record
        tr._train_batch(0)
        grads[fast] = seen[0]
    for name, g in grads[True].items():
        scale = g.abs().max().item()
        np.testing.assert_allclose(g, grads[False][name], atol=1e-4 * scale, err_msg=name)


def test_progress_counts_training_episodes():
    calls = []
    env = EASY.replace(max_steps=10)
    specs = [
        RunSpec("reinforce", env, {"episodes": 4, "checkpoints": 2, "final_episodes": 2}, s)
        for s in (0, 1)
    ]
    results = list(get_algorithm("reinforce").train(specs, progress=calls.append))
    assert calls == [2, 2, 2, 2]
    assert [r.spec for r in results] == specs


def test_bad_device_raises():
    spec = RunSpec("reinforce-ap", EASY, {"episodes": 2, "checkpoints": 2}, 0)
    with pytest.raises(ValueError, match="train.device = 'gpu7'"):
        next(get_algorithm("reinforce-ap").train([spec], device="gpu7"))
