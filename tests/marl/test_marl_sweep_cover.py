"""sweep-cover (SPEC §4 revision 2): every point of the area passes within R_v of an agent on
one pass of the plan; the old sweep (lanes 2·R_v apart) leaves points unseen."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtsearch.algos.heuristics import (
    SweepPolicy,
    cover_half_spacing,
    cover_lanes,
    cover_plan,
    sweep_plan,
    turning_radius,
    waypoint_tolerance,
)
from mtsearch.algos.registry import get_algorithm
from mtsearch.config import START_MODES, EnvConfig
from mtsearch.env.generator import start_layout
from mtsearch.protocol import FINAL_STREAM, record_trajectory
from mtsearch.runs import RunSpec

CASES = [(n, start) for n in (1, 3, 5) for start in START_MODES]


def _one_pass(planner, n_agents: int, start: str):
    """The recorded positions [T+1, N, 2] of one pass of the plan, with the plan and config.

    p_d = 0: nothing is ever found, so the episode runs its full length and measures pure
    coverage. Its length is the longest agent's polyline (start, then its waypoints): a track
    cuts the corners, so it finishes its pass within that many steps (checked below).
    """
    cfg = EnvConfig(n_agents=n_agents, start=start, detection_prob=0.0)
    plans = planner(cfg)
    legs = [np.vstack([s, p]) for s, p in zip(start_layout(cfg), plans, strict=True)]
    steps = max(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum() for leg in legs)
    cfg = cfg.replace(max_steps=math.ceil(steps))
    trajectory = record_trajectory(SweepPolicy([cfg], planner), cfg, 0, FINAL_STREAM)
    return cfg, plans, trajectory["positions"]


def _unseen(cfg: EnvConfig, positions: np.ndarray) -> np.ndarray:
    """The points of a 1 m raster of the area that no recorded position came within R_v of."""
    xs, ys = np.arange(0, cfg.width + 1e-9), np.arange(0, cfg.height + 1e-9)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    seen = np.zeros(len(grid), dtype=bool)
    for p in positions.reshape(-1, 2):
        seen |= ((grid - p) ** 2).sum(1) <= cfg.detection_radius**2
    return grid[~seen]


def _lane_miss(plan: np.ndarray, track: np.ndarray) -> float:
    """Largest distance from a point of the plan's lanes to the agent's track."""
    worst = 0.0
    for a, b in zip(plan[0::2], plan[1::2], strict=True):
        lane = a + np.linspace(0.0, 1.0, 200)[:, None] * (b - a)
        worst = max(worst, np.sqrt(((lane[:, None] - track[None]) ** 2).sum(-1)).min(1).max())
    return float(worst)


def test_cover_geometry_follows_the_derivation():
    cfg = EnvConfig()  # R_v 14, V_R 1, yaw step 20°
    r_turn = 1 / (2 * math.sin(math.radians(10)))
    np.testing.assert_allclose(turning_radius(cfg), r_turn)
    tol = r_turn + 1
    np.testing.assert_allclose(waypoint_tolerance(cfg), tol)
    h = math.sqrt((14 - tol) ** 2 - r_turn**2)
    np.testing.assert_allclose(cover_half_spacing(cfg), h)
    np.testing.assert_allclose(h, 9.7024, atol=1e-4)
    # ceil(100 / 2h) = 6 lanes at (k + ½)·100/6: 16.67 apart (<= 2h), 8.33 from the edges
    np.testing.assert_allclose(cover_lanes(cfg), (np.arange(6) + 0.5) * 100 / 6)
    plans = cover_plan(cfg)
    assert [sorted(set(p[:, 0])) for p in plans] == [list(s) for s in np.split(cover_lanes(cfg), 3)]
    np.testing.assert_allclose(plans[0][:, 1], [r_turn, 100 - r_turn, 100 - r_turn, r_turn])
    with pytest.raises(ValueError, match="sweep-cover"):
        cover_plan(EnvConfig(detection_radius=6.0))


@pytest.mark.parametrize(("n_agents", "start"), CASES)
def test_sweep_cover_sees_every_point_of_the_area(n_agents, start):
    cfg, plans, pos = _one_pass(cover_plan, n_agents, start)
    tol = waypoint_tolerance(cfg)
    for i, plan in enumerate(plans):
        # The pass is complete: the agent came within tol of its last waypoint.
        assert np.hypot(*(pos[:, i] - plan[-1]).T).min() < tol, i
        # The derivation's premise: every point of its lanes is within tol of its track.
        assert _lane_miss(plan, pos[:, i]) < tol, i
    assert len(_unseen(cfg, pos)) == 0
    # The turns stay inside the area (lane ends R_turn from the edges).
    assert pos[..., 1].min() > 0 and pos[..., 1].max() < cfg.height
    assert pos[..., 0].min() > 0 and pos[..., 0].max() < cfg.width


@pytest.mark.parametrize(("n_agents", "start"), CASES)
def test_old_sweep_leaves_points_unseen(n_agents, start):
    cfg, _, pos = _one_pass(sweep_plan, n_agents, start)
    unseen = _unseen(cfg, pos)
    # Slivers between lanes and along the edges: lanes 2·R_v apart fit only a track with no
    # deviation, and the lanes end 2·R_turn short of the top and bottom edges.
    assert len(unseen) > 0


def test_sweep_cover_scores_the_protocols_without_training():
    env = EnvConfig(max_steps=400)
    specs = [
        RunSpec("sweep-cover", env, dict(checkpoints=2, final_episodes=3), seed=s) for s in (0, 1)
    ]
    results = list(get_algorithm("sweep-cover").train(specs))
    assert [r.spec for r in results] == specs
    for r in results:
        assert r.weights == {}
        assert r.metrics["paper"]["n_episodes"] == 2 and r.metrics["final"]["n_episodes"] == 3
        # Every target is passed within R_v long before T_max: nothing escapes p_d = 0.9 for
        # the many steps it stays in range.
        assert r.final_episodes["success"].all()
