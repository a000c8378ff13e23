"""kernels.turn: the step's heading update equals wrap_angle(phi + dphi) bit for bit."""

import math

import numpy as np

from mtsearch.env.kernels import turn, wrap_angle


def _edge_headings() -> np.ndarray:
    """Headings next to ±π and 0, where the wrap changes, plus random ones in [-π, π)."""
    near = [-math.pi, 0.0, math.pi - 1e-9, -math.pi / 4, math.pi * 0.75]
    steps = np.arange(-40, 41)
    edges = [np.nextafter(v, np.inf if k > 0 else -np.inf) for v in near for k in steps]
    rand = np.random.default_rng(0).uniform(-math.pi, math.pi, 2000)
    phi = np.concatenate([near, edges, rand])
    return phi[(phi >= -math.pi) & (phi < math.pi)]


def test_turn_equals_wrap_angle_bitwise():
    dphis = [
        0.0,
        math.radians(20.0),
        -math.radians(20.0),
        math.pi / 4,
        -math.pi / 4,
        math.pi,
        -math.pi,
        1e-17,
        -1e-17,
        math.pi - 1e-16,
    ]
    for phi in _edge_headings():
        for dphi in dphis:
            got = turn(phi, dphi)
            want = wrap_angle(phi + dphi)
            assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), (phi, dphi)
