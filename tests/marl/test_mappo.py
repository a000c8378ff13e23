"""MAPPO: config checks, GAE, a known answer on the QMIX paper's two-step game, and resume."""

import numpy as np
import pytest
import torch

from mtsearch.algos.mappo import ValueNorm, gae
from mtsearch.algos.mappo_config import MappoConfig
from mtsearch.algos.partial import partial_path
from mtsearch.algos.registry import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec
from tests.resume_checks import Kill, assert_same_run, kill_after, train_by_spec


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("ppo_epoch", 0),
        ("clip_param", 0.0),
        ("gae_lambda", 1.5),
        ("game", "chess"),
        ("matmul_precision", "float16"),
        ("episodes", 45),  # not a multiple of rollout_threads (10)
    ],
)
def test_config_rejects_a_bad_field_by_name(field, value):
    with pytest.raises(ValueError, match=rf"MappoConfig\.{field} = "):
        MappoConfig(**{field: value})


def test_config_round_trips_and_rejects_unknown_keys():
    cfg = MappoConfig(episodes=40, rollout_threads=4, lr=1e-3, checkpoints=5)
    assert MappoConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown key"):
        MappoConfig.from_dict({"learning_rate": 1e-3})


def test_gae_matches_the_recursion_by_hand():
    rng = np.random.default_rng(0)
    t_max, gamma, lam = 6, 0.9, 0.8
    rewards = rng.normal(size=(1, t_max, 1))
    values = rng.normal(size=(1, t_max, 1))
    valid = np.zeros((1, t_max, 1))
    valid[0, :4] = 1.0  # the episode ends after step 3: V after it is 0
    adv = gae(
        *(torch.tensor(a, dtype=torch.float64) for a in (rewards, values, valid)),
        torch.tensor([gamma], dtype=torch.float64),
        lam,
    )
    want, last = np.zeros(t_max), 0.0
    for t in range(3, -1, -1):
        v_next = values[0, t + 1, 0] if t < 3 else 0.0
        last = rewards[0, t, 0] + gamma * v_next - values[0, t, 0] + gamma * lam * last
        want[t] = last
    np.testing.assert_allclose(adv[0, :, 0].numpy(), want, rtol=1e-12)


def test_value_norm_tracks_each_run_on_its_own():
    vn = ValueNorm(2, "cpu")
    returns = torch.tensor([[1.0, 3.0], [10.0, 30.0]])
    vn.update(returns, torch.ones(2, 2))
    # After one update the debiased statistics are the batch's own: mean 2 / 20, std 1 / 10.
    np.testing.assert_allclose(vn.normalize(returns).numpy(), [[-1, 1], [-1, 1]], rtol=1e-3)
    np.testing.assert_allclose(vn.denormalize(vn.normalize(returns)).numpy(), returns, rtol=1e-5)


def test_mappo_reaches_the_optimum_of_the_two_step_game():
    """Known answer (QMIX paper, Fig. 4): the optimal return is 8 (state 2B, both agents
    action 1); the safe 2A pays 7. A centralised critic sees the joint payoff, so MAPPO's
    agents learn the coordinated 8."""
    cfg = {
        "game": "two-step",
        "episodes": 640,
        "rollout_threads": 8,
        "checkpoints": 2,
        "final_episodes": 1,
    }
    specs = [RunSpec("mappo", EnvConfig(), cfg, seed=s) for s in range(5)]
    returns = np.array([r.final_episodes["reward"][0] for r in get_algorithm("mappo").train(specs)])
    assert (returns == 8.0).sum() >= 4, returns  # observed 5/5 (8/8 over seeds 0-7)


# Resume: a small search case, both the env stream and the action draws matter.
ENV = EnvConfig(n_agents=2, n_targets=2, max_steps=40)
BUDGET = {"episodes": 40, "rollout_threads": 4, "checkpoints": 5, "final_episodes": 3}
SPECS = [
    RunSpec("mappo", ENV, BUDGET, 3),
    RunSpec("mappo", ENV.replace(start="centralized"), BUDGET, 4),
]
EVERY = 12  # saves after 12, 24 and 36 episodes (batches of 4)


def _train(specs, folder, progress=None):
    return train_by_spec(specs, folder, progress, EVERY)


@pytest.fixture(scope="module")
def straight():
    return train_by_spec(SPECS)


def test_killed_population_resumes_bit_for_bit(tmp_path, straight):
    folder = tmp_path / "partial"
    with pytest.raises(Kill):
        _train(SPECS, folder, kill_after(7))  # 7 batches of 4 episodes: killed after 28
    path = partial_path(folder, [s.key for s in SPECS])
    with np.load(path) as data:
        assert '"episode": 24' in str(data["__meta__"])  # the last write before the kill
    seen = []
    resumed = _train(SPECS[::-1], folder, seen.append)
    assert seen[0] == 2 * 24 and sum(seen) == 2 * 40
    for spec in SPECS:
        assert_same_run(straight[spec], resumed[spec])


def test_kill_after_training_skips_training(tmp_path, straight):
    folder = tmp_path / "partial"
    gen = get_algorithm("mappo").train(SPECS, checkpoint_dir=folder)
    next(gen)  # trained, first run's final protocol done; then killed
    gen.close()
    seen = []
    resumed = _train(SPECS, folder, seen.append)
    assert seen == [2 * 40]
    for spec in SPECS:
        assert_same_run(straight[spec], resumed[spec])
