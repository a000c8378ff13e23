"""The readings SPEC §2.1 leaves open (S1-S6) are config fields; a stored run's key hashes its
config's dict, so a reading at its default stays out of that dict and every key made before
the reading existed still names the same run."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def without_defaults(data: dict[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """`data` less the reading fields of `defaults` that hold their default value."""
    return {
        k: v
        for k, v in data.items()
        if k not in defaults or v != defaults[k] or type(v) is not type(defaults[k])
    }
