"""Counter-free per-stream RNG for numba kernels: xoshiro256** seeded by splitmix64.

Each stream is a uint64[4] state row, so every episode (or run) owns its own draws and a
batch of B streams gives the same numbers whatever B is.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_MASK = 0xFFFFFFFFFFFFFFFF


@njit(cache=True)
def _rotl(x, k):
    return (x << uint64(k)) | (x >> uint64(64 - k))


@njit(cache=True)
def _splitmix64(x):
    x = (x + uint64(0x9E3779B97F4A7C15)) & uint64(_MASK)
    z = x
    z = ((z ^ (z >> uint64(30))) * uint64(0xBF58476D1CE4E5B9)) & uint64(_MASK)
    z = ((z ^ (z >> uint64(27))) * uint64(0x94D049BB133111EB)) & uint64(_MASK)
    return x, z ^ (z >> uint64(31))


@njit(cache=True)
def seed_stream(state, seed, stream):
    """Fill state[4] from (seed, stream); distinct pairs give unrelated streams."""
    x = uint64(seed) ^ (uint64(stream) * uint64(0xD1B54A32D192ED03))
    for i in range(4):
        x, z = _splitmix64(x)
        state[i] = z


@njit(cache=True)
def next_u64(state):
    result = _rotl(state[1] * uint64(5), 7) * uint64(9)
    t = state[1] << uint64(17)
    state[2] ^= state[0]
    state[3] ^= state[1]
    state[1] ^= state[2]
    state[0] ^= state[3]
    state[2] ^= t
    state[3] = _rotl(state[3], 45)
    return result


@njit(cache=True)
def uniform(state):
    """U[0, 1) with 53 random bits."""
    return float(next_u64(state) >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def normal(state):
    """Standard normal by Box-Muller (one value per call, so stream use is fixed)."""
    u1 = 1.0 - uniform(state)
    u2 = uniform(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def normal_pair(state):
    """Two independent standard normals from one Box-Muller pair of uniforms (its cos and sin
    halves): half the logarithms of two normal() calls."""
    r = math.sqrt(-2.0 * math.log(1.0 - uniform(state)))
    a = 2.0 * math.pi * uniform(state)
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True, inline="always")
def _next_u64_of(rng, b):
    """next_u64 of stream rng[b] of a state table [B, 4], without the view rng[b] (a view
    costs a reference count per draw in a loop over envs)."""
    result = _rotl(rng[b, 1] * uint64(5), 7) * uint64(9)
    t = rng[b, 1] << uint64(17)
    rng[b, 2] ^= rng[b, 0]
    rng[b, 3] ^= rng[b, 1]
    rng[b, 1] ^= rng[b, 2]
    rng[b, 0] ^= rng[b, 3]
    rng[b, 2] ^= t
    rng[b, 3] = _rotl(rng[b, 3], 45)
    return result


@njit(cache=True, inline="always")
def uniform_of(rng, b):
    """uniform(rng[b]), the same number, without the view."""
    return float(_next_u64_of(rng, b) >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def normal_pair_of(rng, b):
    """normal_pair(rng[b]), the same numbers, without the view."""
    r = math.sqrt(-2.0 * math.log(1.0 - uniform_of(rng, b)))
    a = 2.0 * math.pi * uniform_of(rng, b)
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True)
def gamma(state, shape):
    """Gamma(shape, 1) by Marsaglia-Tsang; shape < 1 uses the U^(1/shape) boost."""
    if shape < 1.0:
        return gamma(state, shape + 1.0) * uniform(state) ** (1.0 / shape)
    d = shape - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        x = normal(state)
        v = 1.0 + c * x
        if v <= 0.0:
            continue
        v = v * v * v
        u = uniform(state)
        if u < 1.0 - 0.0331 * x * x * x * x:
            return d * v
        if math.log(u) < 0.5 * x * x + d * (1.0 - v + math.log(v)):
            return d * v


@njit(cache=True)
def beta(state, a, b):
    x = gamma(state, a)
    y = gamma(state, b)
    return x / (x + y)


@njit(cache=True)
def integer(state, n):
    """Uniform integer in [0, n)."""
    return int(uniform(state) * n)


def new_streams(seeds, streams) -> np.ndarray:
    """States [B, 4] for stream keys (seeds[b], streams[b])."""
    seeds = np.asarray(seeds, dtype=np.uint64).ravel()
    streams = np.asarray(streams, dtype=np.uint64).ravel()
    out = np.empty((seeds.size, 4), dtype=np.uint64)
    for b in range(seeds.size):
        seed_stream(out[b], seeds[b], streams[b])
    return out
