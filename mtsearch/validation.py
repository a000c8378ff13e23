"""One place for config checks, so every bad value gets the same kind of message."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


def fail(owner: str, field: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{owner}.{field} = {value!r} is invalid: allowed {allowed}")


def check_int(owner: str, field: str, value: Any, lo: int, hi: int | None = None) -> None:
    """Integer in [lo, hi] (hi None = unbounded); bools are not integers here."""
    allowed = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, int):
        fail(owner, field, value, allowed)
    if value < lo or (hi is not None and value > hi):
        fail(owner, field, value, allowed)


def check_real(
    owner: str,
    field: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Finite real number in the interval given by lo/hi and the open flags."""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    allowed = f"a finite number in {left}{lo}, {hi}{right}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(owner, field, value, allowed)
    v = float(value)
    if not math.isfinite(v):
        fail(owner, field, value, allowed)
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        fail(owner, field, value, allowed)


def check_choice(owner: str, field: str, value: Any, choices: Iterable[Any]) -> None:
    choices = tuple(choices)
    if value not in choices or isinstance(value, bool) != any(isinstance(c, bool) for c in choices):
        fail(owner, field, value, "one of " + ", ".join(repr(c) for c in choices))


def check_bool(owner: str, field: str, value: Any) -> None:
    if not isinstance(value, bool):
        fail(owner, field, value, "true or false")


def reject_unknown(owner: str, data: dict, known: Iterable[str]) -> None:
    known = set(known)
    unknown = sorted(set(data) - known)
    if unknown:
        allowed = ", ".join(sorted(known))
        raise ValueError(f"{owner}: unknown key(s) {', '.join(unknown)}; allowed keys: {allowed}")
