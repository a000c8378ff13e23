"""Validate CITATION.cff against the CFF 1.2.0 JSON schema, the one the CFF project's own
validator `cffconvert` ships (installed without its dependencies, which pin an older jsonschema:
only its schema file is read, never its code).

`python -m mtsearch.citation CITATION.cff` exits 2 with one line per problem, each naming the
field.
"""

from __future__ import annotations

import functools
import json
import re
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import jsonschema
import yaml
from jsonschema.exceptions import ValidationError

SCHEMA = "cffconvert/schemas/1.2.0/schema.json"  # in the cffconvert distribution; CC-BY-4.0


class _Loader(yaml.SafeLoader):
    """YAML with dates left as text: the schema checks date strings (its note to tools says to
    cast YAML dates to strings), and 2026-12-1 must not pass as 2026-12-01."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:timestamp"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def load(path: str | Path) -> Any:
    return yaml.load(Path(path).read_text(encoding="utf-8"), Loader=_Loader)


@functools.cache
def schema() -> dict[str, Any]:
    # Located through the distribution's file list: importing cffconvert would need its own
    # (older) jsonschema.
    return json.loads(Path(metadata.distribution("cffconvert").locate_file(SCHEMA)).read_text())


def validate(data: object) -> list[str]:
    """One 'field: problem' line per schema violation of parsed CITATION.cff; empty if valid."""
    validator = jsonschema.Draft7Validator(
        schema(), format_checker=jsonschema.Draft7Validator.FORMAT_CHECKER
    )
    lines: dict[str, str] = {}
    for error in validator.iter_errors(data):
        field, message = _problem(_closest(error))
        lines.setdefault(field, message)  # format and pattern both fail a bad date: say it once
    return [f"{field}: {message}" for field, message in sorted(lines.items())]


def _closest(error: ValidationError) -> ValidationError:
    """For anyOf/oneOf (an author is a person or an entity): the branch with the fewest
    errors is the one meant, and its error says what to fix."""
    while error.context:
        branches: dict[Any, list[ValidationError]] = {}
        for e in error.context:
            branches.setdefault(e.relative_schema_path[0], []).append(e)
        error = min(branches.values(), key=len)[0]
    return error


def _problem(error: ValidationError) -> tuple[str, str]:
    path = list(error.absolute_path)
    message = error.message
    if error.validator == "required":
        path.append(re.match(r"'(.*)' is a required property", message).group(1))
        message = "required"
    elif error.validator == "additionalProperties":
        path.append(", ".join(sorted(set(error.instance) - set(error.schema["properties"]))))
        message = "not a CFF 1.2.0 key"
    elif isinstance(error.schema, dict) and error.schema.get("examples"):
        message += f" (e.g. {error.schema['examples'][0]!r})"
    return _field(path), message


def _field(path: list[Any]) -> str:
    text = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")
    return text or "top level"


def main(argv: list[str] | None = None) -> int:
    path = Path((argv if argv is not None else sys.argv[1:] or ["CITATION.cff"])[0])
    try:
        data = load(path)
    except (OSError, yaml.YAMLError) as exc:
        reason = " ".join(str(exc).split())
        print(f"{path}: cannot be read as YAML: {reason}", file=sys.stderr)
        return 2
    problems = validate(data)
    for p in problems:
        print(f"{path}: {p}", file=sys.stderr)
    return 2 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
