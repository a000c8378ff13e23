"""SPEC §7's moving targets: the drift velocities drawn at reset and one step of every live
target of an env (random walk, drift or evasive); found targets stop.

Draws of a step, for each live target in increasing index order: one Box-Muller pair (two
uniforms) for the walk's velocity noise under random_walk and evasive; none under drift.
"""

from __future__ import annotations

import math

from numba import njit

from mtsearch.env.obstacles import bounce
from mtsearch.rng import normal_pair, uniform

MOTION_CODES = {"static": 0, "random_walk": 1, "drift": 2, "evasive": 3}
RANDOM_WALK = 1
DRIFT = 2
EVASIVE = 3


@njit(cache=True, error_model="numpy")
def drift_velocities(rng, cx, cy, spread, scale_lo, scale_hi, vel):
    """Each target's drift velocity (SPEC §7, DSSE): the mean of the current c and a copy of c
    turned by U(-spread, spread) and scaled by U(scale_lo, scale_hi), drawn in that order."""
    for j in range(vel.shape[0]):
        turn = spread * (2.0 * uniform(rng) - 1.0)
        scale = scale_lo + (scale_hi - scale_lo) * uniform(rng)
        rx = scale * (cx * math.cos(turn) - cy * math.sin(turn))
        ry = scale * (cx * math.sin(turn) + cy * math.cos(turn))
        vel[j, 0] = 0.5 * (cx + rx)
        vel[j, 1] = 0.5 * (cy + ry)


@njit(cache=True, error_model="numpy", inline="always")
def _mirror(v, u, hi):
    """Position v reflected back into [0, hi] at a wall, and its velocity u flipped if so."""
    if v < 0.0:
        return -v, -u
    if v > hi:
        return 2.0 * hi - v, -u
    return v, u


@njit(cache=True, error_model="numpy", inline="always")
def _flee(x, y, ax, ay, b, evade_r2):
    """Unit vector from the nearest agent within R_e to (x, y), and whether there is one."""
    best = evade_r2
    fx = 0.0
    fy = 0.0
    for i in range(ax.shape[0]):
        dx = x - ax[i, b]
        dy = y - ay[i, b]
        d2 = dx * dx + dy * dy
        if 0.0 < d2 < best:
            best = d2
            fx = dx
            fy = dy
    if best == evade_r2:
        return 0.0, 0.0, False
    d = math.sqrt(best)
    return fx / d, fy / d, True


@njit(cache=True, error_model="numpy")
def move_targets(
    mode, rng, motion, width, height, ax, ay, b, obstacles, radius, pos, vel, live, xy, n
):
    """One step of env b's n live targets (SPEC §7), after the agents' move: pos [M, 2] and
    vel [M, 2] of the env, its live list live[:n] and their coordinates xy [2, ·] updated.

    motion = (v_max, σ_a, R_e², v_e); ax, ay = the agents' x and y planes [N, B].
    """
    v_max, sigma, evade_r2, v_e = motion
    for k in range(n):
        j = live[k]
        x = pos[j, 0]
        y = pos[j, 1]
        vx = vel[j, 0]
        vy = vel[j, 1]
        if mode == DRIFT:
            x = min(max(x + vx, 0.0), width)  # DSSE: a target stops at the edge
            y = min(max(y + vy, 0.0), height)
        else:
            gx, gy = normal_pair(rng)
            vx += sigma * gx  # v <- v + N(0, σ_a²·I)
            vy += sigma * gy
            v2 = vx * vx + vy * vy
            if v2 > v_max * v_max:
                f = v_max / math.sqrt(v2)  # ‖v‖ <= v_max
                vx *= f
                vy *= f
            if mode == EVASIVE:
                fx, fy, fleeing = _flee(x, y, ax, ay, b, evade_r2)
                # Straight away from the nearest agent at v_e, else the walk; the move is clipped.
                x = x + v_e * fx if fleeing else x + vx
                y = y + v_e * fy if fleeing else y + vy
                x = min(max(x, 0.0), width)
                y = min(max(y, 0.0), height)
            else:
                x, vx = _mirror(x + vx, vx, width)  # walls reflect
                y, vy = _mirror(y + vy, vy, height)
        if obstacles.shape[0] > 0:
            x, y, vx, vy = bounce(x, y, vx, vy, obstacles, radius)
            # A rim near a wall can mirror a point past it; the edge is outside every obstacle.
            x = min(max(x, 0.0), width)
            y = min(max(y, 0.0), height)
        pos[j, 0] = x
        pos[j, 1] = y
        vel[j, 0] = vx
        vel[j, 1] = vy
        xy[0, k] = x
        xy[1, k] = y
