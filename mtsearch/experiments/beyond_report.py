"""The REPORT section of SPEC §7's study: what a reader learns, as sentences computed from
beyond/metrics.json (so they are right whatever the numbers are), then its tables.

Every finding reads the final protocol (the trained policy's greedy episodes): the question is
how well a policy does once trained, not how fast it learnt. A difference is beyond the seeds'
noise when the 95 % bootstrap CI of the difference of per-seed means excludes 0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.experiments import bands
from mtsearch.experiments.beyond import (
    CEILING,
    CONDITION_NAMES,
    CYCLE,
    LEARNERS,
    MOVING,
    OBSTACLES,
    QMIX_NOTE,
    ROW_NAMES,
    SELECTED_ROW,
    STATIC,
    WALK,
    records_by,
)

PROTOCOL = "final"
TITLE = "Beyond the paper: moving targets and obstacles"
Records = Mapping[tuple[str, str], Mapping[str, Any]]


def _stat(rec: Mapping[str, Any], metric: str, protocol: str = PROTOCOL) -> Mapping[str, Any]:
    return rec[protocol][metric]


def _mean(rec: Mapping[str, Any], metric: str, protocol: str = PROTOCOL) -> float:
    return float(_stat(rec, metric, protocol)["mean"])


def _seeds(rec: Mapping[str, Any], metric: str) -> list[float]:
    return list(_stat(rec, metric)["per_seed"])


def _change(a: Mapping[str, Any], b: Mapping[str, Any], metric: str) -> tuple[float, float, float]:
    """a − b of the per-seed means, with its 95 % bootstrap CI."""
    return bands.difference_ci(_seeds(a, metric), _seeds(b, metric))


def _ci(d: tuple[float, float, float]) -> str:
    return f"{d[0]:+.1f} points [95 % CI {d[1]:+.1f}, {d[2]:+.1f}]"


def _verb(d: tuple[float, float, float], down: str, up: str, flat: str) -> str:
    return down if d[2] < 0 else up if d[1] > 0 else flat


def _missing(recs: Records, pairs: Sequence[tuple[str, str]]) -> list[str]:
    return [f"{row} under {cond}" for cond, row in pairs if (cond, row) not in recs]


def _not_yet(what: str, missing: Sequence[str]) -> str:
    shown = ", ".join(missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")
    return f"{what}: cannot be judged yet, not run: {shown}."


def _speed(cond: str, speeds: Mapping[str, float]) -> str:
    return "static" if cond == STATIC else f"{speeds[cond]:g}·V_R"


def ceiling_sentence(data: Mapping[str, Any]) -> str:
    """How fast sweep-cover (the static task's ceiling) decays as the random walk speeds up."""
    recs = records_by(data)
    what = f"How fast the static ceiling ({CEILING}) decays as targets move"
    missing = _missing(recs, [(c, CEILING) for c in WALK])
    if missing:
        return _not_yet(what, missing)
    speeds = {c["name"]: c["walk_speed"] for c in data["conditions"] if c["name"] in WALK}
    cells = [recs[(c, CEILING)] for c in WALK]
    succ = [_mean(r, "succ") for r in cells]
    slope = float(np.polyfit([speeds[c] for c in WALK], succ, 1)[0]) * 0.1
    d_succ = _change(cells[-1], cells[0], "succ")
    d_rate = _change(cells[-1], cells[0], "rate_tgt")
    fastest = _speed(WALK[-1], speeds)
    verb = _verb(d_succ, "falls", "rises", "does not move beyond the seeds' noise")
    path = ", ".join(f"{s:.1f} % {_speed(c, speeds)}" for c, s in zip(WALK, succ, strict=True))
    rates = f"{_mean(cells[0], 'rate_tgt'):.1f} % to {_mean(cells[-1], 'rate_tgt'):.1f} %"
    return (
        f"The static ceiling ({CEILING}) {verb} as targets move: its succ is {path} under the "
        f"random walk, {_ci(d_succ)} from static to {fastest}, {slope:+.1f} points per "
        f"0.1·V_R on a least-squares line; its rate_tgt goes from {rates} ({_ci(d_rate)})."
    )


def degradations(data: Mapping[str, Any], conditions: Sequence[str]) -> list[dict[str, Any]]:
    """Each learner with all cells stored: its mean change from the static task over
    `conditions`, per seed (seeds paired by their number) and overall, least degraded first."""
    recs = records_by(data)
    out = []
    for row in LEARNERS:
        if any((c, row) not in recs for c in (STATIC, *conditions)):
            continue
        entry: dict[str, Any] = {"row": row}
        for metric in ("rate_tgt", "succ"):
            base = np.array(_seeds(recs[(STATIC, row)], metric), dtype=float)
            moved = np.mean([_seeds(recs[(c, row)], metric) for c in conditions], axis=0)
            entry[metric] = (moved - base).tolist()
        out.append(entry)
    return sorted(out, key=lambda e: -float(np.mean(e["rate_tgt"])))


def degradation_sentence(data: Mapping[str, Any], conditions: Sequence[str], how: str) -> str:
    """Which learner's rate_tgt falls least from the static task over `conditions`."""
    what = f"Which learner degrades least {how}"
    ranked = degradations(data, conditions)
    if not ranked:
        missing = _missing(
            records_by(data), [(c, r) for r in LEARNERS for c in (STATIC, *conditions)]
        )
        return _not_yet(what, missing)
    best = ranked[0]
    mean = float(np.mean(best["rate_tgt"]))
    state = "degrades least" if mean < 0 else "degrades least (it does not degrade)"
    text = (
        f"{how.capitalize()}, {best['row']} {state}: its rate_tgt changes by {mean:+.1f} points "
        f"on average over {', '.join(conditions)} against the static task (succ "
        f"{float(np.mean(best['succ'])):+.1f})"
    )
    if len(ranked) > 1:
        second = ranked[1]
        d = bands.difference_ci(best["rate_tgt"], second["rate_tgt"])
        noise = "" if d[1] > 0 else ", within the seeds' noise"
        others = "; ".join(f"{e['row']} {float(np.mean(e['rate_tgt'])):+.1f}" for e in ranked[1:])
        text += f", ahead of {second['row']} by {_ci(d)}{noise} (the others: {others})"
    left = [r for r in LEARNERS if r not in {e["row"] for e in ranked}]
    if left:
        text += f"; not yet run in every condition: {', '.join(left)}"
    return text + "."


def cycle_comparisons(data: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Every stored (learner, condition) pair against sweep-cycle in the same condition."""
    recs = records_by(data)
    out = []
    for cond in CONDITION_NAMES:
        if (cond, CYCLE) not in recs:
            continue
        for row in LEARNERS:
            if (cond, row) not in recs:
                continue
            d = {
                m: _change(recs[(cond, row)], recs[(cond, CYCLE)], m) for m in ("succ", "rate_tgt")
            }
            out.append(
                {"row": row, "condition": cond, **d, "beats": any(v[1] > 0 for v in d.values())}
            )
    return out


def cycle_sentence(data: Mapping[str, Any]) -> str:
    """Whether any learner beats the cyclic sweep in any condition, and where."""
    what = f"Whether any learner beats the cyclic sweep ({CYCLE})"
    pairs = cycle_comparisons(data)
    n_all = len(LEARNERS) * len(CONDITION_NAMES)
    if not pairs:
        want = [(c, r) for c in CONDITION_NAMES for r in (CYCLE, *LEARNERS)]
        return _not_yet(what, _missing(records_by(data), want))
    rule = (
        "beating = the 95 % CI of the learner's succ or rate_tgt minus the sweep's in the same "
        "condition lies above 0"
    )
    wins = [p for p in pairs if p["beats"]]
    if wins:
        listed = "; ".join(
            f"{p['row']} under {p['condition']} (Δ succ {_ci(p['succ'])}, Δ rate_tgt "
            f"{_ci(p['rate_tgt'])})"
            for p in wins
        )
        text = (
            f"A learner beats the cyclic sweep ({CYCLE}) in {len(wins)} of the {len(pairs)} "
            f"(learner, condition) pairs run ({rule}): {listed}"
        )
    else:
        close = max(pairs, key=lambda p: p["rate_tgt"][0])
        text = (
            f"No learner beats the cyclic sweep ({CYCLE}) in any of the {len(pairs)} "
            f"(learner, condition) pairs run ({rule}); the closest is {close['row']} under "
            f"{close['condition']}, Δ rate_tgt {_ci(close['rate_tgt'])}, Δ succ "
            f"{_ci(close['succ'])}"
        )
    left = n_all - len(pairs)
    if left:
        text += f"; {left} {'pair is' if left == 1 else 'pairs are'} not run yet"
    return text + "."


def findings(data: Mapping[str, Any]) -> list[str]:
    """The section's sentences, each computed from the cells (or saying it cannot be judged)."""
    return [
        ceiling_sentence(data),
        degradation_sentence(data, MOVING, "as targets move"),
        degradation_sentence(data, OBSTACLES, "among obstacles"),
        cycle_sentence(data),
    ]


# --- tables --------------------------------------------------------------------------------


def _cell_text(rec: Mapping[str, Any] | None, metric: str, protocol: str) -> str:
    if rec is None:
        return "not run"
    st = rec[protocol].get(metric)
    if st is None or st.get("mean") is None:
        return "—"
    lo, hi = st.get("lo"), st.get("hi")
    ci = "" if lo is None or hi is None else f" [{lo:.1f}, {hi:.1f}]"
    return f"{st['mean']:.1f}{ci}"


def metric_table(data: Mapping[str, Any], metric: str, protocol: str, conditions=None) -> str:
    """Rows × conditions: mean and 95 % stratified-bootstrap CI of one metric."""
    recs = records_by(data)
    conditions = list(conditions or CONDITION_NAMES)
    lines = ["| algorithm | " + " | ".join(conditions) + " |", "|" + "---|" * (1 + len(conditions))]
    for row in ROW_NAMES:
        cols = [_cell_text(recs.get((c, row)), metric, protocol) for c in conditions]
        lines.append(f"| {row} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


def _grid_table(data: Mapping[str, Any]) -> str:
    lines = ["| condition | task |", "|---|---|"]
    lines += [f"| {c['name']} | {c['what']} |" for c in data["conditions"]]
    lines += ["", "| algorithm | what | learns |", "|---|---|---|"]
    lines += [
        f"| {r['name']} | {r['what']} | {'yes' if r['learner'] else 'no'} |" for r in data["rows"]
    ]
    return "\n".join(lines)


def beyond_markdown(data: Mapping[str, Any] | None, profile: str = "paper") -> str:
    """The REPORT section: state of the study, what a reader learns, the tables, the figures."""
    if data is None:
        budget = "the paper budget" if profile == "paper" else f"the {profile} profile"
        return (
            f"The study has not run at {budget} yet (`make reproduce SECTION=beyond"
            + ("" if profile == "paper" else f" PROFILE={profile}")
            + "`): no numbers are reported here, and none of its questions can be judged.\n"
        )
    b = data["budget"]
    parts = [
        "SPEC §7, the future work of the paper's §6, in Table 5's configuration (distributed "
        f"start, 3 agents × 15 targets): {b['episodes']} episodes × {b['seeds']} seeds per "
        f"cell, T_max = {b['max_steps']}. The static task's cells are the stored Table 5 runs "
        f"(first seeds); {SELECTED_ROW}'s are the readings study's confirmation runs, on its "
        "fresh seeds, under that cell's edge rule (reflect) in every condition. " + QMIX_NOTE,
    ]
    if data["profile"] != "paper":
        parts.append(
            "> **Not the paper's budget.** A smoke run of the pipeline: these numbers say "
            "nothing about moving targets or obstacles."
        )
    if data.get("not_run"):
        n = len(data["not_run"])
        parts.append(f"**Partly run**: {n} of {n + len(data['cells'])} cells not trained yet.")
    parts += [
        _grid_table(data),
        f"**What a reader learns** ({PROTOCOL} protocol: the trained policies' greedy episodes)",
        "\n".join(f"- {s}" for s in findings(data)),
    ]
    for protocol in (PROTOCOL, "paper"):
        for metric in ("succ", "rate_tgt"):
            parts += [
                f"**{metric}, {protocol} protocol** (%, mean [95 % stratified-bootstrap CI])",
                metric_table(data, metric, protocol),
            ]
    parts += [
        f"**SPEC §7's metrics, {PROTOCOL} protocol**: obstacle contacts per episode",
        metric_table(data, "avg_contacts", PROTOCOL, OBSTACLES),
        "step at which the last target was found",
        metric_table(data, "avg_last_find", PROTOCOL, (*MOVING, *OBSTACLES)),
    ]
    figs = data.get("figures", {})
    for key, rel in sorted(figs.items()):
        parts.append(
            f"*{key}*\n\n![{key}](beyond/{rel})"
            if rel.endswith(".png")
            else f"[{key}](beyond/{rel})"
        )
    return "\n\n".join(parts) + "\n"
