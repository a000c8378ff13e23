"""REPORT.md: per table and figure, ours against the paper, and a verdict per claim."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mtsearch.experiments import ceiling, conciseness, references
from mtsearch.experiments.bands import (
    CANNOT_JUDGE,
    NOT_REPRODUCED,
    REPRODUCED,
    load_deviations,
)
from mtsearch.experiments.beyond import load_beyond
from mtsearch.experiments.beyond_report import TITLE as BEYOND_TITLE
from mtsearch.experiments.beyond_report import beyond_markdown
from mtsearch.experiments.grids import MODEL_NOTEBOOKS, RUNNABLE, SECTIONS, get_profile
from mtsearch.experiments.readings_study import load_readings, readings_summary
from mtsearch.experiments.readings_study import report_markdown as readings_report
from mtsearch.experiments.sensitivity import (
    load_sensitivity,
    sensitivity_markdown,
    sensitivity_summary,
)
from mtsearch.experiments.tables import (
    MARK,
    claim_text,
    claims_markdown,
    section_markdown,
    verdict_counts,
)
from mtsearch.paper import Paper, load_paper
from mtsearch.runs import RunStore

TITLES = {
    "5.2.1": "§5.2.1 ω₂ (Tables 2–3, Figs 8–9)",
    "5.2.2": "§5.2.2 number of agents (Figs 10–11)",
    "5.2.3": "§5.2.3 number of targets (Table 4, Fig 12)",
    "5.3": "§5.3 trajectories (Figs 13–14)",
    "5.4": "§5.4 other algorithms (Table 5, Figs 15–16)",
}
MODEL_TITLES = {
    "3": "§3 the search model (Eq. 1–10)",
    "4": "§4 the improved REINFORCE (Algorithms 1–2, Eq. 11–21)",
}
RANK_METRICS = ("succ", "rate_tgt", "avg_tgt")
# The paper's claims beyond its tables (and ours on the heuristic references), each by the
# checks (paper.json claim ids) that decide it.
HEADLINE_CLAIMS = (
    (
        "adding λ beats ω₂ = 1 (§5.2.1)",
        "5.2.1",
        (
            "5.2.1-lambda-beats-original-centralized",
            "5.2.1-lambda-more-targets-centralized",
            "5.2.1-lambda-more-targets-distributed",
        ),
    ),
    (
        "ω₂ = 0.90 best centralized",
        "5.2.1",
        ("5.2.1-best-centralized-succ", "5.2.1-best-centralized-jstar"),
    ),
    (
        "ω₂ = 0.95 best distributed",
        "5.2.1",
        (
            "5.2.1-best-distributed-succ",
            "5.2.1-best-distributed-avg-tgt",
            "5.2.1-best-distributed-jstar",
        ),
    ),
    (
        "multiple agents beat one for many targets (§5.2.2)",
        "5.2.2",
        ("5.2.2-multi-beat-single-avg-tgt", "5.2.2-multi-beat-single-succ"),
    ),
    (
        "success and target rate grow with N_T up to 15 (§5.2.3)",
        "5.2.3",
        (
            "5.2.3-best-at-15-succ-3",
            "5.2.3-best-at-15-succ-5",
            "5.2.3-best-at-15-rate-3",
            "5.2.3-best-at-15-rate-5",
        ),
    ),
    (
        "improved REINFORCE first in Table 5 on succ and rate_tgt",
        "5.4",
        ("5.4-ranking-succ", "5.4-reinforce-first-rate"),
    ),
    ("QMIX second in Table 5", "5.4", ("5.4-qmix-second-succ", "5.4-qmix-second-rate")),
    ("MAVEN last in Table 5", "5.4", ("5.4-maven-last-avg-tgt",)),
    (
        "the heuristic sweep (and random) against all of them (ours, not the paper's)",
        "5.4",
        (references.CLAIM_ID,),
    ),
)


def load_sections(results_dir: Path, profile: str) -> dict[str, dict[str, Any]]:
    out = {}
    for sec in SECTIONS:
        path = results_dir / sec / "metrics.json"
        if path.exists():
            data = json.loads(path.read_text())
            if data.get("profile") == profile:
                out[sec] = data
    return out


def sweep_ranking(cells: Sequence[Mapping[str, Any]], metric: str) -> list[tuple[str, float]]:
    """Algorithms of §5.4 sorted by our paper-protocol mean of `metric`, best first."""
    pairs = []
    for c in cells:
        m = c["paper"].get(metric, {}).get("mean")
        if m is not None and math.isfinite(m):
            pairs.append((c["where"]["algo"], float(m)))
    return sorted(pairs, key=lambda p: -p[1])


def _heuristics(cells: Sequence[Mapping[str, Any]]) -> str:
    lines = []
    for metric in RANK_METRICS:
        ranked = sweep_ranking(cells, metric)
        if not ranked:
            continue
        order = " > ".join(f"{a} {v:.2f}" for a, v in ranked)
        names = [a for a, _ in ranked]
        where = [
            f"{h} is #{names.index(h) + 1} of {len(names)}"
            for h in ("sweep", "random")
            if h in names
        ]
        lines.append(f"- {metric} (paper protocol, ours): {order}; " + "; ".join(where))
    return "\n".join(lines)


def _unrun_claims(section: str, paper: Paper) -> str:
    """Every claim of a section that was not run, each 'cannot be judged' with the reason."""
    reason = f"no runs of §{section} under this profile"
    rows = [
        {"id": c.id, "kind": c.kind, "verdict": CANNOT_JUDGE, "detail": reason}
        for c in paper.claims_of(section)
    ]
    if section == "5.4":
        ref = {"id": references.CLAIM_ID, "kind": "greater", "verdict": CANNOT_JUDGE}
        rows.append({**ref, "detail": reason})
    return claims_markdown(rows, paper) if rows else ""


def _combined(verdicts: Sequence[str]) -> str:
    if NOT_REPRODUCED in verdicts:
        return NOT_REPRODUCED
    if not verdicts or CANNOT_JUDGE in verdicts:
        return CANNOT_JUDGE
    return REPRODUCED


def headline_claims_markdown(
    checks: Sequence[Mapping[str, Any]], sections: Mapping[str, Any]
) -> str:
    """One line per headline claim: the checks behind it and their combined verdict."""
    by_id = {c["id"]: c for c in checks}
    rows = []
    for text, section, ids in HEADLINE_CLAIMS:
        got = [by_id[i] for i in ids if i in by_id]
        if section not in sections:
            verdict, why = CANNOT_JUDGE, f"§{section} not run under this profile"
        else:
            verdict = _combined([c["verdict"] for c in got])
            missing = [i for i in ids if i not in by_id]
            why = f"checks missing: {', '.join(missing)}" if missing else ""
        parts = [f"{i}: {by_id[i]['verdict']}" if i in by_id else i for i in ids]
        detail = "; ".join(parts) + (f" ({why})" if why else "")
        rows.append(f"| {text} | {MARK[verdict]} | {detail} |")
    head = ["| claim | verdict | checks (see the sections below) |", "|---|---|---|"]
    return "\n".join(head + rows)


def model_markdown(results_dir: Path) -> list[str]:
    """Links to the executed §3 and §4 notebooks and their figures, where they exist."""
    lines = ["## §3–4 the model and the algorithm (notebooks, no paper results to judge)", ""]
    for sec, name in MODEL_NOTEBOOKS.items():
        stem = Path(name).stem
        if not (results_dir / "notebooks" / name).exists():
            lines.append(
                f"- {MODEL_TITLES[sec]}: not executed yet (`make reproduce SECTION={sec}`)"
            )
            continue
        figs = sorted((results_dir / stem / "figures").glob("*.png"))
        shown = ", ".join(f"[{f.stem}]({stem}/figures/{f.name})" for f in figs) or "none"
        lines.append(
            f"- {MODEL_TITLES[sec]}: [notebooks/{name}](notebooks/{name}); figures {shown}"
        )
    return [*lines, ""]


def _count_row(name: str, c: Mapping[str, int], status: str) -> str:
    n = (c[REPRODUCED], c[NOT_REPRODUCED], c[CANNOT_JUDGE])
    return f"| {name} | {n[0]} | {n[1]} | {n[2]} | {status} |"


def build_report(
    results_dir: str | Path,
    profile: str,
    paper: Paper | None = None,
    timings: Mapping[str, Any] | None = None,
    deviations_path: str | Path | None = None,
) -> str:
    results_dir = Path(results_dir)
    paper = paper or load_paper()
    prof = get_profile(profile)
    sections = load_sections(results_dir, profile)
    deviations = load_deviations(deviations_path or results_dir / "deviations.json")
    reasons = reason_ids(deviations)
    lines = ["# Reproduction report: Wang & Fang, §5", ""]
    lines.append(
        f"Profile **{profile}**: M_e = {prof.episodes} episodes, T_max = {prof.max_steps}, "
        f"seeds per section {prof.seeds}."
    )
    if profile != "paper":
        lines.append(
            "\n> **Not the paper's budget.** This is a smoke run of the pipeline; its numbers "
            "say nothing about whether the paper reproduces."
        )
    lines += [
        "",
        f"Ours = paper protocol (SPEC §3: {prof.checkpoints or 51} checkpoints per run, ε = 0), "
        "mean and 95 % "
        "bootstrap CI over seeds; the final protocol (greedy episodes of the trained policy) "
        "beside. Verdicts follow SPEC §6: succ, avg_tgt and rate_tgt reproduce when the paper's "
        "value lies in our CI widened to at least ±10 points (±10 % of N_T for avg_tgt); "
        "reward and time columns are shown without a band. An ordering claim reproduces when "
        "our means agree on every compared pair, is not reproduced when the 95 % CI of a "
        "difference lies at or below zero (one such pair refutes it, even while other pairs "
        "are not trained yet), and cannot be judged when a pair has no runs or our seeds "
        "cannot separate the cells. The paper's avg_time unit is unknown: ours is the mean "
        "episode length in steps.",
        "",
    ]
    all_checks = [c for d in sections.values() for c in d["checks"]]
    counts = verdict_counts(all_checks)
    lines += ["## Summary", ""]
    lines.append("| section | reproduced | not reproduced | cannot be judged | status |")
    lines.append("|---|---|---|---|---|")
    for sec in SECTIONS:
        if sec in sections:
            c = verdict_counts(sections[sec]["checks"])
            n_out = len(sections[sec].get("not_run", []))
            n_cells = n_out + len(sections[sec]["cells"])
            n_training = len(sections[sec].get("training", {}))
            status = f"partly run: {n_out} of {n_cells} cells not trained yet" if n_out else "run"
            if n_training:
                status += f" ({n_training} of them in training)"
            lines.append(_count_row(sec, c, status))
        else:
            lines.append(f"| {sec} | – | – | – | not run under this profile: cannot be judged |")
    lines.append(_count_row("all", counts, ""))
    lines.append("")
    sens = load_sensitivity(results_dir, profile)
    lines += ["## The paper's claims beyond its tables", ""]
    lines += [headline_claims_markdown(all_checks, sections), ""]
    lines += [sensitivity_summary(sens), ""]
    study = load_readings(results_dir, profile)
    lines += [readings_summary(study), ""]
    lines += model_markdown(results_dir)
    for sec in SECTIONS:
        lines += [f"## {TITLES[sec]}", ""]
        if sec not in sections:
            lines += [
                "Not run under this profile: every claim of this section cannot be judged yet.",
                "",
                _unrun_claims(sec, paper),
                "",
            ]
            continue
        data = sections[sec]
        checks = []
        for c in data["checks"]:
            c = dict(c)
            if c["id"] in deviations:
                rid = reasons[deviations[c["id"]]["reason"]]
                c["detail"] = f"{c['detail']} — recorded deviation {_cite(rid)}"
            checks.append(c)
        not_run, training = data.get("not_run", []), data.get("training", {})
        lines.append(section_markdown(sec, data["cells"], checks, paper, not_run, training))
        if sec == "5.4":
            lines += [
                "**How the heuristic references compare with every learner** "
                f"(claim {references.CLAIM_ID}; Δ = reference − learner, paper protocol)",
                "",
                references.comparison_markdown(data["cells"]),
                "",
                _heuristics(data["cells"]),
                "",
                f"**How concise each trajectory is** (claim {conciseness.CLAIM_ID}, our measure: "
                f"{conciseness.METRIC} = share of agent steps whose detection disk senses no "
                "ground unsensed before, in each run's recorded best final-protocol episode; "
                "lower is more concise)",
                "",
                conciseness.concise_markdown(data["cells"]),
                "",
                "**Distance to the task's ceiling** (ours, not the paper's: every Table 5 "
                f"algorithm against {ceiling.CEILING}, the sweep whose lanes cover the whole "
                "area; Δ = algorithm − sweep, final protocol)",
                "",
                ceiling.ceiling_markdown(data["cells"], RunStore(Path(results_dir) / "runs")),
                "",
            ]
        figs = data.get("figures", {})
        if figs:
            lines.append(
                "Figures: " + ", ".join(f"[{k}]({sec}/{v})" for k, v in sorted(figs.items()))
            )
            lines.append("")
            for k, v in sorted(figs.items()):
                if v.endswith(".png"):
                    title = paper.figures.get(k.split("_")[0], {}).get("title", "")
                    lines += [
                        f"*{k}* (paper: {title})" if title else f"*{k}*",
                        "",
                        f"![{k}]({sec}/{v})",
                        "",
                    ]
            lines.append("")
    lines += ["## Why the improved REINFORCE misses Table 3 under SPEC's reading", ""]
    lines.append(readings_report(study, Path(results_dir)))
    lines += ["## Sensitivity to the readings of SPEC §1–3 (Table 3)", ""]
    lines.append(sensitivity_markdown(sens))
    lines += [f"## {BEYOND_TITLE}", ""]
    lines.append(beyond_markdown(load_beyond(results_dir, profile), profile))
    lines += ["## Recorded deviations", ""]
    lines += deviations_markdown(deviations, reasons, paper)
    if timings:
        lines += _timings_table(timings)
    return "\n".join(lines)


def reason_ids(deviations: Mapping[str, Mapping[str, Any]]) -> dict[str, str]:
    """Reason text -> D1, D2, … by first use in deviations.json's record order. Many checks
    share one reason; the deviations tool only appends records and revises texts in place, so
    a reason keeps its id as records arrive."""
    ids: dict[str, str] = {}
    for rec in deviations.values():
        ids.setdefault(rec["reason"], f"D{len(ids) + 1}")
    return ids


def _cite(rid: str) -> str:
    return f"[{rid}](#deviation-reasons)"  # GitHub's anchor of the heading below


def _rounded(value: Any) -> str:
    """A record's number or list of numbers at two decimals (the checks store full floats)."""
    if isinstance(value, float):
        return f"{value:.2f}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_rounded(v) for v in value) + "]"
    return str(value)


def _claim_said(record: Mapping[str, Any], paper: Paper) -> str:
    """A claim's text as the sections show it now; a record keeps the text of when its numbers
    were last refreshed."""
    try:
        return claim_text(record["claim"], paper)[0]
    except KeyError:
        return record["paper"]


def deviations_markdown(
    deviations: Mapping[str, Mapping[str, Any]], reasons: Mapping[str, str], paper: Paper
) -> list[str]:
    """One row per recorded check citing its reason's id, then each reason and its evidence
    once."""
    if not deviations:
        return ["None recorded (results/deviations.json is empty).", ""]
    lines = [
        "Each failing check names the id of its reason; the reasons and their evidence follow "
        "the table.",
        "",
        "| claim | paper | ours | CI | reason |",
        "|---|---|---|---|---|",
    ]
    for d in deviations.values():
        said = _claim_said(d, paper) if isinstance(d["paper"], str) else _rounded(d["paper"])
        cols = [d["claim"], said, _rounded(d["ours"]), _rounded(d["ci"])]
        lines.append("| " + " | ".join([*cols, _cite(reasons[d["reason"]])]) + " |")
    lines += ["", "### Deviation reasons", ""]
    for text, rid in reasons.items():
        recs = [d for d in deviations.values() if d["reason"] == text]
        evidence = "; ".join(dict.fromkeys(d["evidence"] for d in recs))
        n = len(recs)
        lines.append(
            f"- **{rid}** ({n} check{'s' if n > 1 else ''}): {text} *Evidence:* {evidence}"
        )
    return [*lines, ""]


def _timings_table(timings: Mapping[str, Any]) -> list[str]:
    """Wall time per section (timings.json): the calls' training time, the notebook, and the
    compute the stored runs took (summed over runs, so parallel workers add up)."""
    lines = [
        "## Wall time on this machine",
        "",
        "Training time sums the `make reproduce` calls that trained the section (resumed or one "
        "algorithm at a time); run compute sums the stored runs' own training time.",
        "",
        "| section | runs stored | training (h) | notebook (s) | run compute (h) | workers |",
        "|---|---|---|---|---|---|",
    ]
    order = [s for s in RUNNABLE if s in timings] + [s for s in timings if s not in RUNNABLE]
    for sec in order:
        t = timings[sec]
        stored = f"{t['runs_stored']} of {t['runs']}" if "runs_stored" in t else t.get("runs", "—")
        train = "—"  # a notebook-only section (§3, §4) trains nothing
        if "train_s" in t:
            train = f"{t['train_s'] / 3600:.2f}" + (
                " (incl. an unfinished call)" if t.get("in_progress") else ""
            )
        compute = f"{t['run_wall_s'] / 3600:.2f}" if "run_wall_s" in t else "—"
        lines.append(
            f"| {sec} | {stored} | {train} | {t.get('notebook_s', 0.0):.1f} | {compute} "
            f"| {t.get('workers', '—')} |"
        )
    lines.append("")
    return lines


def write_report(results_dir: str | Path, profile: str, **kwargs: Any) -> Path:
    results_dir = Path(results_dir)
    text = build_report(results_dir, profile, **kwargs)
    path = results_dir / "REPORT.md"
    results_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def summary_rows(
    results_dir: str | Path, profile: str, paper: Paper | None = None
) -> list[list[str]]:
    """Terminal summary: one row per banded table value, ours vs paper and the verdict."""
    paper = paper or load_paper()
    rows = []
    for sec, data in load_sections(Path(results_dir), profile).items():
        for c in data["checks"]:
            ours = c["ours"]
            if c["kind"] == "value":
                ours_s = f"{ours:.2f}" if isinstance(ours, int | float) else "—"
                rows.append([sec, c["id"], f"{c['paper']:g}", ours_s, c["verdict"]])
            else:
                rows.append([sec, c["id"], "claim", "", c["verdict"]])
    sens = load_sensitivity(Path(results_dir), profile)
    if sens is not None:
        state = "shift reported" if sens["full"]["shifts"] else "full budget not run"
        rows.append(["sensitivity", "selected readings", "", ", ".join(sens["selected"]), state])
    study = load_readings(Path(results_dir), profile)
    if study is not None:
        reached = ", ".join(study.get("reached", [])) or "none"
        state = "full budget run" if study["full"] else "full budget not run"
        rows.append(["readings", "reach Table 3 ω₂ = 0.95", "", reached, state])
    return rows
