"""Code version stamped into every stored run: the git commit and whether the code was dirty.

Changes under results/ do not count: a long job writes there itself (timings.json, finished
runs) while it trains, and they change no code.
"""

from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path
from typing import Any

UNKNOWN = "unknown"

_REPO = Path(__file__).resolve().parent.parent
_NOT_RESULTS = ":(top,exclude)results"  # git pathspec: the whole checkout but results/


def code_version(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """{"commit": sha or "unknown", "dirty": bool or None} of the git checkout holding `path`.

    `path` defaults to the checkout of this package; "unknown" / None when it is not one (an
    installed wheel, an exported tarball) or git is missing.
    """
    root = Path(path).resolve() if path is not None else _REPO
    return dict(_cached(str(root)))


@functools.lru_cache(maxsize=8)
def _cached(root: str) -> tuple[tuple[str, Any], ...]:
    # Cached: a long job stamps every run with the state the job started from.
    commit = _git(root, "rev-parse", "HEAD")
    if commit is None:
        return (("commit", UNKNOWN), ("dirty", None))
    status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", _NOT_RESULTS)
    dirty = None if status is None else status != ""
    return (("commit", commit), ("dirty", dirty))


def _git(root: str, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", root, *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None
