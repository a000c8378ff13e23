"""random and sweep references: uniform actions; lanes 2·R_v apart that stay in the area."""

from __future__ import annotations

import math

import numpy as np

from mtsearch.algos.heuristics import (
    RandomPolicy,
    SweepPolicy,
    sweep_lanes,
    sweep_plan,
    turning_radius,
)
from mtsearch.config import EnvConfig
from mtsearch.env import BatchedSearchEnv


def test_random_policy_is_uniform_and_per_run_deterministic():
    cfgs = [EnvConfig(), EnvConfig()]
    pol = RandomPolicy(cfgs, [0, 1])
    pol.reset(np.array([0, 1]))
    obs = np.zeros((2, 3, 12))
    draws = np.stack([pol.act(obs, np.ones(2, bool)) for _ in range(4000)])
    freq = np.bincount(draws.ravel(), minlength=3) / draws.size
    np.testing.assert_allclose(freq, [1 / 3] * 3, atol=0.015)
    again = RandomPolicy(cfgs, [0, 1])
    again.reset(np.array([0, 1]))
    np.testing.assert_array_equal(again.act(obs, np.ones(2, bool)), draws[0])
    assert not np.array_equal(draws[:, 0], draws[:, 1])  # runs draw from different streams


def test_sweep_lanes_are_two_detection_radii_apart_and_split_between_agents():
    cfg = EnvConfig()  # 100 × 100, R_v = 14, 3 agents
    np.testing.assert_allclose(sweep_lanes(cfg), [14, 42, 70, 86])  # 86 = 100 − 14 closes the gap
    plans = sweep_plan(cfg)
    assert [sorted(set(p[:, 0])) for p in plans] == [[14, 42], [70], [86]]
    lo = 2 * 1.0 / (2 * math.sin(math.radians(10.0)))  # two turning radii at 20°/step, V_R = 1
    np.testing.assert_allclose(turning_radius(cfg), lo / 2)
    hi = 100 - lo
    np.testing.assert_allclose(plans[0], [[14, lo], [14, hi], [42, hi], [42, lo]])


def test_sweep_stays_inside_the_area_turns_within_the_yaw_limit_and_covers_every_lane():
    cfg = EnvConfig(detection_prob=0.0, max_steps=400)  # nothing is found: a full episode
    env = BatchedSearchEnv(cfg, num_envs=2, seed=[0, 1])
    pol = SweepPolicy([cfg, cfg])
    obs = env.reset()
    pol.reset(np.array([0, 1]))
    pos, head = [env.agent_pos.copy()], [env.heading.copy()]
    boundary = []
    while not env.done.all():
        obs, _, _, _, info = env.step(pol.act(obs, ~env.done))
        boundary.append(info["reward_components"]["boundary"].copy())
        pos.append(env.agent_pos.copy())
        head.append(env.heading.copy())
    pos, head = np.stack(pos), np.stack(head)  # [T+1, B, N, 2], [T+1, B, N]
    assert np.all(np.stack(boundary) == 0.0)
    assert pos[..., 0].min() > 0 and pos[..., 0].max() < cfg.width
    assert pos[..., 1].min() > 0 and pos[..., 1].max() < cfg.height
    turn = np.abs(np.angle(np.exp(1j * np.diff(head, axis=0))))
    assert turn.max() <= cfg.max_yaw + 1e-9
    y_lo = 2 * turning_radius(cfg)
    y_hi = cfg.height - y_lo
    for b in range(2):
        for lane in sweep_lanes(cfg):
            near = np.abs(pos[:, b, :, 0] - lane) < 2.0
            ys = pos[:, b, :, 1][near]
            # Each lane is swept end to end (within one turning radius of its ends).
            assert ys.min() < y_lo + 4 and ys.max() > y_hi - 4, (b, lane)
    # Detection coverage: every grid point between the lane ends, edge to edge in x, came
    # within R_v (+1 for the discrete turns) of an agent.
    ys = np.arange(y_lo, y_hi, 2.0)
    grid = np.stack(np.meshgrid(np.arange(1, 100, 2.0), ys), -1).reshape(-1, 2)
    visited = pos[:, 0].reshape(-1, 2)
    d2 = ((grid[:, None, :] - visited[None, :, :]) ** 2).sum(-1).min(1)
    assert math.sqrt(d2.max()) <= cfg.detection_radius + 1.0
