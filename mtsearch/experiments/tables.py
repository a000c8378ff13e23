"""Markdown tables: ours (± 95 % CI) | paper | verdict, paper protocol with the final beside.

All functions take the records of a section's metrics.json (cells and checks), so the
notebooks and REPORT.md print the same tables.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from mtsearch.experiments import references
from mtsearch.experiments.bands import (
    CANNOT_JUDGE,
    NOT_REPRODUCED,
    REPRODUCED,
    our_metric,
    value_check_id,
)
from mtsearch.paper import BANDED, Paper, PaperTable, selector_matches

MARK = {
    REPRODUCED: "✅ reproduced",
    NOT_REPRODUCED: "❌ not reproduced",
    CANNOT_JUDGE: "❔ cannot be judged",
}
DIGITS = {"succ": 1, "rate_tgt": 1, "avg_tgt": 2, "avg_rew": 1, "J_star": 2}
CELL_METRICS = ("succ", "avg_tgt", "rate_tgt", "avg_rew", "J_star", "avg_time_steps")
Record = Mapping[str, Any]


def fmt_stat(stat: Record | None, digits: int = 2) -> str:
    """'mean [lo, hi]' with the CI over seeds; '—' when there is no value."""
    if stat is None or stat.get("mean") is None or not math.isfinite(stat["mean"]):
        return "—"
    lo, hi = stat.get("lo_seeds"), stat.get("hi_seeds")
    mean = f"{stat['mean']:.{digits}f}"
    if lo is None or hi is None:
        return mean
    return f"{mean} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _row(cells: Sequence[Record], selector: Record) -> Record | None:
    hits = [c for c in cells if selector_matches(selector, c["where"])]
    return hits[0] if len(hits) == 1 else None


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table_markdown(table: PaperTable, cells: Sequence[Record], checks: Sequence[Record]) -> str:
    """One line per (paper row, column): ours (paper protocol), paper, verdict, ours (final)."""
    verdicts = {c["id"]: c for c in checks}
    rows = []
    for prow in table.rows:
        cell = _row(cells, prow.where)
        for metric in table.columns:
            ours = our_metric(metric)
            d = DIGITS.get(metric, 2)
            paper_stat = cell["paper"].get(ours) if cell else None
            final_stat = cell["final"].get(ours) if cell else None
            if metric in BANDED:
                check = verdicts.get(value_check_id(prow, metric))
                verdict = MARK[check["verdict"]] if check else "—"
            else:
                verdict = "no band (SPEC §6)"
            name = metric if ours == metric else f"{metric} ({ours})"
            rows.append(
                [
                    prow.label,
                    name,
                    fmt_stat(paper_stat, d),
                    f"{prow.values[metric]:g}",
                    verdict,
                    fmt_stat(final_stat, d),
                ]
            )
    header = [
        "row",
        "metric",
        "ours: paper protocol [95 % CI]",
        "paper",
        "verdict",
        "ours: final protocol",
    ]
    return _md(header, rows)


def cells_markdown(
    cells: Sequence[Record],
    keys: Sequence[str],
    protocol: str = "paper",
    metrics: Sequence[str] = CELL_METRICS,
) -> str:
    """Our cells without a paper table (e.g. §5.2.2, the heuristic references)."""
    rows = []
    for c in cells:
        label = [str(c["where"].get(k, "")) for k in keys]
        rows.append(label + [fmt_stat(c[protocol].get(m), DIGITS.get(m, 2)) for m in metrics])
    return _md([*keys, *(f"{m} ({protocol})" for m in metrics)], rows)


def claims_markdown(checks: Sequence[Record], paper: Paper, kinds_excluded=("value",)) -> str:
    rows = []
    for c in checks:
        if c["kind"] in kinds_excluded:
            continue
        text, source = claim_text(c["id"], paper)
        rows.append([c["id"], text, source, MARK[c["verdict"]], c["detail"]])
    return _md(["claim", "paper says", "where", "verdict", "ours"], rows)


def claim_text(claim_id: str, paper: Paper) -> tuple[str, str]:
    """(text, source) of a paper claim, or of our reference claim (not in the paper)."""
    if claim_id == references.CLAIM_ID:
        return references.CLAIM_TEXT, references.CLAIM_SOURCE
    claim = paper.claim(claim_id)
    return claim.text, claim.source


def verdict_counts(checks: Sequence[Record]) -> dict[str, int]:
    out = {REPRODUCED: 0, NOT_REPRODUCED: 0, CANNOT_JUDGE: 0}
    for c in checks:
        out[c["verdict"]] += 1
    return out


def progress_text(tasks: Sequence[Record]) -> str:
    """How far a cell's saved training tasks are, and their time left at the measured rate."""
    if not tasks:
        return "no saved progress"
    parts = []
    for t in tasks:
        episode, episodes, wall_s = int(t["episode"]), int(t["episodes"]), float(t["wall_s"])
        text = f"{t['runs']} runs at episode {episode:,} of {episodes:,}, {wall_s / 3600:.1f} h"
        if episode > 0:
            left = wall_s / episode * max(0, episodes - episode)
            text += f" so far, about {left / 3600:.1f} h more at that rate"
        parts.append(text)
    return "training: " + "; ".join(parts)


def section_markdown(
    section: str,
    cells: Sequence[Record],
    checks: Sequence[Record],
    paper: Paper,
    not_run: Sequence[str] = (),
    training: Mapping[str, Sequence[Record]] | None = None,
) -> str:
    """Every table of the section, the cells without a table, references, and the claims."""
    parts = []
    if not_run:
        parts.append(
            "**Not trained yet** (runs not stored, so their rows and claims cannot be judged; "
            f"`make reproduce SECTION={section}` trains them, resuming saved progress; a task "
            "trains on one core): "
            + "; ".join(f"`{c}` ({progress_text((training or {}).get(c, ()))})" for c in not_run)
        )
    tables = paper.tables_of(section)
    for t in tables:
        number = t.id.removeprefix("table")
        parts.append(f"**Table {number}: {t.title}** (paper: {t.n_runs} runs per row)\n")
        parts.append(table_markdown(t, cells, checks))
    tabled = [c for c in cells if any(_row([c], r.where) for t in tables for r in t.rows)]
    untabled = [c for c in cells if c not in tabled and not c.get("reference")]
    if untabled:
        keys = [
            k
            for k in ("algo", "start", "n_agents", "n_targets", "omega2")
            if len({str(c["where"].get(k)) for c in untabled}) > 1
        ]
        parts.append("**Our cells (no paper table; the paper shows them as figures only)**\n")
        parts.append(cells_markdown(untabled, keys or ["algo"]))
    refs = [c for c in cells if c.get("reference")]
    if refs:
        parts.append("**Heuristic references (no paper row) beside every algorithm, ours**\n")
        parts.append(cells_markdown(cells, ["algo"]))
    claim_rows = [c for c in checks if c["kind"] != "value"]
    if claim_rows:
        parts.append("**Claims**\n")
        parts.append(claims_markdown(checks, paper))
    return "\n\n".join(parts) + "\n"
