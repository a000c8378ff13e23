"""SPEC §5 experiment grids: the cells (one configuration, several seeds) of each paper section.

A cell's `where` names it in the vocabulary of mtsearch/data/paper.json (algo, start, n_agents,
n_targets, omega2), so a table row finds its cell by selector. Identical runs of different
sections are the same RunSpec and are trained once (`profile_specs` deduplicates by key).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from mtsearch.algos.registry import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.paper import Selector, selector_matches
from mtsearch.runs import RunSpec
from mtsearch.validation import check_choice, check_int

SECTIONS = ("5.2.1", "5.2.2", "5.2.3", "5.3", "5.4")
SENSITIVITY = "sensitivity"  # issue 6: Table 3 under alternative readings; grid in sensitivity.py
READINGS_SECTION = "readings"  # SPEC §2.1's readings S1-S6 of Table 3; grid in readings_study.py
BEYOND = "beyond"  # SPEC §7: moving targets and obstacles; grid in beyond.py
# §3 (the model) and §4 (the algorithm) report no results to judge: their notebooks illustrate
# the equations and store no runs.
MODEL_SECTIONS = ("3", "4")
# `reproduce --section` besides "all"
RUNNABLE = (*MODEL_SECTIONS, *SECTIONS, SENSITIVITY, READINGS_SECTION, BEYOND)
PROFILES = ("paper", "quick")
REINFORCE = "reinforce-ap"
OMEGA2_VALUES = (0.80, 0.85, 0.90, 0.95, 1.00)
BASELINES = ("qmix", "iql", "vdn", "qtran", "maven", "mappo")
HEURISTICS = ("random", "sweep", "sweep-cover")
NOTEBOOKS = {
    "5.2.1": "05_2_1_omega2.ipynb",
    "5.2.2": "05_2_2_agents.ipynb",
    "5.2.3": "05_2_3_targets.ipynb",
    "5.3": "05_3_trajectories.ipynb",
    "5.4": "05_4_baselines.ipynb",
    SENSITIVITY: "05_sensitivity.ipynb",
    READINGS_SECTION: "05_readings.ipynb",
    BEYOND: "06_beyond.ipynb",
}
MODEL_NOTEBOOKS = {"3": "03_model.ipynb", "4": "04_algorithm.ipynb"}


@dataclass(frozen=True)
class Profile:
    """Budget of a reproduction: the paper's (SPEC §5) or a tiny one with the same grid shapes."""

    name: str
    episodes: int  # M_e
    max_steps: int  # T_max
    seeds: dict[str, int]  # runs per section
    checkpoints: int | None = None  # paper protocol size; None = the algorithm's default (51)
    final_episodes: int | None = None  # final protocol size; None = the algorithm's default
    # Config values held at those of the stored runs, for the algorithms with such a field
    # (others ignore them): the paper profile reports its stored Table 5 runs, trained with the
    # Q code of numerics 1 and MAPPO in bfloat16, whatever this code and this CPU would pick.
    stored_as: dict[str, Any] = dataclasses.field(default_factory=dict)

    def n_seeds(self, section: str) -> int:
        return self.seeds[section]


PAPER = Profile(
    "paper",
    episodes=10_000,
    max_steps=400,
    seeds={"5.2.1": 5, "5.2.2": 3, "5.2.3": 3, "5.3": 5, "5.4": 5},
    stored_as={"numerics": 1, "matmul_precision": "bfloat16"},
)
# Cost grows with policy steps per population, so every part of the budget is cut: a
# checkpoint every 2 episodes, and short episodes.
QUICK = Profile(
    "quick",
    episodes=20,
    max_steps=40,
    seeds={"5.2.1": 2, "5.2.2": 2, "5.2.3": 2, "5.3": 2, "5.4": 2},
    checkpoints=11,
    final_episodes=10,
)


def get_profile(name: str) -> Profile:
    check_choice("reproduce", "profile", name, PROFILES)
    return PAPER if name == "paper" else QUICK


def check_section(section: str) -> None:
    check_choice("reproduce", "section", section, (*RUNNABLE, "all"))


def sections_of(section: str) -> tuple[str, ...]:
    """'all' (every paper section, then the sensitivity runs) or one section id, checked."""
    check_section(section)
    return RUNNABLE if section == "all" else (section,)


@dataclass(frozen=True)
class Cell:
    """One configuration of a section, trained with several seeds."""

    section: str
    where: Selector
    specs: tuple[RunSpec, ...]
    reference: bool = False  # heuristic reference beside Table 5, no paper row

    @property
    def id(self) -> str:
        return ",".join(f"{k}={self.where[k]}" for k in sorted(self.where))

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(s.seed for s in self.specs)

    def matches(self, selector: Selector) -> bool:
        return selector_matches(selector, self.where)


def _cell(
    section: str,
    profile: Profile,
    algo: str,
    start: str,
    n_agents: int,
    n_targets: int,
    seeds: Sequence[int],
    omega2: float | None = None,
    reference: bool = False,
) -> Cell:
    env = EnvConfig(
        n_agents=n_agents, n_targets=n_targets, start=start, max_steps=profile.max_steps
    )
    algo_config = _budget(algo, profile)
    where: Selector = {"algo": algo, "start": start, "n_agents": n_agents, "n_targets": n_targets}
    if omega2 is not None:
        algo_config["omega2"] = omega2
        where["omega2"] = omega2
    specs = tuple(RunSpec(algo, env, dict(algo_config), seed) for seed in seeds)
    return Cell(section, where, specs, reference)


def _budget(algo: str, profile: Profile) -> dict[str, Any]:
    """The profile's budget, restricted to the fields the algorithm's config has."""
    fields = {f.name for f in dataclasses.fields(get_algorithm(algo).config_cls)}
    budget = {
        "episodes": profile.episodes,
        "checkpoints": profile.checkpoints,
        "final_episodes": profile.final_episodes,
        **profile.stored_as,
    }
    return {k: v for k, v in budget.items() if k in fields and v is not None}


def section_cells(section: str, profile: Profile, seeds: int | None = None) -> list[Cell]:
    """The cells of one section; `seeds` overrides the profile's number of seeds (0, 1, ...)."""
    check_choice("section_cells", "section", section, SECTIONS)
    if seeds is not None:
        check_int("section_cells", "seeds", seeds, 1, 1000)
    n = profile.n_seeds(section) if seeds is None else seeds
    sd = range(n)
    if section == "5.2.1":
        return [
            _cell(section, profile, REINFORCE, start, 3, 15, sd, omega2)
            for start in ("centralized", "distributed")
            for omega2 in OMEGA2_VALUES
        ]
    if section == "5.2.2":
        return [
            _cell(section, profile, REINFORCE, "distributed", n_r, n_t, sd, 0.95)
            for n_r in (1, 3, 5)
            for n_t in (1, 3, 5, 10, 15)
        ]
    if section == "5.2.3":
        return [
            _cell(section, profile, REINFORCE, "distributed", n_r, n_t, sd, 0.95)
            for n_r in (3, 5)
            for n_t in (1, 3, 5, 10, 15, 20)
        ]
    if section == "5.3":
        return [
            _cell(section, profile, REINFORCE, "centralized", 3, 15, sd, 0.90),
            _cell(section, profile, REINFORCE, "distributed", 3, 15, sd, 0.95),
        ]
    cells = [_cell(section, profile, REINFORCE, "distributed", 3, 15, sd, 0.95)]
    cells += [_cell(section, profile, a, "distributed", 3, 15, sd) for a in BASELINES]
    cells += [
        _cell(section, profile, a, "distributed", 3, 15, sd, reference=True) for a in HEURISTICS
    ]
    return cells


def unique_specs(specs: Iterable[RunSpec]) -> list[RunSpec]:
    """Specs in first-seen order with duplicates (equal keys) dropped."""
    seen: set[str] = set()
    out = []
    for s in specs:
        if s.key not in seen:
            seen.add(s.key)
            out.append(s)
    return out


def of_algos(specs: Iterable[RunSpec], algos: Sequence[str] | None) -> list[RunSpec]:
    """The specs of these algorithms (all of them when algos is None)."""
    return [s for s in specs if algos is None or s.algo in algos]


def profile_specs(
    profile: Profile, sections: Iterable[str] = SECTIONS, seeds: int | None = None
) -> list[RunSpec]:
    """Every run the sections need, each once."""
    return unique_specs(
        s for sec in sections for cell in section_cells(sec, profile, seeds) for s in cell.specs
    )


def find_cell(cells: Iterable[Cell], selector: Selector) -> Cell | None:
    """The one cell matching `selector`, None if none; ValueError if several do."""
    hits = [c for c in cells if c.matches(selector)]
    if len(hits) > 1:
        raise ValueError(f"selector {selector} matches {len(hits)} cells: {[c.id for c in hits]}")
    return hits[0] if hits else None
