"""SPEC §7 through the PettingZoo face and the viewer: the obstacle sensor in the spaces,
contacts in the infos, obstacles drawn grey, moving targets' tracks in trajectories and GIFs."""

import matplotlib.pyplot as plt
import numpy as np
from pettingzoo.test import parallel_api_test

from mtsearch import EnvConfig
from mtsearch.algos.heuristics import RandomPolicy
from mtsearch.env import parallel_env, viewer
from mtsearch.experiments.plots import episode_gif
from mtsearch.protocol import FINAL_STREAM, record_trajectory

BEYOND = EnvConfig(target_motion="random_walk", n_obstacles=4, max_steps=60)


def _grey(frame):
    r, g, b = (frame[..., k].astype(int) for k in range(3))
    return (abs(r - 153) < 6) & (abs(g - 153) < 6) & (abs(b - 153) < 6)


def test_parallel_api_test_passes_with_moving_targets_and_obstacles():
    parallel_api_test(parallel_env(BEYOND), num_cycles=100)


def test_spaces_grow_by_the_obstacle_sensor_and_infos_count_contacts():
    env = parallel_env(BEYOND)
    obs, infos = env.reset(seed=1)
    assert env.observation_space("agent_0").shape == (2 * 3 + 6 + 3,)
    assert env.state_space.shape == (4 * 3 + 3 * 15 + 1 + 3 * 4,)
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert infos["agent_0"]["obstacle_contacts"] == 0
    plain = parallel_env(EnvConfig())
    assert "obstacle_contacts" not in plain.reset()[1]["agent_0"]
    rng = np.random.default_rng(0)
    for _ in range(60):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step({a: int(rng.integers(3)) for a in env.agents})
        assert infos["agent_0"]["obstacle_contacts"] == int(env.batched.contacts[0])


def test_render_frame_draws_obstacles_grey():
    cfg = EnvConfig(n_obstacles=1)
    agents = np.array([[10.0, 10.0], [50.0, 10.0], [90.0, 10.0]])
    targets = np.full((15, 2), 90.0)
    bare = viewer.render_frame(cfg, agents, targets)
    drawn = viewer.render_frame(cfg, agents, targets, obstacles=np.array([[50.0, 50.0]]))
    # A disc of radius 7.5 on a ~300-pixel axis of 100 units: ~1 500 grey pixels (the axis
    # text has a few antialiased ones of its own).
    assert _grey(drawn).sum() - _grey(bare).sum() > 1000


def test_rgb_array_render_shows_obstacles_and_target_tracks():
    env = parallel_env(BEYOND, render_mode="rgb_array")
    env.reset(seed=2)
    for _ in range(5):
        env.step({a: 0 for a in env.agents})
    frame = env.render()
    bare = parallel_env(EnvConfig(max_steps=60), render_mode="rgb_array")
    bare.reset(seed=2)
    assert frame.dtype == np.uint8 and _grey(frame).sum() - _grey(bare.render()).sum() > 4000


def test_recorded_trajectory_keeps_target_tracks_and_obstacles_and_the_gif_draws_them(tmp_path):
    traj = record_trajectory(RandomPolicy([BEYOND], [0]), BEYOND, 0, FINAL_STREAM)
    steps = len(traj["positions"])
    assert traj["target_positions"].shape == (steps, 15, 2)
    assert traj["obstacles"].shape == (4, 2) and float(traj["obstacle_radius"]) == 7.5
    np.testing.assert_array_equal(traj["target_positions"][-1], traj["targets"])
    assert not np.array_equal(traj["target_positions"][0], traj["target_positions"][-1])
    path = episode_gif(traj, tmp_path / "moving.gif", frames=5)
    assert path.stat().st_size > 1000
    plain = record_trajectory(RandomPolicy([EnvConfig()], [0]), EnvConfig(max_steps=5), 0, 0)
    assert "target_positions" not in plain and "obstacles" not in plain


def test_random_episode_plot_with_obstacles_and_tracks(tmp_path):
    ep = viewer.random_episode(BEYOND, seed=3)
    assert ep["target_positions"].shape == (len(ep["positions"]), 15, 2)
    fig, ax = plt.subplots()
    viewer.plot_trajectory(ax, BEYOND, ep)
    assert viewer.save_figure(fig, tmp_path, "beyond").stat().st_size > 1000
    plt.close("all")
