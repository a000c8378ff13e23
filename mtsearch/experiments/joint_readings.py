"""Stage 2 of the readings study (docs/readings_study.md, SPEC §2.2): the readings crossed.

The factorial screen crosses S1 × S2 × S5 × S6 on Table 3's configuration; each cell is a
`Reading` of the stage-1 machinery, so a cell that stage 1 already ran is the same runs.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

from mtsearch.experiments.grids import READINGS_SECTION, Profile
from mtsearch.experiments.readings_study import distance
from mtsearch.experiments.sensitivity import Reading, Study, reading_cell
from mtsearch.runs import RunSpec

N_CROSSED = 6  # factorial cells crossed with S3 and S4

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


def cell_name(levels: dict[str, str]) -> str:
    return "+".join(levels[f] for f in FACTORS)


def factorial_levels() -> list[dict[str, str]]:
    """Every cell's levels, in the plan's order (the last factor fastest)."""
    return [
        dict(zip(FACTORS, combo, strict=True)) for combo in itertools.product(*FACTORS.values())
    ]


def factorial_reading(levels: dict[str, str]) -> Reading:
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


def nearest(records: Sequence[Mapping[str, Any]], n: int = N_CROSSED) -> tuple[str, ...]:
    """The n factorial cells of smallest D among the screen's records; ties to the earlier."""
    order = [r.name for r in FACTORIAL]
    scored = [
        (d, order.index(name), name)
        for rec in records
        if (name := rec["where"]["reading"]) in order and (d := distance(rec)) is not None
    ]
    return tuple(name for _, _, name in sorted(scored)[:n])


STUDY = Study(READINGS_SECTION, FACTORIAL, nearest)


def screen_specs(profile: Profile, seeds: int | None = None) -> list[RunSpec]:
    """The factorial screen's runs (stage 1's screening budget and seeds)."""
    cells = [reading_cell(profile, r.name, "screen", seeds, STUDY) for r in FACTORIAL]
    return [s for c in cells for s in c.specs]
