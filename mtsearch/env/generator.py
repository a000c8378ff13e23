"""Start layouts and target layouts (paper §5.1, SPEC §1): modes 0, 1, 2 and the mixture."""

from __future__ import annotations

import numpy as np
from numba import njit

from mtsearch.config import EnvConfig, start_positions
from mtsearch.rng import seed_stream, uniform

# Target-mode codes used inside the kernels; "mix" draws mode 0 or 1 per episode.
MODE_CODES = {0: 0, 1: 1, 2: 2, "mix": 3}

# Stream reserved for layouts drawn once per run, far above any episode stream (seed, b).
LAYOUT_STREAM = 1 << 62


@njit(cache=True)
def uniform_layout(rng, width, height, out):
    """Fill out[M, 2] with targets uniform in the area, x then y per target (mode 1)."""
    for j in range(out.shape[0]):
        out[j, 0] = uniform(rng) * width
        out[j, 1] = uniform(rng) * height


@njit(cache=True)
def jittered_layout(rng, base, jitter, width, height, out):
    """Mode 0, deter=False: each target moves uniformly by ±jitter per axis, clipped."""
    for j in range(base.shape[0]):
        x = base[j, 0] + jitter * (2.0 * uniform(rng) - 1.0)
        y = base[j, 1] + jitter * (2.0 * uniform(rng) - 1.0)
        out[j, 0] = min(max(x, 0.0), width)
        out[j, 1] = min(max(y, 0.0), height)


@njit(cache=True)
def episode_targets(rng, mode, deter, jitter, mix_prob_mode0, width, height, base, out):
    """Targets of one episode; base is the run's mode-0 layout (or the fixed mode-2 layout).
    Returns whether the layout was drawn uniformly (mode 1), which obstacles redraw from."""
    if mode == 3:
        # The mixture always jitters mode 0 (SPEC §1: the paper's experiments).
        if uniform(rng) < mix_prob_mode0:
            jittered_layout(rng, base, jitter, width, height, out)
            return False
        uniform_layout(rng, width, height, out)
        return True
    if mode == 1:
        uniform_layout(rng, width, height, out)
        return True
    if mode == 0 and not deter:
        jittered_layout(rng, base, jitter, width, height, out)
    else:
        out[:, :] = base
    return False


def layout_from_seed(seed: int, n_targets: int, width: float, height: float) -> np.ndarray:
    """A uniform layout [M, 2] that depends only on seed (mode-0 base, mode-2 built-in)."""
    rng = np.empty(4, dtype=np.uint64)
    seed_stream(rng, np.uint64(seed), np.uint64(LAYOUT_STREAM))
    out = np.empty((n_targets, 2))
    uniform_layout(rng, float(width), float(height), out)
    return out


def base_layout(config: EnvConfig, seed: int) -> np.ndarray:
    """The layout episodes start from: mode 2's fixed one, else the run's mode-0 base."""
    if config.target_mode == 2:
        if config.fixed_targets is not None:
            return np.asarray(config.fixed_targets, dtype=np.float64).reshape(-1, 2)
        return layout_from_seed(
            config.fixed_layout_seed, config.n_targets, config.width, config.height
        )
    return layout_from_seed(seed, config.n_targets, config.width, config.height)


def start_layout(config: EnvConfig) -> np.ndarray:
    """Agent start positions [N, 2] (distributed or centralized, SPEC §1)."""
    return np.asarray(start_positions(config), dtype=np.float64).reshape(-1, 2)
