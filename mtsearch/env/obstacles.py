"""SPEC §7's circular obstacles: their placement each episode, the test of a point inside one,
and targets kept out of them (the agents' obstacle sensor is kernels.observe_obstacles).

Inside means strictly closer than R_O to a centre: a point on a rim is outside, so a point on
an area's edge never lies inside an obstacle (centres are at least R_O from the walls).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtsearch.rng import seed_stream, uniform

MAX_DRAWS = 1000  # SPEC §7: draws per obstacle before its placement is given up
MAX_RESTARTS = 1000  # an episode's layout starts over at most this often before it fails
# Stream of the config check's trial placement, apart from every episode and layout stream.
CHECK_STREAM = 3 << 61
# A point put on a rim lands a hair outside it, whatever the rounding of its coordinates.
OUTSIDE = 1.0 + 1e-12


@njit(cache=True, error_model="numpy")
def place(rng, width, height, radius, gap, starts, clearance, out):
    """Centres out[K, 2] drawn uniformly at least R_O from the walls, 2·R_O + gap apart and
    `clearance` (R_O + D_a) from every start, each in at most MAX_DRAWS draws (x then y);
    False when one is not placed."""
    apart2 = (2.0 * radius + gap) * (2.0 * radius + gap)
    clear2 = clearance * clearance
    for k in range(out.shape[0]):
        placed = False
        for _ in range(MAX_DRAWS):
            x = radius + uniform(rng) * (width - 2.0 * radius)
            y = radius + uniform(rng) * (height - 2.0 * radius)
            ok = True
            for a in range(starts.shape[0]):
                dx = x - starts[a, 0]
                dy = y - starts[a, 1]
                ok = ok and dx * dx + dy * dy >= clear2
            for q in range(k):
                dx = x - out[q, 0]
                dy = y - out[q, 1]
                ok = ok and dx * dx + dy * dy >= apart2
            if ok:
                out[k, 0] = x
                out[k, 1] = y
                placed = True
                break
        if not placed:
            return False
    return True


@njit(cache=True, error_model="numpy")
def place_episode(rng, width, height, radius, gap, starts, clearance, out):
    """An episode's obstacles: `place` again from the first obstacle until it succeeds (the
    config check has placed this layout once, so each try has a fair chance)."""
    for _ in range(MAX_RESTARTS):
        if place(rng, width, height, radius, gap, starts, clearance, out):
            return
    raise ValueError("obstacles: no placement after MAX_RESTARTS layouts (see EnvConfig)")


def placeable(config) -> bool:
    """Whether the config check's trial stream places config's obstacles (SPEC §7)."""
    from mtsearch.config import start_positions

    rng = np.empty(4, dtype=np.uint64)
    seed_stream(rng, np.uint64(0), np.uint64(CHECK_STREAM))
    starts = np.asarray(start_positions(config), dtype=np.float64).reshape(-1, 2)
    out = np.empty((config.n_obstacles, 2))
    r = float(config.obstacle_radius)
    clearance = r + float(config.avoidance_distance)
    return bool(
        place(rng, config.width, config.height, r, config.obstacle_gap, starts, clearance, out)
    )


@njit(cache=True, error_model="numpy", inline="always")
def inside(x, y, obstacles, b, radius2):
    """Index of env b's obstacle (of obstacles [B, K, 2]) that holds (x, y) strictly inside,
    -1 for none."""
    for k in range(obstacles.shape[1]):
        dx = x - obstacles[b, k, 0]
        dy = y - obstacles[b, k, 1]
        if dx * dx + dy * dy < radius2:
            return k
    return -1


@njit(cache=True, error_model="numpy")
def keep_out(rng, redraw, obstacles, b, radius, width, height, targets):
    """Targets outside env b's obstacles (SPEC §7): a uniform layout redraws a target inside
    one (x then y, until outside), any other layout puts it on the rim, along the ray from the
    centre, so the fixed and jittered layouts stay where they were drawn."""
    r2 = radius * radius
    for j in range(targets.shape[0]):
        k = inside(targets[j, 0], targets[j, 1], obstacles, b, r2)
        while k >= 0 and redraw:
            targets[j, 0] = uniform(rng) * width
            targets[j, 1] = uniform(rng) * height
            k = inside(targets[j, 0], targets[j, 1], obstacles, b, r2)
        if k >= 0:
            dx = targets[j, 0] - obstacles[b, k, 0]
            dy = targets[j, 1] - obstacles[b, k, 1]
            d = math.sqrt(dx * dx + dy * dy)
            ux, uy = (dx / d, dy / d) if d > 0.0 else (1.0, 0.0)
            targets[j, 0] = obstacles[b, k, 0] + radius * OUTSIDE * ux
            targets[j, 1] = obstacles[b, k, 1] + radius * OUTSIDE * uy


@njit(cache=True, error_model="numpy", inline="always")
def bounce(x, y, vx, vy, obstacles, b, radius):
    """A moving target of env b that ended inside an obstacle, mirrored back out across the
    rim along the ray from the centre, its velocity's normal component flipped (SPEC §7)."""
    k = inside(x, y, obstacles, b, radius * radius)
    if k < 0:
        return x, y, vx, vy
    dx = x - obstacles[b, k, 0]
    dy = y - obstacles[b, k, 1]
    d = math.sqrt(dx * dx + dy * dy)
    if d == 0.0:
        return x, y, vx, vy
    nx = dx / d
    ny = dy / d
    out = (2.0 * radius - d) * OUTSIDE
    vn = vx * nx + vy * ny
    return (
        obstacles[b, k, 0] + out * nx,
        obstacles[b, k, 1] + out * ny,
        vx - 2.0 * vn * nx,
        vy - 2.0 * vn * ny,
    )
