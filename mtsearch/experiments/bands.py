"""SPEC §6 tolerance bands and the paper's ordering claims, checked against our cell statistics.

A cell statistic is the `metrics.summarize_runs` entry of one metric: {"mean", "lo", "hi",
"lo_seeds", "hi_seeds", "per_seed"}. Verdicts: "reproduced", "not reproduced", and
"cannot be judged" (no runs, or our seeds cannot separate the cells an ordering compares).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtsearch.paper import BANDED, Claim, Paper, PaperRow, Selector, selector_matches

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
CANNOT_JUDGE = "cannot be judged"
# Paper column -> our metric; the paper's avg_time unit is unknown (SPEC §3), steps are used.
OUR_METRIC = {"avg_time": "avg_time_steps"}
DEVIATION_FIELDS = ("claim", "paper", "ours", "ci", "reason", "evidence")
N_BOOT = 2000

# Our statistic of a cell: (section, selector, our metric name) -> stat dict or None.
Lookup = Callable[[str, Selector, str], Mapping[str, Any] | None]


def our_metric(paper_metric: str) -> str:
    return OUR_METRIC.get(paper_metric, paper_metric)


def min_half_width(metric: str, n_targets: int) -> float:
    """SPEC §6: at least ±10 points for succ and rate_tgt, ±10 % of N_T for avg_tgt."""
    if metric in ("succ", "rate_tgt"):
        return 10.0
    if metric == "avg_tgt":
        return 0.1 * n_targets
    raise ValueError(f"band.metric = {metric!r} is invalid: allowed {', '.join(BANDED)}")


def band(stat: Mapping[str, Any], metric: str, n_targets: int) -> tuple[float, float]:
    """Our 95 % CI over seeds widened to at least the SPEC §6 half-width around our mean."""
    mean = float(stat["mean"])
    w = min_half_width(metric, n_targets)
    lo, hi = _ci(stat)
    return min(lo, mean - w), max(hi, mean + w)


def _ci(stat: Mapping[str, Any]) -> tuple[float, float]:
    lo = stat.get("lo_seeds", stat.get("lo"))
    hi = stat.get("hi_seeds", stat.get("hi"))
    mean = float(stat["mean"])
    lo = mean if lo is None or not math.isfinite(lo) else float(lo)
    hi = mean if hi is None or not math.isfinite(hi) else float(hi)
    return lo, hi


@dataclass(frozen=True)
class Check:
    """One verdict: a banded table value or a claim."""

    id: str
    kind: str  # "value" or the claim kind
    verdict: str
    paper: Any
    ours: Any
    ci: Any
    detail: str
    section: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def value_check_id(row: PaperRow, metric: str) -> str:
    keys = ",".join(f"{k}={row.where[k]}" for k in sorted(row.where) if k != "start")
    return f"{row.table}[{keys}].{metric}"


def check_value(row: PaperRow, metric: str, stat: Mapping[str, Any] | None, section: str) -> Check:
    """SPEC §6: the paper's value must lie inside our band."""
    cid = value_check_id(row, metric)
    paper = row.values[metric]
    if not _has_mean(stat):
        return Check(cid, "value", CANNOT_JUDGE, paper, None, None, "no runs for this row", section)
    lo, hi = band(stat, metric, int(row.where["n_targets"]))
    mean = float(stat["mean"])
    inside = lo <= paper <= hi
    verdict = REPRODUCED if inside else NOT_REPRODUCED
    detail = f"paper {paper:g}, ours {mean:.4g}, band [{lo:.4g}, {hi:.4g}]"
    return Check(cid, "value", verdict, paper, mean, [lo, hi], detail, section)


def _has_mean(stat: Mapping[str, Any] | None) -> bool:
    return stat is not None and stat.get("mean") is not None and math.isfinite(stat["mean"])


def value_checks(paper: Paper, lookup: Lookup) -> list[Check]:
    """Every banded value of Tables 2-5 (succ, avg_tgt, rate_tgt where the table reports it)."""
    out = []
    for table in paper.tables.values():
        for row in table.rows:
            for metric in table.columns:
                if metric in BANDED:
                    out.append(
                        check_value(
                            row, metric, lookup(table.section, row.where, metric), table.section
                        )
                    )
    return out


def difference_ci(
    hi_seeds: Sequence[float], lo_seeds: Sequence[float], seed: int = 0
) -> tuple[float, float, float]:
    """Mean difference of two independent groups of per-seed values and its 95 % bootstrap CI."""
    a = np.array([math.nan if v is None else v for v in hi_seeds], dtype=np.float64)
    b = np.array([math.nan if v is None else v for v in lo_seeds], dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    d = float(a.mean() - b.mean())
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, a.size, size=(N_BOOT, a.size))].mean(axis=1)
    rb = b[rng.integers(0, b.size, size=(N_BOOT, b.size))].mean(axis=1)
    lo, hi = np.percentile(ra - rb, [2.5, 97.5])
    return d, float(lo), float(hi)


def check_claim(claim: Claim, lookup: Lookup) -> Check:
    """Ordering claims: each pair (A, B) says metric(A) > metric(B). Not reproduced when the CI
    of some difference lies at or below 0, even while other pairs have no runs yet (the claim is
    a conjunction: one false pair refutes it); reproduced when every pair has runs and our means
    agree on each; otherwise cannot be judged (runs missing, or seeds cannot separate a pair).
    Threshold claims use the SPEC §6 band, row by row in the same way."""
    if not claim.checkable:
        reason = claim.reason or "a statement about one figure's trajectory; shown, not scored"
        return Check(
            claim.id, claim.kind, CANNOT_JUDGE, claim.text, None, None, reason, claim.section
        )
    metric = our_metric(claim.metric)
    if claim.kind == "threshold":
        return _check_threshold(claim, metric, lookup)
    diffs, missing = [], []
    for a, b in claim.pairs:
        sa, sb = lookup(claim.section, a, metric), lookup(claim.section, b, metric)
        if not (_has_mean(sa) and _has_mean(sb)):
            missing.append(b if _has_mean(sa) else a)
            continue
        diffs.append((a, b, *difference_ci(sa["per_seed"], sb["per_seed"])))
    ours = [d for *_, d, _, _ in diffs]
    ci = [[lo, hi] for *_, lo, hi in diffs]
    contradicted = [x for x in diffs if x[4] <= 0.0]
    disagree = [x for x in diffs if x[2] <= 0.0]
    if contradicted:
        verdict = NOT_REPRODUCED
        a, b, d, lo, hi = contradicted[0]
        detail = f"{_pair(a, b)} = {d:.4g}, CI [{lo:.4g}, {hi:.4g}] <= 0" + _not_run(missing)
    elif missing:
        verdict = CANNOT_JUDGE
        detail = f"no runs for {missing[0]}"
    elif disagree:
        verdict = CANNOT_JUDGE
        a, b, d, lo, hi = disagree[0]
        detail = (
            f"our means disagree ({_pair(a, b)} = {d:.4g}) but the CI "
            f"[{lo:.4g}, {hi:.4g}] holds the paper's order: our seeds cannot separate them"
        )
    else:
        verdict = REPRODUCED
        detail = f"all {len(diffs)} differences > 0 (smallest {min(ours):.4g})"
    return Check(claim.id, claim.kind, verdict, claim.text, ours, ci, detail, claim.section)


def _not_run(missing: Sequence[Selector]) -> str:
    """Note on a refuted claim whose other pairs or rows have no runs yet."""
    if not missing:
        return ""
    return f" (already refuted; {len(missing)} more not run yet, e.g. {_name(missing[0])})"


def _check_threshold(claim: Claim, metric: str, lookup: Lookup) -> Check:
    means, bands, missing = [], [], []
    verdict = REPRODUCED
    detail = ""
    for sel in claim.rows:
        stat = lookup(claim.section, sel, metric)
        if not _has_mean(stat):
            missing.append(sel)
            continue
        mean = float(stat["mean"])
        lo, hi = band(stat, metric, int(sel["n_targets"])) if metric in BANDED else _ci(stat)
        means.append(mean)
        bands.append([lo, hi])
        above = claim.direction == "above"
        holds = mean > claim.bound if above else mean < claim.bound
        possible = hi > claim.bound if above else lo < claim.bound
        if not possible:
            verdict = NOT_REPRODUCED
            detail = f"{_name(sel)}: band [{lo:.4g}, {hi:.4g}] vs {claim.direction} {claim.bound:g}"
        elif not holds and verdict == REPRODUCED:
            verdict = CANNOT_JUDGE
            detail = (
                f"{_name(sel)}: mean {mean:.4g} not {claim.direction} {claim.bound:g}, "
                "but its band reaches past it"
            )
    if verdict == NOT_REPRODUCED:
        detail += _not_run(missing)
    elif missing:
        verdict, detail = CANNOT_JUDGE, f"no runs for {missing[0]}"
    elif verdict == REPRODUCED:
        detail = f"all {len(means)} means {claim.direction} {claim.bound:g}"
    return Check(claim.id, claim.kind, verdict, claim.bound, means, bands, detail, claim.section)


def claim_checks(paper: Paper, lookup: Lookup) -> list[Check]:
    return [check_claim(c, lookup) for c in paper.claims]


def claim_holds_on_paper(claim: Claim, paper: Paper) -> bool | None:
    """The claim evaluated on the paper's own table values (None: values not in a table)."""
    if not claim.checkable:
        return None
    if claim.kind == "threshold":
        vals = [paper.paper_value(s, claim.metric) for s in claim.rows]
        if any(v is None for v in vals):
            return None
        return all(
            (v > claim.bound) if claim.direction == "above" else (v < claim.bound) for v in vals
        )
    out = True
    for a, b in claim.pairs:
        va, vb = paper.paper_value(a, claim.metric), paper.paper_value(b, claim.metric)
        if va is None or vb is None:
            return None
        out = out and va > vb
    return out


def _pair(a: Selector, b: Selector) -> str:
    """'A - B' naming only what differs, with the shared cell size as context."""
    # A key one side lacks (REINFORCE's omega2 beside a Q-learner) counts as differing.
    diff = [k for k in {**a, **b} if a.get(k) != b.get(k)]
    same = [k for k in ("n_agents", "n_targets") if k in a and k not in diff]
    ctx = f" (at {_name({k: a[k] for k in same})})" if same else ""
    side_a, side_b = ({k: s[k] for k in diff if k in s} for s in (a, b))
    return f"{_name(side_a)} - {_name(side_b)}{ctx}"


def _name(sel: Selector) -> str:
    return ",".join(f"{k}={v}" for k, v in sel.items())


# --- recorded deviations ---------------------------------------------------------------


class DeviationsError(ValueError):
    """results/deviations.json is malformed."""


def load_deviations(path: str | Path) -> dict[str, dict[str, Any]]:
    """Recorded deviations by claim / check id. A missing file means none are recorded."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DeviationsError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, list):
        raise DeviationsError(f"{path}: expected a list of deviation records")
    out: dict[str, dict[str, Any]] = {}
    for i, rec in enumerate(data):
        if not isinstance(rec, dict):
            raise DeviationsError(f"{path}: record {i} is not an object")
        missing = [k for k in DEVIATION_FIELDS if k not in rec]
        if missing:
            raise DeviationsError(f"{path}: record {i} lacks {missing}; needs {DEVIATION_FIELDS}")
        extra = set(rec) - set(DEVIATION_FIELDS)
        if extra:
            raise DeviationsError(f"{path}: record {i} has unknown key(s) {sorted(extra)}")
        if not str(rec["reason"]).strip() or not str(rec["evidence"]).strip():
            raise DeviationsError(
                f"{path}: record {i} ({rec['claim']}) needs a reason and evidence"
            )
        if rec["claim"] in out:
            raise DeviationsError(f"{path}: claim {rec['claim']!r} is recorded twice")
        out[rec["claim"]] = rec
    return out


# --- our statistics from results/<section>/metrics.json ------------------------------


def load_section_metrics(
    results_dir: str | Path, profile: str = "paper"
) -> dict[str, list[dict[str, Any]]]:
    """Cells of every results/<section>/metrics.json written under `profile`, by section."""
    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(Path(results_dir).glob("*/metrics.json")):
        data = json.loads(path.read_text())
        if data.get("profile") == profile:
            out[data["section"]] = list(data["cells"])
    return out


def make_lookup(
    cells_by_section: Mapping[str, Sequence[Mapping[str, Any]]], protocol: str = "paper"
) -> Lookup:
    """Lookup over metrics.json cells; a selector must match at most one cell of its section."""

    def lookup(section: str, selector: Selector, metric: str) -> Mapping[str, Any] | None:
        hits = [
            c for c in cells_by_section.get(section, ()) if selector_matches(selector, c["where"])
        ]
        if not hits:
            return None
        if len(hits) > 1:
            raise ValueError(f"section {section}: selector {selector} matches {len(hits)} cells")
        return hits[0][protocol].get(metric)

    return lookup
