"""Stage 2 of the readings study (docs/readings_study.md, SPEC §2.2): the readings crossed.

Three stages after stage 1's two: the factorial screen S1 × S2 × S5 × S6 on Table 3's
configuration, S3 and S4 crossed with its six nearest cells, and the three nearest of those 54
confirmed at the full budget on fresh seeds. Every cell is a stage-1 `Reading`, so a cell that
stage 1 already ran is the same runs. `factorial_effects` gives the main effects and two-way
interactions of the factors with bootstrap CIs.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.experiments.grids import READINGS_SECTION, Cell, Profile
from mtsearch.experiments.readings_score import (
    distance,
    fmt,
    fmt_metric,
    paper_row,
    score,
    score_row,
)
from mtsearch.experiments.sensitivity import (
    FULL_METRICS,
    Reading,
    Study,
    _band_checks,
    _per_seed,
    _records,
    _stat,
    reading_cell,
)
from mtsearch.runs import RunSpec, RunStore

# factor -> level -> (ReinforceConfig overrides, EnvConfig overrides); SPEC's level first.
FACTORS: dict[str, dict[str, tuple[dict[str, Any], dict[str, Any]]]] = {
    "S1": {
        "argmax": ({}, {}),
        "sample": ({"preference_action": "sample", "log_prob": "behaviour"}, {}),
    },
    "S2": {"greedy": ({}, {}), "sampled": ({"eval_action": "sample"}, {})},
    "S5": {
        "raw": ({}, {}),
        "centred": ({"returns": "centred"}, {}),
        "standardised": ({"returns": "standardised"}, {}),
    },
    "S6": {
        "clip": ({}, {}),
        "once": ({}, {"boundary": "once"}),
        "reflect": ({}, {"boundary": "reflect"}),
    },
}
# What stage 2's second part adds to each of the six nearest cells, in the plan's order.
CROSSINGS: dict[str, dict[str, Any]] = {
    "s3": {"eps_schedule": "decay"},
    "s4": {"loss_norm": "steps_agents", "grad_clip": None},
    "s3s4": {"eps_schedule": "decay", "loss_norm": "steps_agents", "grad_clip": None},
}
N_CROSSED = 6
N_CONFIRMED = 3
FRESH_SEEDS = 100  # the confirmation's seeds are 100, 101, ...: none the screens have seen
N_BOOT = 10_000


def cell_name(levels: Mapping[str, str]) -> str:
    return "+".join(levels[f] for f in FACTORS)


def factorial_levels() -> list[dict[str, str]]:
    """Every cell's levels, in the plan's order (the last factor fastest)."""
    combos = itertools.product(*FACTORS.values())
    return [dict(zip(FACTORS, combo, strict=True)) for combo in combos]


def factorial_reading(levels: Mapping[str, str]) -> Reading:
    algo: dict[str, Any] = {}
    env: dict[str, Any] = {}
    changed = []
    for factor, level in levels.items():
        a, e = FACTORS[factor][level]
        algo.update(a)
        env.update(e)
        if a or e:
            changed.append(f"{factor} {level}")
    flips = ", ".join(changed) if changed else "SPEC's reading of every factor"
    return Reading(cell_name(levels), flips, env=env, algo=algo)


FACTORIAL = tuple(factorial_reading(levels) for levels in factorial_levels())


def crossed_reading(parent: Reading, crossing: str) -> Reading:
    flips = f"{parent.flips}, {crossing.upper()}"
    algo = {**parent.algo, **CROSSINGS[crossing]}
    return Reading(f"{parent.name}+{crossing}", flips, env=parent.env, algo=algo)


def fresh(r: Reading) -> Reading:
    """A reading on the confirmation's fresh seeds."""
    return dataclasses.replace(r, name=fresh_name(r.name), seed_offset=FRESH_SEEDS)


def random_walk(boundary: str) -> Reading:
    env = {} if boundary == "clip" else {"boundary": boundary}
    return Reading(
        f"random-{boundary}", f"reference: the random walk, S6 {boundary}", env, {}, "random"
    )


SPEC_READING = FACTORIAL[0]


def cell(profile: Profile, r: Reading, stage: str, seeds: int | None = None) -> Cell:
    """The runs of one reading at a stage's budget ("screen" or "full")."""
    return reading_cell(profile, r.name, stage, seeds, Study(READINGS_SECTION, (r,), nearest))


def nearest(
    records: Sequence[Mapping[str, Any]], n: int = N_CROSSED, order: Sequence[str] | None = None
) -> tuple[str, ...]:
    """The n readings of `order` (default: the factorial) with smallest D; ties to the earlier."""
    order = list(order or (r.name for r in FACTORIAL))
    scored = [
        (d, order.index(name), name)
        for rec in records
        if (name := rec["where"]["reading"]) in order and (d := distance(rec)) is not None
    ]
    return tuple(name for _, _, name in sorted(scored)[:n])


def _stored(cells: Sequence[Cell], store: RunStore) -> bool:
    return all(store.has(s) for c in cells for s in c.specs)


@dataclasses.dataclass
class Stages:
    """What the store tells of the three stages: each one's cells once it is known."""

    factorial: list[Cell]
    crossed: list[Cell] | None = None
    confirm: list[Cell] | None = None
    parents: tuple[str, ...] = ()
    selected: tuple[str, ...] = ()
    records: dict[str, list[dict[str, Any]]] = dataclasses.field(default_factory=dict)


def stages(profile: Profile, store: RunStore, seeds: int | None = None) -> Stages:
    st = Stages([cell(profile, r, "screen", seeds) for r in FACTORIAL])
    if not _stored(st.factorial, store):
        return st
    st.records["factorial"] = _records(st.factorial, store)
    st.parents = nearest(st.records["factorial"])
    by_name = {r.name: r for r in FACTORIAL}
    crossed = [crossed_reading(by_name[p], c) for p in st.parents for c in CROSSINGS]
    st.crossed = [cell(profile, r, "screen", seeds) for r in crossed]
    if not _stored(st.crossed, store):
        return st
    st.records["crossed"] = _records(st.crossed, store)
    screened = [*FACTORIAL, *crossed]
    order = [r.name for r in screened]
    st.selected = nearest(st.records["factorial"] + st.records["crossed"], N_CONFIRMED, order)
    chosen = [r for r in screened if r.name in st.selected]
    boundaries = sorted({r.env.get("boundary", "clip") for r in chosen})
    confirm = [fresh(r) for r in (*chosen, SPEC_READING)]
    confirm += [fresh(random_walk(b)) for b in boundaries]
    st.confirm = [cell(profile, r, "full", seeds) for r in confirm]
    if _stored(st.confirm, store):
        st.records["confirm"] = _records(st.confirm, store)
    return st


def later_stages(
    profile: Profile, store: RunStore, seeds: int | None = None
) -> list[list[RunSpec]]:
    """The readings study's stages after its first two (`Study.later`)."""
    st = stages(profile, store, seeds)
    known = [c for c in (st.factorial, st.crossed, st.confirm) if c is not None]
    return [[s for c in cells for s in c.specs] for cells in known]


# --- the factorial analysis ----------------------------------------------------------------


def _seed_values(rec: Mapping[str, Any]) -> np.ndarray:
    """[seeds, 2]: each seed's succ and avg_tgt (paper protocol)."""
    cols = [_per_seed(_stat(rec, m)) for m in ("succ", "avg_tgt")]
    return np.array(cols, dtype=float).T


def _cell_means(values: np.ndarray, n_targets: float) -> dict[str, np.ndarray]:
    """succ and D of cell means [..., cells] from per-seed values [..., cells, seeds, 2]."""
    mean = values.mean(axis=-2)
    succ, tgt = mean[..., 0], mean[..., 1]
    return {"succ": succ, "D": score(succ, tgt, n_targets)}


def _contrasts() -> list[tuple[str, dict[str, str]]]:
    """Each effect's label and the non-SPEC levels it is about: main effects, then each pair
    of factors' interaction contrasts."""
    out = []
    for f, levels in FACTORS.items():
        out += [(f"{f} {lv}", {f: lv}) for lv in list(levels)[1:]]
    for f, g in itertools.combinations(FACTORS, 2):
        for a in list(FACTORS[f])[1:]:
            for b in list(FACTORS[g])[1:]:
                out.append((f"{f} {a} × {g} {b}", {f: a, g: b}))
    return out


def _effect(means: np.ndarray, levels: list[dict[str, str]], about: Mapping[str, str]):
    """The contrast of `about` on cell means [..., cells], the other factors averaged."""
    spec = {f: next(iter(lv)) for f, lv in FACTORS.items()}
    total = 0.0
    for mask in itertools.product((0, 1), repeat=len(about)):
        # Inclusion-exclusion over the contrast's factors: + for the full level set, etc.
        want = {f: (lv if m else spec[f]) for (f, lv), m in zip(about.items(), mask, strict=True)}
        cols = [i for i, lv in enumerate(levels) if all(lv[f] == w for f, w in want.items())]
        sign = (-1) ** (len(about) - sum(mask))
        total = total + sign * means[..., cols].mean(axis=-1)
    return total


def factorial_effects(
    records: Sequence[Mapping[str, Any]], n_boot: int = N_BOOT, seed: int = 0
) -> list[dict[str, Any]]:
    """Main effects and two-way interactions on succ and on D, each with a 95 % percentile
    bootstrap CI that resamples the seeds within every cell; [] unless all 36 cells are there."""
    by_name = {rec["where"]["reading"]: rec for rec in records}
    levels = factorial_levels()
    names = [cell_name(lv) for lv in levels]
    if not all(n in by_name for n in names):
        return []
    values = np.stack([_seed_values(by_name[n]) for n in names])  # [cells, seeds, 2]
    n_targets = float(by_name[names[0]]["where"]["n_targets"])
    n_seeds = values.shape[1]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, n_seeds, size=(n_boot, len(names), n_seeds))
    boot = np.take_along_axis(values[None], pick[..., None], axis=2)
    point, draws = _cell_means(values, n_targets), _cell_means(boot, n_targets)
    out = []
    for label, about in _contrasts():
        entry: dict[str, Any] = {"effect": label, "levels": dict(about)}
        for metric in ("succ", "D"):
            e = _effect(draws[metric], levels, about)
            lo, hi = np.percentile(e, [2.5, 97.5])
            value = float(_effect(point[metric], levels, about))
            entry[metric] = {"value": value, "lo": float(lo), "hi": float(hi)}
        out.append(entry)
    return out


# --- the stage's data, tables and figure ---------------------------------------------------


def _table_rows(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [score_row(r, FULL_METRICS) for r in records]


def build(profile: Profile, store: RunStore, seeds: int | None = None) -> dict[str, Any]:
    """Stage 2's part of the readings study's metrics.json, from what the store holds."""
    st = stages(profile, store, seeds)
    factorial = st.records.get("factorial", [])
    confirm = st.records.get("confirm", [])
    band = _band_checks(confirm)
    in_band = [
        name
        for name in (fresh_name(s) for s in st.selected)
        if (checks := [b for b in band if b["reading"] == name])
        and all(c["verdict"] == "reproduced" for c in checks)
    ]
    rows = {r["reading"]: r for r in _table_rows(confirm)}
    second = min(in_band, key=lambda n: rows[n]["score"], default=None)
    return {
        "factors": {f: list(levels) for f, levels in FACTORS.items()},
        "crossings": CROSSINGS,
        "fresh_seeds": [s.seed for s in st.confirm[0].specs] if st.confirm else [],
        "cells": factorial + st.records.get("crossed", []) + confirm,
        "factorial": _table_rows(factorial),
        "effects": factorial_effects(factorial),
        "parents": list(st.parents),
        "crossed": _table_rows(st.records.get("crossed", [])),
        "selected": list(st.selected),
        "confirm": _table_rows(confirm),
        "table3_band": band,
        "second_reading": second,
    }


def fresh_name(name: str) -> str:
    return f"{name}@fresh"


def _score_table(rows: Sequence[Mapping[str, Any]]) -> str:
    header = ["cell", *FULL_METRICS, "D"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        cols = [fmt_metric(r.get(m), m) for m in FULL_METRICS]
        lines.append("| " + " | ".join([r["reading"], *cols, fmt(r["score"], 3)]) + " |")
    return "\n".join(lines)


def _ci(e: Mapping[str, float], digits: int) -> str:
    return f"{e['value']:+.{digits}f} [{e['lo']:+.{digits}f}, {e['hi']:+.{digits}f}]"


def effects_table(effects: Sequence[Mapping[str, Any]]) -> str:
    lines = [
        "| effect | on succ (points) [95 % CI] | on D [95 % CI] |",
        "|---|---|---|",
    ]
    lines += [f"| {e['effect']} | {_ci(e['succ'], 1)} | {_ci(e['D'], 3)} |" for e in effects]
    return "\n".join(lines)


def markdown(data: Mapping[str, Any] | None) -> str:
    """Stage 2's tables: the factorial screen, its effects, the crossed cells, the
    confirmation on fresh seeds and the band verdicts."""
    if not data or not data.get("factorial"):
        return "The factorial screen is not stored yet.\n"
    parts = [
        "**Factorial screen** (S1 × S2 × S5 × S6, cells named by their levels in that order; "
        "the first level of each factor is SPEC's reading; paper protocol, mean over seeds)",
        _score_table(data["factorial"]),
    ]
    if data["effects"]:
        parts += [
            "**Main effects and two-way interactions** (a level against SPEC's level of its "
            "factor, the other factors averaged; an interaction is μ(l, m) − μ(l, 0) − μ(0, m) + "
            "μ(0, 0); CIs resample the seeds within every cell)",
            effects_table(data["effects"]),
        ]
    if data["parents"]:
        parts.append(
            "Crossed with S3 and S4 (the six nearest cells): "
            + ", ".join(f"**{p}**" for p in data["parents"])
            + "."
        )
    if data["crossed"]:
        parts.append(_score_table(data["crossed"]))
    if data["selected"]:
        seeds = ", ".join(str(s) for s in data["fresh_seeds"])
        parts.append(
            "Confirmed at the full budget on fresh seeds "
            + (f"({seeds})" if seeds else "")
            + ": "
            + ", ".join(f"**{s}**" for s in data["selected"])
            + "."
        )
    if data["confirm"]:
        parts.append(_score_table(data["confirm"]))
        lines = ["| cell | metric | Table 3 ω₂ = 0.95 under it | detail |", "|---|---|---|---|"]
        lines += [
            f"| {b['reading']} | {b['metric']} | {b['verdict']} | {b['detail']} |"
            for b in data["table3_band"]
        ]
        parts += ["Is the paper's row inside SPEC §6's band under each cell?", "\n".join(lines)]
        parts.append(held_markdown(data))
    elif data["selected"]:
        parts.append("The confirmation runs are not stored yet.")
    return "\n\n".join(parts) + "\n"


def held(data: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Each confirmed cell's succ in the screen and on the fresh seeds, beside the random walk
    under its edge rule on the same fresh seeds."""
    screened = {r["reading"]: r for r in data["factorial"] + data["crossed"]}
    confirmed = {r["reading"]: r for r in data["confirm"]}
    out = []
    for name in data["selected"]:
        boundary = name.split("+")[3]
        walk = confirmed.get(fresh_name(random_walk(boundary).name), {})
        out.append(
            {
                "reading": name,
                "screen": screened[name]["succ"],
                "confirmed": confirmed[fresh_name(name)]["succ"],
                "random_walk": walk.get("succ"),
            }
        )
    return out


def held_markdown(data: Mapping[str, Any]) -> str:
    seeds = ", ".join(str(s) for s in data["fresh_seeds"])
    lines = [
        f"| cell | succ, screen | succ, fresh seeds ({seeds}) | random walk, same edge, "
        "fresh seeds | paper |",
        "|---|---|---|---|---|",
    ]
    paper = paper_row().values["succ"]
    for h in held(data):
        cols = [fmt(h[k], 1) for k in ("screen", "confirmed", "random_walk")]
        lines.append("| " + " | ".join([h["reading"], *cols, f"{paper:g}"]) + " |")
    return "Did the screen hold on fresh seeds at the full budget?\n\n" + "\n".join(lines)


def plot_effects(data: Mapping[str, Any] | None, path):
    """The effects with their CIs, on succ and on D, one panel each; None without them."""
    import matplotlib.pyplot as plt

    from mtsearch.experiments.plots import save_figure

    effects = [] if data is None else data.get("effects", [])
    if not effects:
        return None
    labels = [e["effect"] for e in effects]
    y = np.arange(len(labels))[::-1]
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.32 * len(labels) + 1.5), sharey=True)
    for ax, metric, unit in zip(axes, ("succ", "D"), (" (points)", ""), strict=True):
        v = np.array([e[metric]["value"] for e in effects])
        lo = np.array([e[metric]["lo"] for e in effects])
        hi = np.array([e[metric]["hi"] for e in effects])
        main = np.array(["×" not in lab for lab in labels])
        for sel, colour in ((main, "C0"), (~main, "C1")):
            ax.errorbar(
                v[sel], y[sel], xerr=[v[sel] - lo[sel], hi[sel] - v[sel]], fmt="o", color=colour
            )
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_xlabel(f"effect on {metric}{unit}")
    axes[0].set_yticks(y, labels, fontsize=8)
    fig.suptitle(
        "Table 3 configuration, factorial screen: main effects (blue) and two-way "
        "interactions (orange), 95 % CI"
    )
    fig.tight_layout()
    return save_figure(fig, path)
