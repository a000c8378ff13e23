"""SPEC §5 grids: runs per section, profiles, deduplication across sections."""

from __future__ import annotations

import pytest

from mtsearch.experiments import grids
from mtsearch.experiments.grids import PAPER, QUICK, find_cell, profile_specs, section_cells
from mtsearch.paper import load_paper

# SPEC §5 table: cells x seeds
PAPER_RUNS = {"5.2.1": 5 * 2 * 5, "5.2.2": 3 * 5 * 3, "5.2.3": 2 * 6 * 3, "5.3": 2 * 5}
REINFORCE_SECTIONS = ("5.2.1", "5.2.2", "5.2.3", "5.3")


@pytest.mark.parametrize("section", REINFORCE_SECTIONS)
def test_paper_run_counts_per_section(section):
    cells = section_cells(section, PAPER)
    assert sum(len(c.specs) for c in cells) == PAPER_RUNS[section]
    for c in cells:
        for s in c.specs:
            assert s.algo_config["episodes"] == 10_000
            assert s.env.max_steps == 400
            assert s.algo_config["checkpoints"] == 51


def test_paper_reinforce_runs_are_deduplicated_across_sections():
    specs = profile_specs(PAPER, REINFORCE_SECTIONS)
    # 50 (5.2.1) + 45 - 3 (5.2.2's 3x15 = 5.2.1 distributed 0.95, seeds 0-2)
    # + 36 - 30 (5.2.3's N_T <= 15 cells are 5.2.2's) + 0 (5.3 = 5.2.1's best cells)
    assert len(specs) == 50 + 42 + 6
    assert len({s.key for s in specs}) == len(specs)


def test_section_5_3_trains_nothing_new():
    a = {s.key for s in profile_specs(PAPER, ["5.2.1"])}
    assert {s.key for s in profile_specs(PAPER, ["5.3"])} <= a


def test_5_4_grid_seven_algorithms_and_three_references():
    pytest.importorskip("mtsearch.algos.heuristics")
    cells = section_cells("5.4", PAPER)
    algos = [c.where["algo"] for c in cells]
    # The paper's six, then MAPPO (ours, not in the paper).
    learners = ["reinforce-ap", "qmix", "iql", "vdn", "qtran", "maven", "mappo"]
    assert algos == [*learners, "random", "sweep", "sweep-cover"]
    assert [c.reference for c in cells] == [False] * 7 + [True] * 3
    assert all(len(c.specs) == 5 for c in cells)
    assert all(c.where["start"] == "distributed" for c in cells)
    # REINFORCE of Table 5 is the Table 3 omega2 = 0.95 run
    t3 = find_cell(section_cells("5.2.1", PAPER), {"start": "distributed", "omega2": 0.95})
    assert [s.key for s in t3.specs] == [s.key for s in cells[0].specs]


def test_quick_profile_has_the_same_grid_shapes():
    for section in REINFORCE_SECTIONS:
        paper = section_cells(section, PAPER)
        quick = section_cells(section, QUICK)
        assert [c.where for c in paper] == [c.where for c in quick]
        assert all(len(c.specs) == 2 for c in quick)
        for c in quick:
            assert {s.env.max_steps for s in c.specs} == {40}
            assert {s.algo_config["episodes"] for s in c.specs} == {20}
            assert {s.algo_config["checkpoints"] for s in c.specs} == {11}
            assert {s.algo_config["final_episodes"] for s in c.specs} == {10}


def test_seeds_override_and_bad_values():
    assert [c.seeds for c in section_cells("5.2.1", PAPER, seeds=1)][0] == (0,)
    with pytest.raises(ValueError, match="section"):
        section_cells("5.9", PAPER)
    with pytest.raises(ValueError, match="seeds"):
        section_cells("5.2.1", PAPER, seeds=0)
    with pytest.raises(ValueError, match="profile"):
        grids.get_profile("huge")
    with pytest.raises(ValueError, match="section"):
        grids.sections_of("6")


def test_every_paper_row_has_exactly_one_cell():
    paper = load_paper()
    for table in paper.tables.values():
        if table.section == "5.4":
            pytest.importorskip("mtsearch.algos.heuristics")
        cells = section_cells(table.section, QUICK)
        for row in table.rows:
            assert find_cell(cells, row.where) is not None, (table.id, row.label)


def test_every_ordering_claim_names_cells_of_its_section():
    paper = load_paper()
    for claim in paper.claims:
        if not claim.pairs or claim.section == "5.4":
            continue
        cells = section_cells(claim.section, QUICK)
        for a, b in claim.pairs:
            assert find_cell(cells, a) is not None and find_cell(cells, b) is not None, claim.id
