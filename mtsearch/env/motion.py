"""SPEC §7's moving targets: the drift velocities drawn at reset and one step of every live
target of an env (random walk, drift or evasive); found targets stop.

Draws of a step, for each live target in increasing index order: one Box-Muller pair (two
uniforms) for the walk's velocity noise under random_walk and evasive; none under drift.
The walk's cost is its Box-Muller transform: four libm calls (log, sqrt, cos, sin) per
target, ~30 ns together on this project's AMD EPYC; they are scalar because no vectorised
form of them gives libm's bits.
"""

from __future__ import annotations

import math

from numba import njit

from mtsearch.env.obstacles import bounce
from mtsearch.rng import normal_pair_of, uniform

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


# The moves below work on env b of the batched state (live list live[b, :n], its coordinates
# live_xy[b], velocities vel[b, j]) by index: a view per env would cost a reference count each.


@njit(cache=True, error_model="numpy", inline="always")
def drift(b, n, width, height, live, live_xy, vel):
    """One step of env b's n live targets under drift: clipped at the walls (DSSE: a target
    stops at the edge)."""
    for k in range(n):
        j = live[b, k]
        live_xy[b, 0, k] = min(max(live_xy[b, 0, k] + vel[b, j, 0], 0.0), width)
        live_xy[b, 1, k] = min(max(live_xy[b, 1, k] + vel[b, j, 1], 0.0), height)


@njit(cache=True, error_model="numpy", inline="always")
def walk(b, n, evasive, rng, motion, width, height, ax, ay, live, live_xy, vel):
    """One step of env b's n live targets under random_walk (evasive False) or evasive.

    motion = (v_max, σ_a, R_e², v_e); ax, ay = the agents' x and y planes [N, B].
    """
    v_max, sigma, evade_r2, v_e = motion
    for k in range(n):
        j = live[b, k]
        gx, gy = normal_pair_of(rng, b)
        vx = vel[b, j, 0] + sigma * gx  # v <- v + N(0, σ_a²·I)
        vy = vel[b, j, 1] + sigma * gy
        v2 = vx * vx + vy * vy
        if v2 > v_max * v_max:
            f = v_max / math.sqrt(v2)  # ‖v‖ <= v_max
            vx *= f
            vy *= f
        x = live_xy[b, 0, k]
        y = live_xy[b, 1, k]
        if evasive:
            fx, fy, fleeing = _flee(x, y, ax, ay, b, evade_r2)
            # Straight away from the nearest agent at v_e, else the walk; the move is clipped.
            x = x + v_e * fx if fleeing else x + vx
            y = y + v_e * fy if fleeing else y + vy
            x = min(max(x, 0.0), width)
            y = min(max(y, 0.0), height)
        else:
            x, vx = _mirror(x + vx, vx, width)  # walls reflect
            y, vy = _mirror(y + vy, vy, height)
        live_xy[b, 0, k] = x
        live_xy[b, 1, k] = y
        vel[b, j, 0] = vx
        vel[b, j, 1] = vy


@njit(cache=True, error_model="numpy", inline="always")
def bounce_out(b, n, obstacles, radius, width, height, live, live_xy, vel):
    """Env b's n live targets that ended inside an obstacle, mirrored back out (bounce); a
    loop after the move, as no target's move depends on another's."""
    for k in range(n):
        j = live[b, k]
        x, y, vx, vy = bounce(
            live_xy[b, 0, k], live_xy[b, 1, k], vel[b, j, 0], vel[b, j, 1], obstacles, b, radius
        )
        # A rim near a wall can mirror a point past it; the edge is outside every obstacle.
        live_xy[b, 0, k] = min(max(x, 0.0), width)
        live_xy[b, 1, k] = min(max(y, 0.0), height)
        vel[b, j, 0] = vx
        vel[b, j, 1] = vy
