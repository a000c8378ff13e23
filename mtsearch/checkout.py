"""The git checkout this package runs from, for what belongs to a clone: notebooks/, results/
and README.md. An installed wheel has none of them, only the package."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
