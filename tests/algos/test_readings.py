"""SPEC §2.1's readings S1-S5 of Improved REINFORCE: config fields, their numerics, the learner
diagnostics, the divergence guard, and the bandit that shows why the SPEC reading collapses."""

import math

import numpy as np
import pytest
import torch

from mtsearch.algos import get_algorithm
from mtsearch.algos.bandit import (
    NEGATIVE_ARMS,
    POSITIVE_ARMS,
    bandit_config,
    bandit_table,
    run_bandit,
)
from mtsearch.algos.partial import TrainingDiverged, partial_path
from mtsearch.algos.reinforce import (
    CURVE_KEYS,
    DIAGNOSTIC_KEYS,
    STANDARDISE_EPS,
    ReinforceTrainer,
    StackGreedyPolicy,
    centre_returns,
    episode_diagnostics,
    reinforce_loss,
    score_log_prob,
    shape_returns,
    standardise_returns,
)
from mtsearch.algos.reinforce_config import READING_CHOICES, ReinforceConfig
from mtsearch.config import EnvConfig
from mtsearch.protocol import FINAL_STREAM, record_trajectory, run_episodes
from mtsearch.runs import RunSpec
from tests.pins import READINGS_ENV, check_exact, reinforce_population, trainer_digests
from tests.resume_checks import assert_same_run

ENV = READINGS_ENV
LN3 = math.log(3.0)
# Of the default 40-episode population, computed by the code before the readings existed:
# exact bits per CPU family (tests/pins.py), and the episode outcomes every CPU gives.
DEFAULT_POPULATION_EXACT = {
    "GenuineIntel AVX512": "3a480fc042cef4903425c0af9bb206232348c50eb99f3d68d89df240e581c812",
    "AuthenticAMD AVX2": "f57daa9fe36ff155d5ee8d66ddde3ff5b8455aa699a81e7373bf499ca83fa613",
}
DEFAULT_POPULATION_OUTCOMES = "3389854578bd4774cf97400e0e7a07155b4ada9dc38648173d8510d1fa6bab92"


def _digest(tr: ReinforceTrainer) -> str:
    return trainer_digests(tr)["exact"]


def test_default_reading_trains_as_before(default_population):
    got = trainer_digests(default_population)
    assert got["outcomes"] == DEFAULT_POPULATION_OUTCOMES
    check_exact(DEFAULT_POPULATION_EXACT, got["exact"])


def test_readings_at_default_stay_out_of_the_dict():
    d = ReinforceConfig().to_dict()
    assert not set(READING_CHOICES) & set(d)
    assert "eps_decay" not in d and "eps_min" not in d
    sampled = ReinforceConfig(preference_action="sample", eps_min=0.05).to_dict()
    assert sampled["preference_action"] == "sample" and sampled["eps_min"] == 0.05
    assert ReinforceConfig.from_dict(sampled) == ReinforceConfig(
        preference_action="sample", eps_min=0.05
    )


@pytest.mark.parametrize("field", sorted(READING_CHOICES))
def test_bad_reading_value_is_one_clear_error(field):
    with pytest.raises(ValueError, match=rf"ReinforceConfig\.{field} = 'bogus'.*allowed one of"):
        ReinforceConfig(**{field: "bogus"})


@pytest.mark.parametrize(
    ("config", "field"),
    [
        ({"log_prob": "behaviour"}, "log_prob"),
        ({"selection": "sample", "preference_action": "sample"}, "preference_action"),
        ({"selection": "greedy", "log_prob": "behaviour"}, "log_prob"),
        ({"eps_decay": -0.1}, "eps_decay"),
        ({"grad_clip": 0.0}, "grad_clip"),
    ],
)
def test_incoherent_readings_are_rejected(config, field):
    with pytest.raises(ValueError, match=rf"ReinforceConfig\.{field} = .*allowed"):
        ReinforceConfig(**config)


def test_eps_decay_schedule_is_the_frameworks():
    c = ReinforceConfig(eps_schedule="decay")
    assert c.epsilon(0) == 0.5
    assert c.epsilon(100) == pytest.approx(0.5 - 0.064)
    assert c.epsilon(750) == 0.02 and c.epsilon(9999) == 0.02
    assert ReinforceConfig().epsilon(9999) == 0.0


def test_score_log_prob_is_log_of_normalised_eq21_score():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 3, 1, 3, generator=g)
    lam = torch.rand(2, 3, 1, 3, generator=g)
    actions = torch.randint(0, 3, (2, 3, 1), generator=g)
    eps, w = torch.tensor([0.3, 0.0]), torch.tensor([0.95, 0.8])
    got = score_log_prob(logits, actions, eps, w, lam)
    for k in range(2):
        for t in range(3):
            p = (1 - eps[k]) * torch.softmax(logits[k, t, 0], -1) + eps[k] / 3
            q = w[k] * p + (1 - w[k]) * lam[k, t, 0]
            assert got[k, t, 0] == pytest.approx(math.log(q[actions[k, t, 0]] / q.sum()), rel=1e-5)


def test_loss_divisor_and_behaviour_mask():
    logits = torch.zeros(2, 2, 3, 3)
    actions = torch.zeros(2, 2, 3, dtype=torch.int64)
    returns = torch.ones(2, 2)
    eps = torch.zeros(2)
    lam = torch.full((2, 2, 3, 3), 0.5)
    plain = reinforce_loss(logits, actions, returns, torch.tensor([2.0, 6.0]), eps)
    assert plain[0].item() == pytest.approx(
        3 * plain[1].item(), rel=1e-6
    )  # T·N_R = 6 divides by 3 more
    on = (torch.tensor([False, True]), torch.tensor([0.5, 0.5]), lam)
    mixed = reinforce_loss(logits, actions, returns, torch.tensor([2.0, 2.0]), eps, on)
    assert mixed[0].item() == pytest.approx(plain[0].item())
    # Uniform p and λ = 0.5 everywhere: q is uniform too, so log q = log p.
    assert mixed[1].item() == pytest.approx(plain[0].item(), rel=1e-6)


def test_centred_returns_have_zero_mean_over_the_episode_only():
    returns = np.array([[4.0, 2.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]])
    centre_returns(returns, np.array([2, 4]), np.array([True, False]))
    np.testing.assert_array_equal(returns, [[1.0, -1.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]])


def test_standardised_returns_by_hand():
    # Episode 0: G = 1, 2, 3, 6; mean 3, deviations −2, −1, 0, 3, sample std √(14/3).
    returns = np.array([[1.0, 2.0, 3.0, 6.0], [5.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]])
    standardise_returns(returns, np.array([4, 1, 4]), np.array([True, True, False]))
    sd = math.sqrt(14.0 / 3.0) + STANDARDISE_EPS
    np.testing.assert_allclose(returns[0], [-2.0 / sd, -1.0 / sd, 0.0, 3.0 / sd], rtol=1e-15)
    np.testing.assert_array_equal(returns[1], [0.0, 0.0, 0.0, 0.0])  # one step: centred only
    np.testing.assert_array_equal(returns[2], [1.0, 2.0, 3.0, 4.0])  # not a standardised run


def test_shape_returns_applies_each_runs_own_reading():
    returns = np.array([[4.0, 2.0], [4.0, 2.0], [4.0, 2.0]])
    shape_returns(
        returns, np.array([2, 2, 2]), ["raw", "centred", "standardised"], np.ones(3, bool)
    )
    np.testing.assert_allclose(
        returns, [[4.0, 2.0], [1.0, -1.0], [1 / math.sqrt(2), -1 / math.sqrt(2)]], rtol=1e-6
    )


def test_episode_diagnostics_by_hand():
    logits = np.zeros((2, 3, 2, 3), dtype=np.float32)
    logits[1, :, :, 0] = 50.0  # deterministic: entropy ~ 0
    logits[0, 2] = 99.0  # after the episode's end: ignored
    returns = np.array([[-1.0, 2.0, 0.0], [3.0, 1.0, -1.0]])
    d = episode_diagnostics(logits, returns, np.array([2, 3]))
    np.testing.assert_allclose(d["entropy"], [LN3, 0.0], atol=1e-12)
    np.testing.assert_allclose(d["positive_return_share"], [0.5, 2 / 3])
    np.testing.assert_array_equal(d["return0"], [-1.0, 3.0])


@pytest.fixture(scope="module")
def default_population():
    return reinforce_population()


def test_diagnostics_are_stored_per_episode(default_population):
    tr = default_population
    for key in DIAGNOSTIC_KEYS:
        assert tr.curves[key].shape == (2, 40) and np.isfinite(tr.curves[key]).all(), key
    assert ((tr.curves["entropy"] > 0) & (tr.curves["entropy"] <= LN3 + 1e-9)).all()
    share = tr.curves["positive_return_share"]
    assert ((share >= 0) & (share <= 1)).all()
    assert (tr.curves["grad_norm"] > 0).all()
    spec = RunSpec("reinforce-ap", ENV, {"episodes": 4, "checkpoints": 2, "final_episodes": 2})
    (result,) = get_algorithm("reinforce-ap").train([spec])
    assert set(DIAGNOSTIC_KEYS) <= set(result.curves)


READINGS = [
    {"preference_action": "sample"},
    {"preference_action": "sample", "log_prob": "behaviour"},
    {"eval_action": "sample"},
    {"eps_schedule": "decay"},
    {"loss_norm": "steps_agents", "grad_clip": None},
    {"returns": "centred"},
]


@pytest.mark.parametrize(
    "readings", READINGS, ids=lambda r: "-".join(f"{k}={v}" for k, v in r.items())
)
def test_each_reading_trains_and_changes_the_numbers(readings, default_population):
    tr = reinforce_population(**readings)
    assert all(np.isfinite(tr.curves[key]).all() for key in DIAGNOSTIC_KEYS)
    assert _digest(tr) != _digest(default_population)


def test_a_reading_runs_the_same_alone_or_in_a_mixed_population():
    mixed = ReinforceTrainer(
        [ENV] * 2,
        [
            ReinforceConfig(episodes=6, checkpoints=2, final_episodes=2),
            ReinforceConfig(
                episodes=6,
                checkpoints=2,
                final_episodes=2,
                preference_action="sample",
                log_prob="behaviour",
                returns="centred",
                loss_norm="steps_agents",
            ),
        ],
        [5, 6],
    )
    mixed.train()
    alone = ReinforceTrainer([ENV], mixed.configs[1:], [6])
    alone.train()
    for key in CURVE_KEYS + DIAGNOSTIC_KEYS:
        if key != "wall_ms":
            np.testing.assert_array_equal(mixed.curves[key][1], alone.curves[key][0], key)


def test_sampled_evaluation_is_seeded_per_episode_and_replays(default_population):
    stack = default_population.stack.select([0])
    policy = StackGreedyPolicy(stack, np.array([True]))
    a = run_episodes(policy, [ENV], [3], FINAL_STREAM, 4, batch=3)
    b = run_episodes(policy, [ENV], [3], FINAL_STREAM, 4, batch=2)
    for key in ("targets_found", "reward", "length"):
        np.testing.assert_array_equal(a[key], b[key])
    replay = record_trajectory(policy, ENV, 3, FINAL_STREAM + 2)
    assert replay["reward"].sum() == pytest.approx(a["reward"][0, 2])
    greedy = run_episodes(StackGreedyPolicy(stack), [ENV], [3], FINAL_STREAM, 4)
    assert not np.array_equal(greedy["reward"], a["reward"])


def _poison_returns(monkeypatch, at_episode):
    """Make the returns of one training episode infinite, as an overflowing run's would be."""
    from mtsearch.algos import reinforce

    original, calls = reinforce.discounted_returns, []

    def poisoned(rewards, lengths, gamma, out):
        original(rewards, lengths, gamma, out)
        calls.append(1)
        if len(calls) == at_episode + 1:
            out[:] = np.inf

    monkeypatch.setattr(reinforce, "discounted_returns", poisoned)


def test_non_finite_gradient_stops_with_one_line_and_keeps_state(tmp_path, monkeypatch):
    env = EnvConfig(n_agents=2, n_targets=2, max_steps=30)
    specs = [
        RunSpec("reinforce-ap", env, {"episodes": 20, "checkpoints": 3, "final_episodes": 2}, seed)
        for seed in (1, 2)
    ]
    algo = get_algorithm("reinforce-ap")
    straight = {r.spec: r for r in algo.train(specs)}
    folder = tmp_path / "partial"
    with monkeypatch.context() as m:
        _poison_returns(m, at_episode=12)
        with pytest.raises(TrainingDiverged) as err:
            list(algo.train(specs, checkpoint_dir=folder, checkpoint_every=5))
    msg = str(err.value)
    assert "\n" not in msg and "training episode 12" in msg and specs[0].key in msg
    assert "last finite norm" in msg and "kept" in msg
    assert partial_path(folder, [s.key for s in specs]).exists()
    resumed = {r.spec: r for r in algo.train(specs, checkpoint_dir=folder, checkpoint_every=5)}
    for spec in specs:
        assert_same_run(straight[spec], resumed[spec])


def test_float32_overflowing_norm_is_summed_again_in_float64():
    from mtsearch.algos.optim import StackedRMSprop, run_grad_norms

    p = torch.zeros(2, 4, requires_grad=True)
    p.grad = torch.tensor([[2e19, 2e19, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    opt = StackedRMSprop([p], [1e-3] * 2, [0.99] * 2, [1e-8] * 2, [10.0] * 2)
    assert torch.isinf(p.grad.pow(2).sum(1)[0])
    norms = run_grad_norms([p])
    assert norms[0].item() == pytest.approx(math.sqrt(2) * 2e19, rel=1e-6)
    assert norms[1].item() == 1.0
    opt.step()
    assert torch.isfinite(p).all()


# --- the bandit: what the SPEC reading's update does with the sign of its returns ---------


def test_bandit_argmax_with_negative_returns_drifts_to_uniform():
    run = run_bandit(bandit_config(), NEGATIVE_ARMS)
    np.testing.assert_allclose(run.final_entropy, LN3, atol=5e-3)


def test_bandit_argmax_with_positive_returns_locks_onto_any_arm():
    run = run_bandit(bandit_config(), POSITIVE_ARMS)
    assert (run.probs.max(axis=1) > 0.98).all()
    assert (run.probs.argmax(axis=1) != 2).any()  # not always the best arm


def test_bandit_reports_standardised_returns_beside_centred_ones():
    rows = {r["reading"]: r for r in bandit_table(seeds=(0, 1))}
    assert "argmax, centred returns (S5)" in rows
    standardised = rows["argmax, standardised returns (S5)"]
    # Like centring, standardising gives the better-than-average pulls a positive G: the
    # best arm gains, and the argmax's lack of exploration stalls it far from 1.
    assert all(0.34 < p < 0.9 for p in standardised["best_arm_prob"])


@pytest.mark.parametrize("log_prob", ["p", "behaviour"])
def test_bandit_sampling_reading_learns_the_best_arm(log_prob):
    run = run_bandit(bandit_config(preference_action="sample", log_prob=log_prob), NEGATIVE_ARMS)
    assert (run.probs[:, 2] > 0.98).all()
