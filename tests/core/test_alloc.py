"""mtsearch.alloc: with heap reuse on, a freed large block stays in the process for reuse."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from mtsearch import alloc

# Allocate 256 MB, touch it, free it; print the resident MB left afterwards.
PROBE = """
import sys
from mtsearch.alloc import reuse_freed_memory
if sys.argv[1] == "on":
    assert reuse_freed_memory()
import numpy as np
def resident_mb():
    return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
before = resident_mb()
block = np.ones(2**25)
del block
print(resident_mb() - before)
"""


def _resident_after_free(mode: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return float(out.stdout)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_freed_large_block_is_kept_only_with_reuse_on():
    assert _resident_after_free("off") < 64  # glibc's default: the mapping went back
    assert _resident_after_free("on") > 200  # kept on the heap for the next step


def test_without_mallopt_nothing_changes(monkeypatch):
    monkeypatch.setattr(alloc, "_mallopt", lambda: None)
    assert alloc.reuse_freed_memory() is False
