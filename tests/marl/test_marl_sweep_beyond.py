"""SPEC §7's references: sweep-cycle flies sweep-cover's lanes in a cycle until T_max, and both
sweeps go around obstacles along the circle at R_O + R_s without touching one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtsearch.algos import detour
from mtsearch.algos.heuristics import SweepPolicy, cover_plan
from mtsearch.algos.registry import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.protocol import FINAL_STREAM, run_episodes
from mtsearch.runs import RunSpec


def _fly(cfg, policy, steps, env=None):
    """Positions [T + 1, B, N, 2] of the policy's agents (nothing found: p_d = 0 unless set)."""
    env = env or BatchedSearchEnv(cfg, 1, seed=0)
    obs = env.reset()
    policy.reset(np.zeros(env.num_envs, dtype=np.int64))
    track = [np.array(env.agent_pos)]
    for _ in range(steps):
        obs, *_ = env.step(policy.act(obs, ~np.asarray(env.done)))
        track.append(np.array(env.agent_pos))
    return np.stack(track)


@pytest.mark.parametrize(("cyclic", "after_last"), [(True, 0), (False, -2)])
def test_after_its_last_waypoint_sweep_cycle_starts_again_and_sweep_cover_turns_back(
    cyclic, after_last
):
    cfg = EnvConfig(detection_prob=0.0, max_steps=400)
    policy = SweepPolicy([cfg], cover_plan, cyclic=cyclic)
    env = BatchedSearchEnv(cfg, 1, seed=0)
    obs = env.reset()
    policy.reset(np.zeros(1, dtype=np.int64))
    order = [0]
    for _ in range(400):
        obs, *_ = env.step(policy.act(obs, ~np.asarray(env.done)))
        if policy._idx[0, 0] != order[-1]:
            order.append(int(policy._idx[0, 0]))
    n = len(cover_plan(cfg)[0])
    k = order.index(n - 1)  # the first pass ends here (~210-240 steps)
    assert order[: k + 1] == list(range(n))
    assert order[k + 1] == after_last % n


def test_sweep_cycle_keeps_finding_targets_that_moved_after_its_first_pass():
    """Targets put back unfound anywhere after one pass are all found on the next (p_d = 1):
    the cycle covers the whole area again."""
    cfg = EnvConfig(detection_prob=1.0, n_targets=40, max_steps=700)
    env = BatchedSearchEnv(cfg, 1, seed=3)
    policy = SweepPolicy([cfg], cover_plan, cyclic=True)
    obs = env.reset()
    policy.reset(np.zeros(1, dtype=np.int64))
    for _ in range(260):  # one pass (~210-240 steps)
        obs, *_ = env.step(policy.act(obs, ~np.asarray(env.done)))
    grid = np.stack(np.meshgrid(np.linspace(3, 97, 8), np.linspace(3, 97, 5)), -1).reshape(-1, 2)
    obs = env.set_state(target_pos=grid, found=np.zeros(40, bool), t=int(env.t[0]))
    for _ in range(260):
        obs, *_ = env.step(policy.act(obs, ~np.asarray(env.done)))
    assert env.found[0].all()


@pytest.mark.parametrize("algo", ["sweep-cover", "sweep-cycle"])
@pytest.mark.parametrize("n_obstacles", [4, 8])
def test_sweeps_never_touch_an_obstacle(algo, n_obstacles):
    cfg = EnvConfig(n_obstacles=n_obstacles, detection_prob=0.0)
    env = BatchedSearchEnv(cfg, 24, seed=7, stream=FINAL_STREAM)
    policy = SweepPolicy([cfg], cover_plan, cyclic=algo == "sweep-cycle")
    track = _fly(cfg, policy, cfg.max_steps, env)
    assert (np.asarray(env.contacts) == 0).all()
    d = np.linalg.norm(track[:, :, :, None] - np.asarray(env.obstacles)[None, :, None], axis=-1)
    assert d.min() >= cfg.obstacle_radius
    # They still sweep: most of the area passes within R_v of an agent.
    assert track[..., 1].max() > 90 and track[..., 1].min() < 10


def test_a_sweep_detours_along_the_circle_at_r_o_plus_r_s():
    """An obstacle on agent 0's first lane: the agent goes around it, closest near R_O + R_s."""
    cfg = EnvConfig(n_agents=1, n_obstacles=1, detection_prob=0.0, max_steps=150)
    lane_x = cover_plan(cfg)[0][0][0]
    env = BatchedSearchEnv(cfg, 1, seed=0)
    env.reset()
    env.set_state(obstacles=[[lane_x, 50.0]])
    policy = SweepPolicy([cfg], cover_plan)
    obs = env.observe()
    policy.reset(np.zeros(1, dtype=np.int64))
    track = []
    for _ in range(150):
        obs, *_ = env.step(policy.act(obs, ~np.asarray(env.done)))
        track.append(np.array(env.agent_pos[0, 0]))
    d = np.linalg.norm(np.array(track) - (lane_x, 50.0), axis=1)
    r = detour.detour_radius(cfg)
    assert r == 7.5 + 1.0
    assert cfg.obstacle_radius < d.min() <= r + 0.5
    assert np.array(track)[:, 1].max() > 70  # past the obstacle, on up the lane
    assert env.contacts[0] == 0


def test_detour_geometry():
    cfg = EnvConfig(n_obstacles=1)
    centre = (50.0, 50.0)
    # A waypoint inside the circle moves out along its ray to R_O + R_s + tol.
    w = detour.clear_waypoint(cfg, centre, (50.0, 45.0), 2.0)
    np.testing.assert_allclose(w, (50.0, 50.0 - 10.5))
    assert detour.clear_waypoint(cfg, (50.0, 7.5), (50.0, 3.0), 2.0) is None  # against a wall
    assert detour.blocks(cfg, (50.0, 30.0), (50.0, 70.0), centre)
    assert not detour.blocks(cfg, (40.0, 30.0), (40.0, 70.0), centre)  # 10 > 8.5 away
    # Pass on the side the waypoint lies: left of the line to the centre is +1.
    assert detour.side((50.0, 30.0), (45.0, 70.0), centre) == 1
    assert detour.side((50.0, 30.0), (55.0, 70.0), centre) == -1
    # From afar along the tangent: sin(off) = R / d.
    b = detour.detour_bearing(cfg, (50.0, 33.0), centre, 1)
    assert b == pytest.approx(math.pi / 2 + math.asin(8.5 / 17.0))
    # The sensor reading gives the centre back.
    sensor = ((15.0 - 7.5) / 14.0, 0.0, 1.0)  # 15 to the left of an agent heading east
    np.testing.assert_allclose(detour.seen_centre(cfg, 50.0, 35.0, 0.0, sensor), centre)


def test_facing_an_obstacle_close_up_no_action_is_safe_until_it_turns():
    cfg = EnvConfig(n_obstacles=1)
    centre = (50.0, 50.0)
    assert detour.safe_actions(cfg, 50.0, 42.2, math.pi / 2, centre) == [False] * 3
    assert detour.safe_actions(cfg, 50.0, 30.0, math.pi / 2, centre) == [True] * 3
    # Heading straight in from 10: a straight move leaves 9, whence the tightest turn (radius
    # ρ = V_R / (2 sin 10°)) comes within sqrt(9² + ρ²) - ρ = 6.6 < R_O; turning now comes
    # within sqrt(10² + ρ²) - ρ = 7.53 > R_O.
    rho = 1.0 / (2 * math.sin(math.radians(10)))
    assert math.hypot(9.0, rho) - rho < 7.5 < math.hypot(10.0, rho) - rho
    assert detour.safe_actions(cfg, 50.0, 40.0, math.pi / 2, centre) == [False, True, True]


def test_sweep_cycle_scores_the_protocols_and_records_contacts():
    env = EnvConfig(target_motion="random_walk", n_obstacles=4)
    specs = [RunSpec("sweep-cycle", env, dict(checkpoints=2, final_episodes=3), seed=0)]
    (result,) = get_algorithm("sweep-cycle").train(specs)
    assert result.final_episodes["obstacle_contacts"].shape == (3,)
    assert (result.final_episodes["obstacle_contacts"] == 0).all()
    assert "avg_contacts" in result.metrics["final"] and "avg_last_find" in result.metrics["paper"]


def test_paper_task_records_no_beyond_keys_and_beyond_task_does():
    policy = SweepPolicy([EnvConfig()], cover_plan)
    plain = run_episodes(policy, [EnvConfig()], [0], FINAL_STREAM, 2)
    assert "obstacle_contacts" not in plain and "last_find_step" not in plain
    cfg = EnvConfig(target_motion="drift")
    moving = run_episodes(SweepPolicy([cfg], cover_plan), [cfg], [0], FINAL_STREAM, 2)
    # The last find is the largest found step; an episode that finds all ends on it.
    done = moving["success"][0]
    np.testing.assert_array_equal(moving["last_find_step"][0][done], moving["length"][0][done])
    assert (moving["obstacle_contacts"] == 0).all()
