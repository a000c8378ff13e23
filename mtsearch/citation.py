"""Validate CITATION.cff against the parts of the CFF 1.2.0 schema this project relies on.

`python -m mtsearch.citation CITATION.cff` exits 1 with one message per problem.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import yaml

_REQUIRED = ("cff-version", "message", "title", "authors")
_REFERENCE_REQUIRED = ("type", "title", "authors")
_REFERENCE_TYPES = {"article", "software", "book", "conference-paper", "report", "thesis"}


def _check_authors(where: str, authors: object) -> list[str]:
    if not isinstance(authors, list) or not authors:
        return [f"{where}.authors: must be a non-empty list"]
    problems = []
    for k, a in enumerate(authors):
        if not isinstance(a, dict) or not ({"family-names", "name"} & set(a)):
            problems.append(f"{where}.authors[{k}]: needs family-names (a person) or name")
    return problems


def validate(data: object) -> list[str]:
    """Problems found in parsed CITATION.cff data; empty when valid."""
    if not isinstance(data, dict):
        return ["top level: must be a mapping"]
    problems = [f"{key}: required" for key in _REQUIRED if key not in data]
    if data.get("cff-version") != "1.2.0":
        problems.append(f"cff-version: {data.get('cff-version')!r}, expected '1.2.0'")
    if "date-released" in data and not re.fullmatch(
        r"\d{4}-\d{2}-\d{2}", str(data["date-released"])
    ):
        problems.append("date-released: must be YYYY-MM-DD")
    problems += _check_authors("root", data.get("authors"))
    ref = data.get("preferred-citation")
    if ref is not None:
        if not isinstance(ref, dict):
            return problems + ["preferred-citation: must be a mapping"]
        problems += [
            f"preferred-citation.{k}: required" for k in _REFERENCE_REQUIRED if k not in ref
        ]
        if ref.get("type") not in _REFERENCE_TYPES:
            problems.append(f"preferred-citation.type: {ref.get('type')!r} is not a CFF type")
        problems += _check_authors("preferred-citation", ref.get("authors"))
    return problems


def main(argv: list[str] | None = None) -> int:
    path = Path((argv if argv is not None else sys.argv[1:] or ["CITATION.cff"])[0])
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        print(f"{path}: cannot be read as YAML: {exc}", file=sys.stderr)
        return 1
    problems = validate(data)
    for p in problems:
        print(f"{path}: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
