"""Fig. 16's claim, measured: the improved REINFORCE's search trajectory is the most concise.

The paper judges it by eye: the other algorithms make "invalid searches in the middle and late
iterations". We read an invalid search as an agent step whose detection disk senses no ground
that no agent has sensed earlier in the episode, and measure the share of such steps in each
run's recorded trajectory (the replay of its best final-protocol episode, the kind of episode
Fig. 16 draws). The claim then holds when every other Table 5 algorithm has a larger share.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.config import EnvConfig
from mtsearch.experiments import bands
from mtsearch.experiments.grids import BASELINES, REINFORCE
from mtsearch.metrics import bootstrap_ci
from mtsearch.paper import Claim

CLAIM_ID = "5.4-trajectory-most-concise"
GROUP = "trajectory"  # the cell-statistics group beside the protocols
METRIC = "invalid_share"
RASTER_M = 1.0  # ground cell side (m): the agents' speed, so any step reaches new cell centres


def _box(radius_cells: float) -> np.ndarray:
    """Cell offsets around a position's cell that can hold a centre within the radius."""
    r = int(np.ceil(radius_cells)) + 1
    dx, dy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    return np.stack([dx.ravel(), dy.ravel()], axis=1)


def invalid_share(trajectory: Mapping[str, np.ndarray], env: EnvConfig) -> float:
    """Share of agent steps that sense no new ground (NaN for an empty trajectory).

    Ground is rastered into RASTER_M cells; a position senses the cells whose centre lies within
    the detection radius. The start positions are sensed first; within a step agents count in
    index order, so two agents sensing the same new ground make one valid step and one invalid.
    """
    positions = np.asarray(trajectory.get("positions", np.zeros((0, 0, 2))), dtype=np.float64)
    if positions.ndim != 3 or positions.shape[0] < 2:
        return float("nan")
    nx, ny = int(np.ceil(env.width / RASTER_M)), int(np.ceil(env.height / RASTER_M))
    seen = np.zeros((nx, ny), dtype=bool)
    box = _box(env.detection_radius / RASTER_M)
    radius2 = (env.detection_radius / RASTER_M) ** 2

    def sense(p: np.ndarray) -> bool:
        p = p / RASTER_M
        cells = np.floor(p).astype(np.int64) + box
        near = ((cells + 0.5 - p) ** 2).sum(axis=1) <= radius2  # within R_v, as detection
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        cx, cy = cells[near & inside].T
        new = bool((~seen[cx, cy]).any())
        seen[cx, cy] = True
        return new

    for p in positions[0]:
        sense(p)
    invalid = sum(not sense(p) for step in positions[1:] for p in step)
    return invalid / float((positions.shape[0] - 1) * positions.shape[1])


def trajectory_stats(runs: Sequence[Any]) -> dict[str, dict[str, Any]]:
    """{METRIC: mean over runs, percentile bootstrap CI over them, per-run values}."""
    per_seed = [invalid_share(r.trajectory, r.spec.env) for r in runs]
    finite = [v for v in per_seed if np.isfinite(v)]
    if not finite:
        return {}
    mean, lo, hi = bootstrap_ci(finite, method="seeds")
    return {
        METRIC: {
            "mean": float(mean),
            "lo_seeds": float(lo),
            "hi_seeds": float(hi),
            "per_seed": per_seed,
        }
    }


def concise_check(claim: Claim, lookup: bands.Lookup) -> bands.Check:
    """The paper's claim judged by the ordering rule on invalid_share: each other Table 5
    algorithm's share minus REINFORCE's must be > 0."""
    measured = dataclasses.replace(
        claim,
        kind="greater",
        metric=METRIC,
        pairs=tuple(({"algo": a}, {"algo": REINFORCE}) for a in BASELINES),
    )
    check = bands.check_claim(measured, lookup)
    return dataclasses.replace(
        check,
        kind=claim.kind,
        detail=f"{check.detail} (ours: share of agent steps sensing no new ground, {METRIC})",
    )


def concise_markdown(cells: Sequence[Mapping[str, Any]]) -> str:
    """Each algorithm's invalid-step share, mean over its runs' recorded trajectories."""
    lines = [
        f"| algo | {METRIC}, mean over runs [95 % CI] | runs |",
        "|---|---|---|",
    ]
    for c in cells:
        stat = c.get(GROUP, {}).get(METRIC)
        if stat is None:
            continue
        lines.append(
            f"| {c['where'].get('algo')} | {stat['mean']:.3f} "
            f"[{stat['lo_seeds']:.3f}, {stat['hi_seeds']:.3f}] | {len(stat['per_seed'])} |"
        )
    return "\n".join(lines)
