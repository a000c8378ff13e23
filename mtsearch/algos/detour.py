"""The sweeps' way around an obstacle (SPEC §7): along its circle at distance R_O + R_s, read
from the agent's obstacle sensor alone (the nearest obstacle's surface distance and bearing).
"""

from __future__ import annotations

import math

from mtsearch.config import EnvConfig

# Radians of extra turn per R_O + R_s of distance inside the detour circle: an agent that
# drifts inside it steers back out (a tenth of the radius in: ~11 degrees).
RADIAL_GAIN = 2.0
# Distance kept from a rim beyond the rounding of a centre read back from the observation.
SAFETY = 1e-6


def detour_radius(cfg: EnvConfig) -> float:
    """SPEC §7: the sweeps go around an obstacle at R_O + R_s from its centre."""
    return cfg.obstacle_radius + cfg.safe_distance


def seen_centre(cfg: EnvConfig, x: float, y: float, heading: float, sensor) -> tuple | None:
    """The nearest obstacle's centre from the sensor (distance / R_v, cos and sin of the
    bearing relative to the heading); None when it is farther than R_v from the surface."""
    near, cos_b, sin_b = sensor
    if near >= 1.0:
        return None
    d = near * cfg.detection_radius + cfg.obstacle_radius
    bearing = heading + math.atan2(sin_b, cos_b)
    return x + d * math.cos(bearing), y + d * math.sin(bearing)


def clear_waypoint(cfg: EnvConfig, centre, w, tol: float) -> tuple[float, float] | None:
    """A waypoint closer than R_O + R_s + tol to the centre, moved out along the ray from the
    centre to that distance: an agent reaches it (within tol) without entering the circle.
    None when that point lies outside the area (the obstacle hides it against a wall)."""
    reach = detour_radius(cfg) + tol
    dx, dy = w[0] - centre[0], w[1] - centre[1]
    d = math.hypot(dx, dy)
    if d >= reach:
        return w[0], w[1]
    ux, uy = (dx / d, dy / d) if d > 0 else (0.0, 1.0)
    x, y = centre[0] + reach * ux, centre[1] + reach * uy
    return (x, y) if 0.0 <= x <= cfg.width and 0.0 <= y <= cfg.height else None


def blocks(cfg: EnvConfig, p, w, centre) -> bool:
    """Whether the straight way from p to w passes within R_O + R_s of the centre."""
    sx, sy = w[0] - p[0], w[1] - p[1]
    cx, cy = centre[0] - p[0], centre[1] - p[1]
    length2 = sx * sx + sy * sy
    s = min(max((cx * sx + cy * sy) / length2, 0.0), 1.0) if length2 > 0 else 0.0
    return math.hypot(cx - s * sx, cy - s * sy) < detour_radius(cfg)


def side(p, w, centre) -> int:
    """+1 to pass the obstacle on its left (w left of the line from p to the centre), -1 on
    its right."""
    cx, cy = centre[0] - p[0], centre[1] - p[1]
    return 1 if cx * (w[1] - p[1]) - cy * (w[0] - p[0]) >= 0 else -1


def detour_bearing(cfg: EnvConfig, p, centre, sense: int) -> float:
    """The bearing around the circle of radius R = R_O + R_s on side `sense`: from afar along
    the tangent to it, on it along the circle, inside it turned outward in proportion."""
    r = detour_radius(cfg)
    cx, cy = centre[0] - p[0], centre[1] - p[1]
    d = math.hypot(cx, cy)
    off = math.asin(min(r / d, 1.0)) + RADIAL_GAIN * max(r - d, 0.0) / r
    return math.atan2(cy, cx) + sense * off


def _outside(cfg: EnvConfig, x: float, y: float, centre) -> bool:
    return math.hypot(x - centre[0], y - centre[1]) >= cfg.obstacle_radius + SAFETY


def escapes(cfg: EnvConfig, x: float, y: float, phi: float, centre) -> bool:
    """Whether from pose (x, y, φ) turning at the largest yaw away from the centre keeps every
    move outside the obstacle until the heading no longer points at it (from then on straight
    moves only get farther)."""
    turn = max(abs(a) for a in cfg.yaw_actions)
    for _ in range(math.ceil(math.pi / turn) if turn > 0 else 0):  # at most a half turn
        cx, cy = centre[0] - x, centre[1] - y
        hx, hy = math.cos(phi), math.sin(phi)
        if hx * cx + hy * cy <= 0.0:
            return True
        phi += -turn if hx * cy - hy * cx > 0.0 else turn  # centre on the left: turn right
        x += cfg.speed * math.cos(phi)
        y += cfg.speed * math.sin(phi)
        if not _outside(cfg, x, y, centre):
            return False
    return True


def safe_actions(cfg: EnvConfig, x: float, y: float, phi: float, centre) -> list[bool]:
    """Per yaw action: its move ends outside the obstacle and an escape remains from there."""
    out = []
    for dphi in cfg.yaw_actions:
        a = phi + dphi
        nx, ny = x + cfg.speed * math.cos(a), y + cfg.speed * math.sin(a)
        out.append(_outside(cfg, nx, ny, centre) and escapes(cfg, nx, ny, a, centre))
    return out
