"""Improved REINFORCE under the readings SPEC §2.1 leaves open (S1-S6), pre-registered in
docs/readings_study.md: a screen of every reading on the Table 3 configuration, scored by its
distance to the paper's row, then the three nearest at the full budget, judged by SPEC §6's
band. The two stages and the run store are those of the sensitivity study (`sensitivity`).

Outputs: <results_dir>/readings/metrics.json.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mtsearch.algos.bandit import bandit_table
from mtsearch.algos.entropy import UNIFORM_3, final_policy_entropy
from mtsearch.experiments import joint_readings
from mtsearch.experiments.grids import (
    READINGS_SECTION,
    SECTIONS,
    section_cells,
)
from mtsearch.experiments.readings_score import fmt_metric, paper_row, score_row
from mtsearch.experiments.sensitivity import (
    DEFAULT,
    Reading,
    Study,
    _band_checks,
    _records,
    full_cells,
    load_study,
    run_study,
    screening_cells,
    select_from_store,
    study_header,
)
from mtsearch.runs import RunStore

N_SELECTED = 3
REINFORCE_ALGOS = ("reinforce-ap", "reinforce")
FULL_METRICS = ("succ", "avg_tgt", "rate_tgt", "avg_rew", "J_star")
_FRAMEWORK = {
    "preference_action": "sample",
    "log_prob": "behaviour",
    "eval_action": "sample",
    "eps_schedule": "decay",
    "loss_norm": "steps_agents",
    "grad_clip": None,
}
READINGS = (
    Reading(
        "s1-logp",
        "S1: a sampled from the normalised Eq. 21 score instead of its argmax; loss on log p",
        algo={"preference_action": "sample"},
    ),
    Reading(
        "s1-onpolicy",
        "S1: a sampled from the normalised Eq. 21 score; loss on log q of that score",
        algo={"preference_action": "sample", "log_prob": "behaviour"},
    ),
    Reading(
        "s2-eval-sample",
        "S2: the protocols sample a ~ p at ε = 0 instead of playing argmax p",
        algo={"eval_action": "sample"},
    ),
    Reading(
        "s3-decay",
        "S3: ε = max(0.02, 0.5 − 0.00064·episode) instead of linear 0.5 → 0",
        algo={"eps_schedule": "decay"},
    ),
    Reading(
        "s4-framework-scale",
        "S4: Eq. 19 divided by T·N_R instead of T, and no gradient clipping",
        algo={"loss_norm": "steps_agents", "grad_clip": None},
    ),
    Reading(
        "s5-centred",
        "S5: G_t centred on the episode's mean (a baseline the paper does not name)",
        algo={"returns": "centred"},
    ),
    Reading("s6-once", "S6: r_p once per contact with the edge", env={"boundary": "once"}),
    Reading(
        "s6-reflect",
        "S6: the heading reflected at the edge (the move clipped, r_p paid)",
        env={"boundary": "reflect"},
    ),
    Reading("framework", "the public framework's S1 (on-policy), S2, S3 and S4", algo=_FRAMEWORK),
    Reading(
        "default-fresh-seeds",
        "reference: SPEC's reading on three more seeds, to record its diagnostics (the "
        "default's screening runs were stored before the diagnostics existed)",
        seed_offset=3,
    ),
    Reading("random-clip", "reference: the random walk, SPEC's boundary", reference="random"),
    Reading(
        "random-once",
        "reference: the random walk, r_p once per contact",
        env={"boundary": "once"},
        reference="random",
    ),
    Reading(
        "random-reflect",
        "reference: the random walk, heading reflected at the edge",
        env={"boundary": "reflect"},
        reference="random",
    ),
)


def scores(records: Sequence[Mapping[str, Any]], stage: str) -> list[dict[str, Any]]:
    """D of every cell of `stage`, in the plan's order (default first, references last)."""
    return [score_row(r, FULL_METRICS) for r in records if r["where"].get("stage") == stage]


def select_nearest(records: Sequence[Mapping[str, Any]]) -> tuple[str, ...]:
    """The N_SELECTED ranked readings nearest the paper's row; ties to the earlier reading."""
    names = STUDY.ranked
    scored = [
        s for s in scores(records, "screen") if s["reading"] in names and s["score"] is not None
    ]
    order = sorted(scored, key=lambda s: (s["score"], names.index(s["reading"])))
    return tuple(s["reading"] for s in order[:N_SELECTED])


# Amendment 2: the random walk under each boundary rule at the full budget's seeds too.
STUDY = Study(
    READINGS_SECTION,
    READINGS,
    select_nearest,
    full_references=("random-clip", "random-once", "random-reflect"),
    build=lambda profile, store, seeds: build_data(profile, store, seeds),
    markdown=lambda data: readings_markdown(data),
    later=joint_readings.later_stages,
)


EFFECTS_FIGURE = "factorial_effects.png"
ENTROPY_EPISODES = 5  # final-protocol episodes per run (≈ 6 000 agent steps at T_max = 400)


def _run_entropies(specs, store: RunStore) -> list[float | None]:
    out = []
    for s in specs:
        run = store.load(s) if store.has(s) else None
        weighed = run is not None and run.weights
        out.append(final_policy_entropy(run, ENTROPY_EPISODES) if weighed else None)
    return out


def stored_entropies(profile, store: RunStore, seeds: int | None = None) -> list[dict[str, Any]]:
    """The final policy's entropy of every stored REINFORCE run of §5.2-5.4, per cell."""
    out = []
    seen: set[str] = set()
    for section in SECTIONS:
        for c in section_cells(section, profile, seeds):
            if c.where.get("algo") not in REINFORCE_ALGOS or c.id in seen:
                continue
            seen.add(c.id)
            ent = _run_entropies(c.specs, store)
            if any(e is not None for e in ent):
                out.append({"section": section, "where": c.where, "per_seed": ent})
    return out


def build_data(profile, store: RunStore, seeds: int | None = None) -> dict[str, Any]:
    """metrics.json of the study from the stored runs (stage (b) left empty until stored)."""
    screen_c = screening_cells(profile, seeds, STUDY)
    screen = _records(screen_c, store)
    selected = select_nearest(screen)
    full_c = full_cells(profile, selected, seeds, STUDY)
    have_full = all(store.has(s) for c in full_c for s in c.specs)
    full = _records(full_c, store) if have_full else []
    band = _band_checks(full)
    reached = sorted(
        {
            b["reading"]
            for b in band
            if b["reading"] != DEFAULT
            and all(c["verdict"] == "reproduced" for c in band if c["reading"] == b["reading"])
        }
    )
    for rec, cell in zip(screen + full, screen_c + (full_c if full else []), strict=True):
        if not cell.reference:
            rec["final_entropy"] = _run_entropies(cell.specs, store)
    return {
        **study_header(STUDY, profile, seeds),
        "cells": screen + full,
        "screen": scores(screen, "screen"),
        "selected": list(selected),
        "full": scores(full, "full"),
        "table3_band": band,
        "reached": reached,
        "stored_entropy": stored_entropies(profile, store, seeds),
        "bandit": bandit_table(),
        "joint": joint_readings.build(profile, store, seeds),
    }


# Train what the store lacks for both stages, then write readings/metrics.json.
run_readings = functools.partial(run_study, STUDY)


load_readings = functools.partial(load_study, STUDY)


# --- markdown ------------------------------------------------------------------------------


def _entropies(values: Sequence[float | None] | None) -> str:
    got = [v for v in values or [] if v is not None]
    return ", ".join(f"{v:.2f}" for v in got) if got else "—"


def _score_table(
    rows: Sequence[Mapping[str, Any]],
    flips: Mapping[str, str],
    entropy: Mapping[str, Sequence[float | None]],
) -> str:
    header = ["reading", "what it changes", *FULL_METRICS, "D", "final entropy per seed"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        d = "—" if r["score"] is None else f"{r['score']:.3f}"
        cols = [fmt_metric(r.get(m), m) for m in FULL_METRICS]
        ent = _entropies(entropy.get(r["reading"]))
        lines.append("| " + " | ".join([r["reading"], flips[r["reading"]], *cols, d, ent]) + " |")
    return "\n".join(lines)


def _stage_entropy(data: Mapping[str, Any], stage: str) -> dict[str, Sequence[float | None]]:
    return {
        c["where"]["reading"]: c.get("final_entropy")
        for c in data["cells"]
        if c["where"].get("stage") == stage
    }


def entropy_markdown(data: Mapping[str, Any] | None) -> str:
    """The final policy's entropy of every stored REINFORCE cell, against ln 3 (uniform)."""
    rows = [] if data is None else data.get("stored_entropy", [])
    if not rows:
        return "No stored REINFORCE runs with weights under this profile.\n"
    lines = [
        "| section | algorithm | start | N_R × N_T | ω₂ | final entropy per seed (nats) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        w = r["where"]
        lines.append(
            f"| {r['section']} | {w['algo']} | {w.get('start', '')} | "
            f"{w.get('n_agents', '')} × {w.get('n_targets', '')} | {w.get('omega2', '—')} | "
            f"{_entropies(r['per_seed'])} |"
        )
    return (
        f"Mean entropy of softmax(h) over the agent steps of {ENTROPY_EPISODES} final-protocol "
        f"episodes per run, from its stored weights; a uniform choice of 3 actions has ln 3 = "
        f"{UNIFORM_3:.4f}.\n\n" + "\n".join(lines) + "\n"
    )


def bandit_markdown(data: Mapping[str, Any] | None) -> str:
    """The bandit table: each reading's final entropy and probability of the best arm."""
    rows = [] if data is None else data.get("bandit", [])
    if not rows:
        return ""
    lines = [
        "| reading | arm means | final entropy per seed | P(best arm) per seed |",
        "|---|---|---|---|",
    ]
    for r in rows:
        arms = ", ".join(f"{a:g}" for a in r["arm_means"])
        best = ", ".join(f"{v:.3f}" for v in r["best_arm_prob"])
        lines.append(f"| {r['reading']} | {arms} | {_entropies(r['final_entropy'])} | {best} |")
    cfg = rows[0]["config"]
    return (
        f"3 arms, {len(rows[0]['best_arm_prob'])} seeds, {cfg['episodes']} episodes of 8 pulls "
        f"(γ = 0, so G_t = r_t), Gaussian noise σ = 0.5, RMSprop lr {cfg['lr']:g}, ε linear "
        f"{cfg['eps_start']:g} → {cfg['eps_end']:g}, ω₂ = {cfg['omega2']:g}; the selector, the "
        "loss and the optimiser are the search task's own.\n\n" + "\n".join(lines) + "\n"
    )


def readings_summary(data: Mapping[str, Any] | None) -> str:
    """One line for the report's summary and the README: did any of the readings the paper
    leaves open, alone or crossed, bring the improved REINFORCE to Table 3's headline row?"""
    what = (
        "Improved REINFORCE under the readings the paper leaves open (a pre-registered study; "
        "REPORT: 'Why the improved REINFORCE misses Table 3')"
    )
    if data is None:
        return f"{what}: not run under this profile; cannot be judged."
    if not data["full"]:
        return f"{what}: the full-budget stage is not stored yet; cannot be judged."
    reached = data.get("reached", [])
    alone = (
        f"Table 3's ω₂ = 0.95 row is reached under {', '.join(reached)}, a reading selected "
        "after seeing the paper's numbers"
        if reached
        else f"none of the {len(STUDY.ranked)} readings screened alone (and the public "
        "framework's bundle) reaches Table 3's ω₂ = 0.95 row at the full budget"
    )
    joint = data.get("joint") or {}
    if joint.get("second_reading"):
        crossed = (
            f"crossed, the cell {joint['second_reading']} reaches it on fresh seeds (selected "
            "after seeing the paper's numbers: a reading, not a fix)"
        )
    elif joint.get("confirm"):
        best = max(joint_readings.held(joint), key=lambda h: h["confirmed"])
        walk = best["random_walk"]
        crossed = (
            "crossed (36 factorial cells, 18 with S3 and S4), none of the three confirmed on "
            f"fresh seeds reaches it: the best, {best['reading']}, has succ "
            f"{best['confirmed']:.1f} % (screened at {best['screen']:.1f} %), the random walk "
            f"under the same edge {'—' if walk is None else f'{walk:.1f}'} %, the paper "
            f"{paper_row().values['succ']:g} %"
        )
    elif joint.get("factorial"):
        best = min(
            (r for r in joint["factorial"] if r["score"] is not None), key=lambda r: r["score"]
        )
        b = data["budget"]["screen"]
        crossed = (
            f"crossed, the nearest of the 36 factorial cells, {best['reading']}, screens at succ "
            f"{best['succ']:.1f} % against the paper's {paper_row().values['succ']:g} % "
            f"({b['episodes']} episodes × {b['seeds']} seeds); its confirmation on fresh seeds "
            "is not stored yet, so the verdict is open"
        )
    else:
        crossed = "the readings crossed (stage 2) are not stored yet, so the verdict is open"
    return f"{what}: {alone}; {crossed}."


def readings_markdown(data: Mapping[str, Any] | None) -> str:
    """The report section's tables: the screen, the selection, the full budget, the band."""
    if data is None:
        return "No readings-study runs under this profile.\n"
    flips = {r["name"]: r["flips"] for r in data["readings"]}
    row = paper_row()
    sb, fb = data["budget"]["screen"], data["budget"]["full"]
    paper = ", ".join(f"{m} {row.values[m]:g}" for m in ("succ", "avg_tgt", "avg_rew"))
    parts = [
        f"Table 3 configuration (distributed, 3 × 15, ω₂ = 0.95), paper protocol, mean over "
        f"seeds. The paper's row: {paper}. D = max(|succ − paper| / 100, |avg_tgt − paper| / "
        "N_T), the pre-registered score (docs/readings_study.md); random-walk rows are "
        "references, not ranked.",
        f"**Screen** ({sb['episodes']} episodes × {sb['seeds']} seeds per reading)",
        _score_table(data["screen"], flips, _stage_entropy(data, "screen"))
        if data["screen"]
        else "No screening runs stored.",
    ]
    if data["selected"]:
        parts.append(
            "Selected for the full budget (smallest D): "
            + ", ".join(f"**{s}**" for s in data["selected"])
            + "."
        )
    parts.append(f"**Full budget** ({fb['episodes']} episodes × {fb['seeds']} seeds)")
    if data["full"]:
        parts.append(_score_table(data["full"], flips, _stage_entropy(data, "full")))
        lines = ["| reading | metric | Table 3 ω₂ = 0.95 under it | detail |", "|---|---|---|---|"]
        lines += [
            f"| {b['reading']} | {b['metric']} | {b['verdict']} | {b['detail']} |"
            for b in data["table3_band"]
        ]
        parts += ["Is the paper's row inside SPEC §6's band under each reading?", "\n".join(lines)]
    else:
        parts.append("The full-budget runs are not stored yet.")
    parts += ["### Stage 2: the readings crossed", joint_readings.markdown(data.get("joint"))]
    return "\n\n".join(parts) + "\n"


# --- figures -------------------------------------------------------------------------------

DIAGNOSTIC_LABELS = {
    "entropy": "policy entropy (nats)",
    "positive_return_share": "share of steps with G_t > 0",
    "return0": "G_0 (return of the first step)",
    "grad_norm": "grad norm before clipping",
}


def plot_diagnostics(profile, store: RunStore, stage: str, path: Path, seeds=None) -> Path | None:
    """The learner diagnostics per training episode of each stored reading of `stage`: mean
    over seeds (line) and min-max over seeds (band), smoothed over 1/50 of the run."""
    import matplotlib.pyplot as plt

    from mtsearch.experiments.plots import save_figure, seed_band

    if stage == "screen":
        cells = screening_cells(profile, seeds, STUDY)
    else:
        selected = select_from_store(profile, store, seeds, STUDY) or ()
        cells = full_cells(profile, selected, seeds, STUDY)
    runs = {
        c.where["reading"]: [store.load(s) for s in c.specs]
        for c in cells
        if not c.reference and all(store.has(s) for s in c.specs)
    }
    runs = {k: v for k, v in runs.items() if all("entropy" in r.curves for r in v)}
    if not runs:
        return None
    fig, axes = plt.subplots(1, len(DIAGNOSTIC_LABELS), figsize=(18, 3.8))
    for ax, (key, label) in zip(axes, DIAGNOSTIC_LABELS.items(), strict=True):
        for name, results in runs.items():
            curves = [r.curves[key] for r in results]
            mean, lo, hi = seed_band(curves, max(1, len(curves[0]) // 50))
            x = np.arange(mean.size)
            (line,) = ax.plot(x, mean, lw=1.2, label=name)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
        ax.set_xlabel("training episode")
        ax.set_ylabel(label)
    axes[0].axhline(UNIFORM_3, color="grey", ls=":", label="ln 3 (uniform)")
    axes[3].set_yscale("log")
    axes[0].legend(fontsize=7, ncol=2)
    n_seeds = len(next(iter(runs.values())))
    fig.suptitle(
        f"Table 3 configuration, {stage} stage: mean over {n_seeds} seeds (line), "
        "min–max over seeds (band)"
    )
    fig.tight_layout()
    return save_figure(fig, path)


WHY = """Under SPEC's reading, the action of Algorithm 2 is the argmax of the perturbed
preference ω₂·p + (1 − ω₂)·λ, the loss is Eq. 19's −G_t·log p(a_t), and almost every return
G_t of the search task is negative: the movement cost and the boundary penalty outweigh the
odor and the finds on nearly every step. An action that is not sampled from p gives a gradient
that is not the policy gradient: each update lowers the log-probability of the action just
taken, whatever it was, so the learner pushes every action down in turn and p drifts to
uniform. Its greedy play is then decided by ties among near-equal preferences. Three pieces of
evidence, each measured by the code:

- **The diagnostics** of every new run (the figures below; SPEC's reading is the row
  `default-fresh-seeds`, since the default's own screening runs were stored before the
  diagnostics existed): the share of steps with G_t > 0 stays near zero and the policy entropy
  climbs to ln 3.
- **The stored paper-scale runs**: the final-policy entropy of every stored REINFORCE run of
  §5.2–5.4, computed from its weights (table below).
- **The bandit**: the same selector, loss and optimiser on 3 arms. With all-negative rewards
  the argmax reading ends uniform; with all-positive rewards it locks onto whichever arm it
  happened to favour; sampling the action (S1) learns the best arm from the same negative
  rewards. Centring the returns with the argmax kept (S5) stalls once the preference's argmax
  no longer varies, since an argmax stops exploring.

An environment reading can raise the success rate with no learning at all: compare each
reading's row with the random walk's under the same boundary rule, and read its final
policies' entropy (ln 3 = 1.10 is uniform; a greedy play of a uniform policy is decided by
ties among near-equal preferences)."""


def report_markdown(data: Mapping[str, Any] | None, results_dir: Path | None = None) -> str:
    """The report's section on why improved REINFORCE misses Table 3, and the verdict; with
    `results_dir`, the diagnostics figures the readings notebook saved there."""
    figures = []
    for stage in ("screen", "full"):
        rel = f"{READINGS_SECTION}/figures/diagnostics_{stage}.png"
        if results_dir is not None and (Path(results_dir) / rel).exists():
            figures += [f"*Learner diagnostics, {stage} stage*", f"![diagnostics, {stage}]({rel})"]
    rel = f"{READINGS_SECTION}/figures/{EFFECTS_FIGURE}"
    if results_dir is not None and (Path(results_dir) / rel).exists():
        figures += ["*Stage 2: the factors' effects*", f"![factorial effects]({rel})"]
    parts = [
        WHY,
        "**Verdict on the headline claim.** " + readings_summary(data),
        "### The pre-registered readings study",
        readings_markdown(data),
        *figures,
        "### Final-policy entropy of the stored REINFORCE runs",
        entropy_markdown(data),
        "### The bandit",
        bandit_markdown(data) or "No bandit record under this profile.\n",
    ]
    if data is not None and data.get("reached"):
        parts.insert(
            2,
            "The reading(s) named above were selected after seeing the paper's numbers; SPEC's "
            "reading stays the default of every table in this report.",
        )
    return "\n\n".join(parts)
