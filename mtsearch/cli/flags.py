"""Typed flags from a config dataclass's fields, and a config's errors as argparse's.

`add_dataclass_flags` gives one flag per field (kebab-case, typed; `--PREFIX-FIELD` where a
core or env flag has the name already), so every reading of SPEC is reachable from the
command line; `config_error` turns the config's own 'Owner.field = value is invalid' into
'argument --flag: ...'.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any

from mtsearch.config import START_MODES, TARGET_MODES

# EnvConfig fields with a fixed set of values, not all of them text (target mode 0, 1, 2, mix).
CHOICES = {"start": START_MODES, "target_mode": TARGET_MODES}


class HelpFormatter(argparse.HelpFormatter):
    """Adds '(default X)' to every flag whose help does not state its default itself."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or "default" in text:
            return text
        if action.default is None or action.default is argparse.SUPPRESS:
            return text
        return f"{text} (default {str(action.default).replace('%', '%%')})"


def add_dataclass_flags(group, cls: type, prefix: str, taken: Iterable[str]) -> None:
    """One flag per field of `cls` into `group`; a given value lands in `PREFIX:FIELD` of the
    parsed namespace, a field not given stays out of it (the config's default applies)."""
    hints = typing.get_type_hints(cls)
    taken = set(taken)
    for f in dataclasses.fields(cls):
        parse, metavar, choices = _parser_for(f.name, hints[f.name])
        if choices is None and hints[f.name] is str:
            choices = _checked_choices(cls, f.name)
            metavar = "{" + ",".join(choices) + "}" if choices else metavar
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        text = f"default {show_value(default)}"
        if choices is not None:
            text = "one of " + ", ".join(str(c) for c in choices) + "; " + text
        group.add_argument(
            _flag(f.name, prefix, taken),
            dest=f"{prefix}:{f.name}",
            type=parse,
            metavar=metavar,
            default=argparse.SUPPRESS,
            help=text,
        )


def _checked_choices(cls: type, name: str) -> tuple[str, ...] | None:
    """The values a config's own check allows for a text field, read from its 'allowed one of'
    answer to a value no field takes: the help lists them without a copy kept here."""
    try:
        cls(**{name: "\0"})
    except (ValueError, TypeError) as err:
        m = re.search(rf"\.{name} = .* is invalid: allowed one of (.*)$", str(err))
        if m:
            return tuple(re.findall(r"'([^']*)'", m.group(1)))
    return None


def _parser_for(name: str, tp: Any) -> tuple[Callable[[str], Any], str, tuple | None]:
    if name in CHOICES:
        choices = CHOICES[name]
        return _choice(choices), "{" + ",".join(str(c) for c in choices) + "}", choices
    if tp is bool:
        return _bool, "{true,false}", None
    if tp is int:
        return _typed(int, "an integer"), "INT", None
    if tp is float:
        return _typed(float, "a number"), "X", None
    if tp is str:
        return str, "TEXT", None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        parse, metavar, choices = _parser_for(name, inner)
        return _or_none(parse), f"{metavar}|none", choices
    if origin is tuple:
        item = args[0]
        if typing.get_origin(item) is tuple:
            return _points, "X:Y,X:Y,...", None
        kind = _typed(item, "a number" if item is float else "an integer")
        return _list_of(kind), "A,B,...", None
    return str, "TEXT", None


def _typed(kind: type, what: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None

    return parse


def _bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "1", "yes"):
        return True
    if lowered in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _choice(choices: tuple) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        for c in choices:
            if str(c) == text.strip():
                return c
        allowed = ", ".join(str(c) for c in choices)
        raise argparse.ArgumentTypeError(f"expected one of {allowed}, got {text!r}")

    return parse


def _list_of(item: Callable[[str], Any]) -> Callable[[str], tuple]:
    def parse(text: str) -> tuple:
        parts = [p for p in text.split(",") if p.strip()]
        if not parts:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
        return tuple(item(p.strip()) for p in parts)

    return parse


def _points(text: str) -> tuple:
    num = _typed(float, "a number")
    points = []
    for part in (p for p in text.split(",") if p.strip()):
        xy = part.split(":")
        if len(xy) != 2:
            raise argparse.ArgumentTypeError(
                f"expected X:Y pairs separated by commas, got {text!r}"
            )
        points.append((num(xy[0]), num(xy[1])))
    return tuple(points)


def _or_none(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def wrapped(text: str) -> Any:
        return None if text.strip().lower() == "none" else parse(text)

    return wrapped


def positive_int(text: str) -> int:
    """The type of a count flag (--workers)."""
    value = _typed(int, "an integer")(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def show_value(value: Any) -> str:
    """A config value as its flag is typed (lists comma-separated, points as X:Y)."""
    if isinstance(value, tuple):
        return ",".join(":".join(map(str, v)) if isinstance(v, tuple) else str(v) for v in value)
    return str(value)


def config_error(
    parser: argparse.ArgumentParser,
    err: ValueError,
    prefix: str,
    taken: Iterable[str],
    given: dict[str, Any],
    build: Callable[[dict[str, Any]], Any],
) -> None:
    """Turn 'Owner.field = value is invalid: ...' into argparse's 'argument --flag: ...'. A field
    left at its default is no flag the user typed: name the flag that made the default invalid.
    `build` makes the config from some of the `given` fields."""
    m = re.match(r"^[\w.]+?\.(\w+)((?:\[\d+\])*) = (.*)$", str(err), re.S)
    if m is None:
        parser.error(str(err))
    name, index, rest = m.groups()
    flag = _flag(name, prefix, taken)
    value, _, allowed = rest.partition(" is invalid: allowed ")
    if name in given or not allowed:
        parser.error(f"argument {flag}{index}: {rest}")
    culprits = [k for k in given if _fails_on(build, {k: given[k]}, name)]
    if not culprits:
        parser.error(f"argument {flag}: its default {value} is invalid here: allowed {allowed}")
    set_by = " ".join(f"{_flag(k, prefix, taken)} {show_value(given[k])}" for k in culprits)
    parser.error(f"{set_by} needs {flag} {_needs(allowed, value)} (default {value})")


def _fails_on(build: Callable[[dict[str, Any]], Any], kw: dict[str, Any], name: str) -> bool:
    try:
        build(kw)
    except ValueError as err:
        return re.match(rf"^[\w.]+?\.{name}\b", str(err)) is not None
    return False


def _needs(allowed: str, value: str) -> str:
    """'an integer in [2, 6]' missed by a default of 51 -> 'at most 6'."""
    m = re.fullmatch(r"an integer (?:in \[(-?\d+), (-?\d+)\]|>= (-?\d+))", allowed)
    if m is None or not re.fullmatch(r"-?\d+", value):
        return f"to be {allowed}"
    lo, hi = int(m.group(1) or m.group(3)), m.group(2) and int(m.group(2))
    if hi is not None and int(value) > hi:
        return f"at most {hi}"
    if int(value) < lo:
        return f"at least {lo}"
    return f"to be {allowed}"


def _flag(name: str, prefix: str, taken: Iterable[str]) -> str:
    """--field, or --prefix-field where a core or env flag already has that name."""
    return "--" + (name if name not in taken else f"{prefix}_{name}").replace("_", "-")
