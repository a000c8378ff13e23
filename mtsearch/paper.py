"""The paper's own numbers (Tables 2-5) and claims, loaded and validated from
mtsearch/data/paper.json.

That file is the only place paper numbers live; everything that compares against the paper
reads them through `load_paper`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

# Package data, so an installed wheel has the paper's numbers without a checkout.
DEFAULT_PATH = resources.files("mtsearch.data").joinpath("paper.json")

VALUE_COLUMNS = ("succ", "avg_tgt", "avg_rew", "avg_time", "rate_tgt", "J_star")
SELECTOR_FIELDS = ("algo", "start", "n_agents", "n_targets", "omega2")
SECTIONS = ("5.2.1", "5.2.2", "5.2.3", "5.3", "5.4")
ORDER_KINDS = ("greater", "best", "worst", "ranking")
CLAIM_KINDS = (*ORDER_KINDS, "threshold", "qualitative", "trajectory")
# Metrics that SPEC §6 gives a tolerance band; the others are shown side by side only.
BANDED = ("succ", "avg_tgt", "rate_tgt")

Selector = dict[str, Any]


class PaperDataError(ValueError):
    """The paper data file is malformed; the message names the file and the entry."""


@dataclass(frozen=True)
class PaperRow:
    table: str
    where: Selector  # the table's fixed selector plus this row's key and extra selector
    values: dict[str, float]
    label: str

    def matches(self, selector: Selector) -> bool:
        return selector_matches(selector, self.where)


@dataclass(frozen=True)
class PaperTable:
    id: str
    title: str
    section: str
    fixed: Selector
    key: tuple[str, ...]
    columns: tuple[str, ...]
    n_runs: int
    rows: tuple[PaperRow, ...]
    figures: tuple[str, ...]

    def row(self, selector: Selector) -> PaperRow:
        hits = [r for r in self.rows if r.matches(selector)]
        if len(hits) != 1:
            raise KeyError(f"{self.id}: {len(hits)} rows match {selector}")
        return hits[0]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper; ordering claims are reduced to pairs (higher, lower) of cells."""

    id: str
    section: str
    source: str
    text: str
    kind: str
    scope: str
    metric: str | None = None
    pairs: tuple[tuple[Selector, Selector], ...] = ()
    rows: tuple[Selector, ...] = ()  # threshold claims
    bound: float | None = None
    direction: str | None = None  # "above" / "below" for threshold claims
    reason: str | None = None  # why a qualitative claim cannot be judged by numbers
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def checkable(self) -> bool:
        return self.kind in (*ORDER_KINDS, "threshold")


@dataclass(frozen=True)
class Paper:
    tables: dict[str, PaperTable]
    figures: dict[str, dict[str, Any]]
    claims: tuple[Claim, ...]
    notes: tuple[dict[str, str], ...]
    omega1: float

    def claim(self, claim_id: str) -> Claim:
        for c in self.claims:
            if c.id == claim_id:
                return c
        raise KeyError(claim_id)

    def tables_of(self, section: str) -> list[PaperTable]:
        return [t for t in self.tables.values() if t.section == section]

    def claims_of(self, section: str) -> list[Claim]:
        return [c for c in self.claims if c.section == section]

    def paper_value(self, selector: Selector, metric: str) -> float | None:
        """The paper's value for a cell, from the first table holding it, or None."""
        for t in self.tables.values():
            hits = [r for r in t.rows if r.matches(selector)]
            if len(hits) == 1 and metric in hits[0].values:
                return hits[0].values[metric]
        return None


def selector_matches(selector: Selector, where: Selector) -> bool:
    """True if every field of `selector` equals the cell's (floats with a tolerance)."""
    for k, v in selector.items():
        if k not in where:
            return False
        w = where[k]
        if isinstance(v, float) or isinstance(w, float):
            if not isinstance(w, int | float) or not math.isclose(v, w, abs_tol=1e-9):
                return False
        elif v != w:
            return False
    return True


def load_paper(path: str | Path | None = None) -> Paper:
    """Load and validate the paper data file (default: mtsearch/data/paper.json, package data)."""
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise PaperDataError(f"{path}: paper data file not found") from exc
    except json.JSONDecodeError as exc:
        raise PaperDataError(f"{path}: not valid JSON ({exc})") from exc
    return parse_paper(data, str(path))


def parse_paper(data: Any, name: str = "paper.json") -> Paper:
    def bad(where: str, why: str) -> PaperDataError:
        return PaperDataError(f"{name}: {where}: {why}")

    if not isinstance(data, dict):
        raise bad("top level", "expected an object")
    for k in ("tables", "figures", "claims", "omega1"):
        if k not in data:
            raise bad("top level", f"missing key {k!r}")
    omega1 = data["omega1"]
    if not isinstance(omega1, int | float) or not 0.0 <= omega1 <= 1.0:
        raise bad("omega1", f"{omega1!r} is not a number in [0, 1]")
    tables = {tid: _parse_table(tid, t, bad) for tid, t in data["tables"].items()}
    figures: dict[str, dict[str, Any]] = {}
    for fid, f in data["figures"].items():
        if not isinstance(f, dict) or f.get("section") not in SECTIONS:
            raise bad(f"figures.{fid}", f"needs a section, one of {', '.join(SECTIONS)}")
        if "table" in f and f["table"] not in tables:
            raise bad(f"figures.{fid}", f"unknown table {f['table']!r}")
        snaps = f.get("snapshots", [])
        if not isinstance(snaps, list) or not all(isinstance(x, int) and x > 0 for x in snaps):
            raise bad(f"figures.{fid}.snapshots", f"{snaps!r} is not a list of positive steps")
        figures[fid] = f
    scopes = {**{tid: dict(t.fixed) for tid, t in tables.items()}}
    for fid, f in figures.items():
        scopes[fid] = dict(tables[f["table"]].fixed) if "table" in f else dict(f.get("fixed", {}))
    claims = []
    seen: set[str] = set()
    for i, c in enumerate(data["claims"]):
        claim = _parse_claim(i, c, tables, scopes, bad)
        if claim.id in seen:
            raise bad(f"claims[{i}]", f"duplicate id {claim.id!r}")
        seen.add(claim.id)
        claims.append(claim)
    return Paper(tables, figures, tuple(claims), tuple(data.get("notes", ())), float(omega1))


def _parse_table(tid: str, t: Any, bad) -> PaperTable:
    where = f"tables.{tid}"
    if not isinstance(t, dict):
        raise bad(where, "expected an object")
    for k in ("title", "section", "fixed", "key", "columns", "n_runs", "rows"):
        if k not in t:
            raise bad(where, f"missing key {k!r}")
    if t["section"] not in SECTIONS:
        raise bad(where, f"section {t['section']!r} is not one of {', '.join(SECTIONS)}")
    _check_selector(t["fixed"], f"{where}.fixed", bad)
    columns = tuple(t["columns"])
    unknown = [c for c in columns if c not in VALUE_COLUMNS]
    if unknown:
        raise bad(where, f"unknown column(s) {unknown}; allowed {', '.join(VALUE_COLUMNS)}")
    key = tuple(t["key"])
    if not isinstance(t["n_runs"], int) or t["n_runs"] < 1:
        raise bad(where, f"n_runs = {t['n_runs']!r} is not a positive integer")
    rows = []
    for i, r in enumerate(t["rows"]):
        rw = f"{where}.rows[{i}]"
        allowed = {*key, *columns, "label", "where"}
        extra = set(r) - allowed
        if extra:
            raise bad(rw, f"unknown key(s) {sorted(extra)}; allowed {sorted(allowed)}")
        missing = [k for k in (*key, *columns) if k not in r]
        if missing:
            raise bad(rw, f"missing {missing}")
        values = {}
        for c in columns:
            v = r[c]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(f"{rw}.{c}", f"{v!r} is not a finite number")
            values[c] = float(v)
        for c in ("succ", "rate_tgt"):
            if c in values and not 0.0 <= values[c] <= 100.0:
                raise bad(f"{rw}.{c}", f"{values[c]} is not a percentage in [0, 100]")
        sel = {**t["fixed"], **{k: r[k] for k in key}, **r.get("where", {})}
        _check_selector(sel, rw, bad)
        if "avg_tgt" in values and not 0.0 <= values["avg_tgt"] <= sel.get("n_targets", math.inf):
            raise bad(f"{rw}.avg_tgt", f"{values['avg_tgt']} is not in [0, N_T]")
        label = r.get("label", ", ".join(f"{k}={r[k]}" for k in key))
        rows.append(PaperRow(tid, sel, values, label))
    wheres = [tuple(sorted(r.where.items())) for r in rows]
    if len(set(wheres)) != len(wheres):
        raise bad(where, "two rows describe the same cell")
    return PaperTable(
        tid,
        t["title"],
        t["section"],
        dict(t["fixed"]),
        key,
        columns,
        t["n_runs"],
        tuple(rows),
        tuple(t.get("figures", ())),
    )


def _check_selector(sel: Any, where: str, bad) -> None:
    if not isinstance(sel, dict):
        raise bad(where, "a selector must be an object")
    unknown = set(sel) - set(SELECTOR_FIELDS)
    if unknown:
        raise bad(where, f"unknown selector field(s) {sorted(unknown)}; allowed {SELECTOR_FIELDS}")


def _parse_claim(i: int, c: Any, tables, scopes, bad) -> Claim:
    where = f"claims[{i}]"
    if not isinstance(c, dict):
        raise bad(where, "expected an object")
    for k in ("id", "section", "source", "text", "kind", "scope"):
        if k not in c:
            raise bad(where, f"missing key {k!r}")
    where = f"claims[{i}] ({c['id']})"
    kind = c["kind"]
    if kind not in CLAIM_KINDS:
        raise bad(where, f"kind {kind!r} is not one of {', '.join(CLAIM_KINDS)}")
    if c["section"] not in SECTIONS:
        raise bad(where, f"section {c['section']!r} is not one of {', '.join(SECTIONS)}")
    scope = c["scope"]
    if scope not in scopes and kind != "trajectory":
        raise bad(where, f"scope {scope!r} is neither a table nor a figure")
    base = scopes.get(scope, {})
    table = tables.get(scope)
    common = dict(
        id=c["id"], section=c["section"], source=c["source"], text=c["text"], kind=kind, scope=scope
    )

    def full(sel: Any, at: str) -> Selector:
        _check_selector(sel, f"{where}.{at}", bad)
        s = {**base, **sel}
        if table is not None and sum(r.matches(s) for r in table.rows) != 1:
            raise bad(f"{where}.{at}", f"{sel} does not name exactly one row of {scope}")
        return s

    def others(row: Selector) -> list[Selector]:
        if "among" in c:
            return [full(s, "among") for s in c["among"]]
        if table is None:
            raise bad(where, "'among' is required outside a table")
        return [r.where for r in table.rows if not r.matches(row)]

    if kind in ("qualitative", "trajectory"):
        if kind == "qualitative" and not c.get("reason"):
            raise bad(where, "a qualitative claim needs a 'reason'")
        extra = {k: v for k, v in c.items() if k not in common and k != "reason"}
        return Claim(**common, reason=c.get("reason"), extra=extra)
    metric = c.get("metric")
    if metric not in VALUE_COLUMNS:
        raise bad(where, f"metric {metric!r} is not one of {', '.join(VALUE_COLUMNS)}")
    if kind == "threshold":
        if ("above" in c) == ("below" in c):
            raise bad(where, "a threshold claim needs exactly one of 'above' / 'below'")
        direction = "above" if "above" in c else "below"
        sels = c.get("rows")
        if sels == "all":
            if table is None:
                raise bad(where, "rows 'all' needs a table scope")
            rows = tuple(r.where for r in table.rows)
        else:
            rows = tuple(full(s, "rows") for s in sels)
        return Claim(
            **common, metric=metric, rows=rows, bound=float(c[direction]), direction=direction
        )
    if kind == "greater":
        hi = [full(s, "rows") for s in c["rows"]]
        than = c["than"]
        lo = (
            [full(s, "than") for s in than]
            if isinstance(than, list)
            else [full(than, "than")] * len(hi)
        )
        if len(lo) != len(hi):
            raise bad(where, "'rows' and 'than' differ in length")
        pairs = tuple(zip(hi, lo, strict=True))
    elif kind in ("best", "worst"):
        row = full(c["row"], "row")
        rest = others(row)
        pairs = tuple((row, o) for o in rest) if kind == "best" else tuple((o, row) for o in rest)
    else:
        if c.get("order") not in ("descending", "ascending"):
            raise bad(where, "a ranking needs order 'descending' or 'ascending'")
        seq = [full(s, "rows") for s in c["rows"]]
        if c["order"] == "ascending":
            seq.reverse()
        pairs = tuple((seq[a], seq[b]) for a in range(len(seq)) for b in range(a + 1, len(seq)))
    if not pairs:
        raise bad(where, "the claim compares nothing")
    return Claim(**common, metric=metric, pairs=pairs)
