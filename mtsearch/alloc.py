"""Heap reuse for the trainers' large temporaries (glibc malloc only).

A Q-learner's train step allocates and frees tensors of tens of MB ([K, Bt, T, N, ·]
activations). glibc serves every block above its mmap threshold (at most 32 MB) with a fresh
mapping, so each step page-faults those pages in again; `make bench` measures the cost. With
mmap off and the heap kept, freed blocks are reused. Only where memory comes from changes,
never a value, so runs stay bit for bit the same.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # mallopt parameters (malloc.h)
KEEP_HEAP = {M_MMAP_MAX: 0, M_TRIM_THRESHOLD: 1 << 30}  # 1 GB: above any train step's peak


def _mallopt():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError):  # no libc to load, or not glibc (macOS, musl)
        return None


def reuse_freed_memory() -> bool:
    """Serve large blocks from a kept heap for the rest of this process; False where the C
    library has no mallopt, and nothing changes there. (A heap cannot be handed back to
    glibc's settings: the blocks it kept are reused either way.)"""
    mallopt = _mallopt()
    if mallopt is None:
        return False
    return all([bool(mallopt(k, v)) for k, v in KEEP_HEAP.items()])
