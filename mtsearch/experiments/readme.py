"""The README's short results table (paper vs ours), written between two marker comments.

It reads the same results/<section>/metrics.json that REPORT.md reads, under the paper profile
only; without such results it says so in one line and prints no number.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mtsearch.experiments.bands import (
    CANNOT_JUDGE,
    NOT_REPRODUCED,
    REPRODUCED,
    make_lookup,
    value_check_id,
)
from mtsearch.experiments.readings_study import load_readings, readings_summary
from mtsearch.experiments.report import load_sections
from mtsearch.experiments.tables import MARK, fmt_stat
from mtsearch.paper import BANDED, Paper, load_paper

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"
PROFILE = "paper"
# The headline row of Tables 2-4: the best row (Tables 2-3), the 5-agent 15-target row of
# Table 4 (its 3-agent one is Table 3's); then every row of Table 5, the algorithm comparison.
HEADLINES = (
    ("table2", {"omega2": 0.9}),
    ("table3", {"omega2": 0.95}),
    ("table4", {"n_agents": 5, "n_targets": 15}),
)
FULL_TABLES = ("table5",)
DIGITS = {"succ": 1, "avg_tgt": 2, "rate_tgt": 1}


class ReadmeError(ValueError):
    """The README lacks a well-formed pair of result markers."""


def _verdict(checks: Mapping[str, Mapping[str, Any]], ids: Sequence[tuple[str, str]]) -> str:
    got = [(m, checks[i]["verdict"]) for m, i in ids if i in checks]
    bad = [m for m, v in got if v == NOT_REPRODUCED]
    if bad:
        return f"{MARK[NOT_REPRODUCED]} ({', '.join(bad)})"
    if len(got) < len(ids) or any(v == CANNOT_JUDGE for _, v in got):
        return MARK[CANNOT_JUDGE]
    return MARK[REPRODUCED]


def results_table(results_dir: str | Path, report_link: str, paper: Paper | None = None) -> str:
    """Markdown for the README: Tables 2-4 headline rows and Table 5, paper vs ours (± 95 %
    CI), verdict."""
    paper = paper or load_paper()
    sections = load_sections(Path(results_dir), PROFILE)
    link = f"Full report, every table, figure and claim: [{report_link}]({report_link})."
    if not sections:
        return (
            "No paper-profile results yet (`make reproduce` with PROFILE=paper writes them); "
            f"nothing to compare. {link}"
        )
    lookup = make_lookup({s: d["cells"] for s, d in sections.items()}, "paper")
    checks = {c["id"]: c for d in sections.values() for c in d["checks"]}
    header = ["table row"]
    for m in BANDED:
        header += [f"{m} paper", f"{m} ours [95 % CI]"]
    header.append("verdict (SPEC §6)")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    rows = [(tid, paper.tables[tid].row(sel)) for tid, sel in HEADLINES]
    rows += [(tid, row) for tid in FULL_TABLES for row in paper.tables[tid].rows]
    for tid, row in rows:
        table = paper.tables[tid]
        cols = [f"Table {tid.removeprefix('table')}: {row.label}"]
        ids = []
        for m in BANDED:
            paper_v = f"{row.values[m]:g}" if m in row.values else "—"
            stat = lookup(table.section, row.where, m) if table.section in sections else None
            cols += [paper_v, fmt_stat(stat, DIGITS[m])]
            if m in row.values:
                ids.append((m, value_check_id(row, m)))
        if table.section not in sections:
            cols.append(f"{MARK[CANNOT_JUDGE]} (§{table.section} not run yet)")
        else:
            cols.append(_verdict(checks, ids))
        lines.append("| " + " | ".join(cols) + " |")
    note = (
        "Ours: paper protocol (51 greedy checkpoint episodes per run, pooled over seeds). "
        "A dash: the paper's table has no such column, or we have no runs."
    )
    verdict = readings_summary(load_readings(Path(results_dir), PROFILE))
    return "\n".join(lines) + f"\n\n{note} {link}\n\n{verdict}"


def replace_block(text: str, block: str) -> str:
    """`text` with everything between the markers replaced by `block` (markers kept)."""
    n_begin, n_end = text.count(BEGIN), text.count(END)
    if n_begin != 1 or n_end != 1:
        raise ReadmeError(
            f"README needs exactly one {BEGIN} and one {END} line (found {n_begin} and {n_end}); "
            "add them under its '## Results' heading"
        )
    start, stop = text.index(BEGIN), text.index(END)
    if stop < start:
        raise ReadmeError(f"README: {END} comes before {BEGIN}")
    return text[: start + len(BEGIN)] + "\n" + block.strip("\n") + "\n" + text[stop:]


def write_readme_results(
    readme: str | Path, results_dir: str | Path, report_link: str = "results/REPORT.md"
) -> Path:
    """Rewrite the README's results block from the paper-profile results in `results_dir`."""
    readme = Path(readme)
    if not readme.exists():
        raise ReadmeError(f"{readme}: no such README")
    text = readme.read_text()
    new = replace_block(text, results_table(results_dir, report_link))
    if new != text:
        tmp = readme.with_suffix(readme.suffix + ".tmp")
        tmp.write_text(new)
        tmp.replace(readme)
    return readme
