"""Evaluation protocols: stream layout, batching invariance, summaries, trajectories."""

import numpy as np
import pytest

from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.protocol import (
    best_episode,
    checkpoint_episodes,
    record_trajectory,
    run_episodes,
)

ENV = EnvConfig(n_targets=4, max_steps=40)


class Zigzag:
    """A deterministic policy of the observation: straight on odor, else turn by the clock."""

    def reset(self, runs):
        self.runs = np.asarray(runs)

    def act(self, obs, active):
        odor, t = obs[:, :, -3], obs[:, :, -1]
        turn = np.where((t * 400).astype(int) % 7 < 3, 1, 2)
        return np.where(odor > 0, 0, turn)


def _reference(config, seed, stream):
    """One episode played directly on a single env with key (seed, stream)."""
    env = BatchedSearchEnv(config, num_envs=1, seed=seed, stream=stream)
    obs = env.reset()
    pol = Zigzag()
    pol.reset(np.array([0]))
    total = 0.0
    while not env.done[0]:
        obs, r, *_ = env.step(pol.act(obs, ~env.done))
        total += r[0]
    return int(env.found[0].sum()), total, int(env.t[0])


def test_checkpoint_schedule():
    assert checkpoint_episodes(10000, 51).tolist() == list(range(0, 10001, 200))
    assert checkpoint_episodes(5, 3).tolist() == [0, 2, 5]
    with pytest.raises(ValueError, match="episodes"):
        checkpoint_episodes(3, 5)


@pytest.mark.parametrize("batch", [1, 3, 8])
def test_episodes_do_not_depend_on_batching(batch):
    res = run_episodes(Zigzag(), [ENV], [7], 100, 8, batch=batch)
    for j in range(8):
        found, reward, length = _reference(ENV, 7, 100 + j)
        assert res["targets_found"][0, j] == found
        assert res["reward"][0, j] == pytest.approx(reward, abs=1e-9)
        assert res["length"][0, j] == length
    assert res["success"].dtype == bool and res["targets_found"].dtype == np.int64


def test_one_episode_per_run_batched_over_runs():
    configs = [ENV, ENV.replace(start="centralized"), ENV.replace(target_mode=1)]
    res = run_episodes(Zigzag(), configs, [1, 2, 3], 55, 1)
    for k, (cfg, seed) in enumerate(zip(configs, [1, 2, 3], strict=True)):
        found, reward, length = _reference(cfg, seed, 55)
        assert (res["targets_found"][k, 0], res["length"][k, 0]) == (found, length)
        assert res["reward"][k, 0] == pytest.approx(reward, abs=1e-9)


def test_discovery_step_and_success():
    easy = ENV.replace(n_targets=1, target_mode=2, fixed_targets=((50.0, 12.0),), n_agents=1)
    res = run_episodes(Zigzag(), [easy], [0], 0, 2)
    # The target is within R_v = 14 of the start (50, 5), so it is found in the first steps
    # (p_d = 0.9 per step); a lone target's discovery ends the episode on that step.
    assert res["success"].all()
    assert (res["discovery_step"] == res["length"]).all()
    far = ENV.replace(n_targets=1, target_mode=2, fixed_targets=((99.0, 99.0),), max_steps=5)
    res = run_episodes(Zigzag(), [far], [0], 0, 2)
    assert np.isnan(res["discovery_step"]).all() and (res["targets_found"] == 0).all()


def test_trajectory_replays_the_episode():
    res = run_episodes(Zigzag(), [ENV], [4], 300, 5)
    j = best_episode({k: v[0] for k, v in res.items()})
    traj = record_trajectory(Zigzag(), ENV, 4, 300 + j)
    assert traj["reward"].sum() == pytest.approx(res["reward"][0, j], abs=1e-9)
    assert len(traj["actions"]) == res["length"][0, j]
    assert (traj["found_step"] >= 0).sum() == res["targets_found"][0, j]
    assert traj["positions"].shape == (res["length"][0, j] + 1, ENV.n_agents, 2)
    np.testing.assert_allclose(traj["positions"][0, :, 1], ENV.start_y)


def test_best_episode_order():
    eps = {"targets_found": np.array([2, 5, 5, 1]), "reward": np.array([9.0, 1.0, 3.0, 50.0])}
    assert best_episode(eps) == 2


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="seeds"):
        run_episodes(Zigzag(), [ENV, ENV], [1], 0, 1)
    with pytest.raises(ValueError, match="n_episodes"):
        run_episodes(Zigzag(), [ENV], [1], 0, 0)
