"""Distance to the task's ceiling: every learner of Table 5 against the revised sweep.

"sweep-cover" (SPEC §4 revision 2) passes every point of the area within R_v of an agent, so
it finds nearly every target in every episode without learning anything: what a learner
leaves between itself and that plan is what the task still offers. Ours, not the paper's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.experiments import bands
from mtsearch.experiments.grids import BASELINES, REINFORCE
from mtsearch.metrics import bootstrap_ci
from mtsearch.runs import RunStore

CEILING = "sweep-cover"
LEARNERS = (REINFORCE, *BASELINES)
PROTOCOL_EPISODES = {"paper": "checkpoints", "final": "final_episodes"}
LAST_STEP = "last_target_step"
COLUMNS = ("succ", "rate_tgt", LAST_STEP)


def last_target_step(episodes: Mapping[str, np.ndarray], n_targets: int) -> float:
    """Mean step at which the last target is found, over the episodes that find them all.

    An episode ends on the step its last target is found, so that step is the length of a
    successful episode; an episode that misses a target has no such step (NaN if none has).
    """
    found = np.asarray(episodes["targets_found"]) == n_targets
    if not found.any():
        return math.nan
    return float(np.asarray(episodes["length"], dtype=np.float64)[found].mean())


def ceiling_markdown(
    cells: Sequence[Mapping[str, Any]] | None, store: RunStore, protocol: str = "final"
) -> str:
    """Each Table 5 algorithm's succ, rate_tgt and last-target step, and its distance (Δ =
    algorithm − sweep-cover) to the ceiling, each with a 95 % bootstrap CI over seeds.

    `cells` are §5.4's metrics.json cells (None when §5.4 was not run); the last-target step
    is read from the cells' stored runs in `store`.
    """
    if protocol not in PROTOCOL_EPISODES:
        raise ValueError(f"ceiling_markdown.protocol = {protocol!r}: allowed 'paper', 'final'")
    if cells is None:
        return "❔ cannot be judged: no runs of §5.4 under this profile (distance to the ceiling)."
    ceiling = _cell(cells, CEILING)
    if ceiling is None:
        return f"❔ cannot be judged: no runs for {CEILING} (distance to the ceiling)."
    algos = [a for a in LEARNERS if _cell(cells, a) is not None]
    missing = [a for a in LEARNERS if a not in algos]
    top = _per_seed(ceiling, store, protocol)
    header = ["algorithm"]
    for m in COLUMNS:
        header += [f"{m} [95 % CI]", f"Δ {m} to {CEILING} [95 % CI]"]
    lines = [
        f"{protocol} protocol; {LAST_STEP} = mean length of the episodes that find every "
        "target (an episode ends on the step its last target is found), so a low succ counts "
        "only the layouts an algorithm finishes; CIs bootstrap the seeds.",
        "",
    ]
    if missing:
        lines += [f"No runs yet for {', '.join(missing)}.", ""]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for a in algos:
        ours = _per_seed(_cell(cells, a), store, protocol)
        cols = []
        for m in COLUMNS:
            cols += [_value(ours[m]), _gap(ours[m], top[m])]
        lines.append("| " + " | ".join([a, *cols]) + " |")
    ceiling_cols = []
    for m in COLUMNS:
        ceiling_cols += [_value(top[m]), "—"]
    lines.append("| " + " | ".join([f"{CEILING} (ceiling)", *ceiling_cols]) + " |")
    return "\n".join(lines)


def _cell(cells: Sequence[Mapping[str, Any]], algo: str) -> Mapping[str, Any] | None:
    hits = [c for c in cells if c["where"].get("algo") == algo]
    return hits[0] if len(hits) == 1 else None


def _per_seed(cell: Mapping[str, Any], store: RunStore, protocol: str) -> dict[str, list[float]]:
    """Per-seed succ and rate_tgt (from the cell) and last-target step (from its runs)."""
    out = {m: [float(v) for v in cell[protocol][m]["per_seed"]] for m in ("succ", "rate_tgt")}
    n_targets = int(cell["where"]["n_targets"])
    episodes = [
        getattr(store.load_path(store.root / n), PROTOCOL_EPISODES[protocol]) for n in cell["runs"]
    ]
    out[LAST_STEP] = [last_target_step(e, n_targets) for e in episodes]
    return out


def _value(per_seed: Sequence[float]) -> str:
    finite = [v for v in per_seed if math.isfinite(v)]
    if not finite:
        return "—"
    mean, lo, hi = bootstrap_ci(finite, method="seeds")
    note = "" if len(finite) == len(per_seed) else f" ({len(finite)} of {len(per_seed)} seeds)"
    return f"{mean:.2f} [{lo:.2f}, {hi:.2f}]{note}"


def _gap(ours: Sequence[float], ceiling: Sequence[float]) -> str:
    if not any(map(math.isfinite, ours)) or not any(map(math.isfinite, ceiling)):
        return "—"
    d, lo, hi = bands.difference_ci(ours, ceiling)
    return f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}]"
