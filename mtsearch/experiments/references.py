"""The heuristic references (random, sweep) against every learner of Table 5.

The paper ran no references, so this is our claim, not the paper's: the improved REINFORCE,
first of Table 5, should also beat the random and sweep references on succ and rate_tgt and
need fewer steps. It is checked with the ordering rule of the paper's claims (bands), and the
full comparison (each reference against each learner, each metric) is shown beside it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mtsearch.experiments import bands
from mtsearch.experiments.grids import BASELINES, REINFORCE
from mtsearch.paper import Claim

CLAIM_ID = "5.4-references-vs-learners"
CLAIM_TEXT = (
    "(ours; the paper ran no references) the improved REINFORCE, first in Table 5, "
    "also beats the random and sweep references on succ and rate_tgt and needs fewer steps "
    "(avg_time_steps)"
)
CLAIM_SOURCE = "ours, not in the paper"
LEARNERS = (REINFORCE, *BASELINES)
# The references the claim names; the revised sweep ("sweep-cover") is the ceiling of
# mtsearch.experiments.ceiling, not a bar the learner is claimed to clear.
REFERENCES = ("random", "sweep")
METRICS = ("succ", "rate_tgt", "avg_time_steps")
BETTER_HIGH = {"succ": True, "rate_tgt": True, "avg_time_steps": False}
_PAPER_METRIC = {"succ": "succ", "rate_tgt": "rate_tgt", "avg_time_steps": "avg_time"}


def _claims() -> list[Claim]:
    out = []
    for metric in METRICS:
        learner = {"algo": REINFORCE}
        pairs = tuple(
            (learner, {"algo": h}) if BETTER_HIGH[metric] else ({"algo": h}, learner)
            for h in REFERENCES
        )
        out.append(
            Claim(
                id=f"{CLAIM_ID}.{metric}",
                section="5.4",
                source=CLAIM_SOURCE,
                text=CLAIM_TEXT,
                kind="greater",
                scope="table5",
                metric=_PAPER_METRIC[metric],
                pairs=pairs,
            )
        )
    return out


def reference_check(lookup: bands.Lookup) -> bands.Check:
    """One verdict over the three metrics: any contradiction wins, then any unjudgeable one."""
    parts = [bands.check_claim(c, lookup) for c in _claims()]
    verdicts = [p.verdict for p in parts]
    if bands.NOT_REPRODUCED in verdicts:
        verdict = bands.NOT_REPRODUCED
    elif bands.CANNOT_JUDGE in verdicts:
        verdict = bands.CANNOT_JUDGE
    else:
        verdict = bands.REPRODUCED
    detail = "; ".join(f"{m}: {p.detail}" for m, p in zip(METRICS, parts, strict=True))
    return bands.Check(
        CLAIM_ID,
        "greater",
        verdict,
        CLAIM_TEXT,
        [p.ours for p in parts],
        [p.ci for p in parts],
        detail,
        "5.4",
    )


def _cell(cells: Sequence[Mapping[str, Any]], algo: str) -> Mapping[str, Any] | None:
    hits = [c for c in cells if c["where"].get("algo") == algo]
    return hits[0] if len(hits) == 1 else None


def comparison_markdown(cells: Sequence[Mapping[str, Any]] | None) -> str:
    """Δ = reference − learner (paper protocol) with a 95 % CI, every reference x learner x metric.

    `cells` are §5.4's metrics.json cells, or None when §5.4 was not run.
    """
    if cells is None:
        return f"❔ cannot be judged: no runs of §5.4 under this profile ({CLAIM_ID})."
    refs = [h for h in REFERENCES if _cell(cells, h) is not None]
    learners = [a for a in LEARNERS if _cell(cells, a) is not None]
    missing = [a for a in (*REFERENCES, *LEARNERS) if a not in (*refs, *learners)]
    if not refs or not learners:
        return f"❔ cannot be judged: no runs for {', '.join(missing)} ({CLAIM_ID})."
    header = ["reference", "learner", *(f"Δ {m} [95 % CI]" for m in METRICS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    if missing:
        lines = [f"No runs yet for {', '.join(missing)}.", "", *lines]
    for h in refs:
        for a in learners:
            cols = []
            for m in METRICS:
                ref, lrn = _cell(cells, h)["paper"].get(m), _cell(cells, a)["paper"].get(m)
                if ref is None or lrn is None:
                    cols.append("—")
                    continue
                d, lo, hi = bands.difference_ci(ref["per_seed"], lrn["per_seed"])
                cols.append(f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}] {_word(lo, hi, BETTER_HIGH[m])}")
            lines.append("| " + " | ".join([h, a, *cols]) + " |")
    return "\n".join(lines)


def _word(lo: float, hi: float, higher_is_better: bool) -> str:
    if lo > 0:
        return "reference better" if higher_is_better else "learner better"
    if hi < 0:
        return "learner better" if higher_is_better else "reference better"
    return "cannot separate"
