"""The git checkout this package runs from, for what belongs to a clone: notebooks/, results/
and README.md. An installed wheel has none of them, only the package."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def missing_checkout(command: str) -> str | None:
    """None when this package runs from a clone, else the line saying `command` needs one."""
    # Installed, the package's parent is site-packages: no pyproject.toml, no notebooks/.
    if (REPO_ROOT / "pyproject.toml").is_file() and (REPO_ROOT / "notebooks").is_dir():
        return None
    return (
        f"{command} needs a clone of the mtsearch repository, whose notebooks/ it runs and whose "
        "results/ it writes; this mtsearch is an installed package (train and show work "
        "without a clone)"
    )
