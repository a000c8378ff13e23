"""Distance to the ceiling (sweep-cover) of every Table 5 algorithm, on fake runs."""

from __future__ import annotations

import numpy as np
import pytest
from exp_fakes import fake_result

from mtsearch.experiments import bands, ceiling
from mtsearch.experiments.grids import QUICK, section_cells
from mtsearch.experiments.section import summarize_cell
from mtsearch.experiments.section_types import CellResult, cell_records
from mtsearch.metrics import bootstrap_ci
from mtsearch.runs import RunStore

# per-target find probability of each fake algorithm: the ceiling finds all, qmix none
RATES = {"sweep-cover": 1.0, "reinforce-ap": 0.9, "qmix": 0.3}


@pytest.fixture(scope="module")
def fake_section(tmp_path_factory):
    store = RunStore(tmp_path_factory.mktemp("runs"))
    results = []
    for cell in section_cells("5.4", QUICK, 2):
        rate = RATES.get(cell.where["algo"], 0.6)
        runs = [fake_result(s, rate) for s in cell.specs]
        for r in runs:
            store.save(r)
        results.append(CellResult(cell, runs, summarize_cell(runs)))
    return cell_records(results), store, {c.cell.where["algo"]: c.runs for c in results}


def _row(md: str, name: str) -> list[str]:
    line = next(ln for ln in md.splitlines() if ln.startswith(f"| {name} |"))
    return line.removesuffix(" |").split(" | ")[1:]


def test_last_target_step_is_the_length_of_successful_episodes():
    episodes = {"targets_found": np.array([3, 2, 3]), "length": np.array([40, 400, 60])}
    assert ceiling.last_target_step(episodes, 3) == 50.0
    assert np.isnan(ceiling.last_target_step(episodes, 4))


def test_distance_to_the_ceiling_table(fake_section):
    cells, store, runs = fake_section
    md = ceiling.ceiling_markdown(cells, store)
    assert md.startswith("final protocol; last_target_step = mean length")
    header = next(ln for ln in md.splitlines() if ln.startswith("| algorithm |"))
    assert header.count("to sweep-cover [95 % CI]") == 3
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and "algorithm" not in ln]
    names = [ln.split(" | ")[0][2:] for ln in rows]
    assert names == [*ceiling.LEARNERS, "sweep-cover (ceiling)"]
    # values: mean over seeds with a bootstrap CI over seeds; Δ = algorithm − ceiling
    steps = {
        a: [ceiling.last_target_step(r.final_episodes, 15) for r in runs[a]]
        for a in ("reinforce-ap", "sweep-cover")
    }
    mean, lo, hi = bootstrap_ci(steps["reinforce-ap"], method="seeds")
    d, dlo, dhi = bands.difference_ci(steps["reinforce-ap"], steps["sweep-cover"])
    row = _row(md, "reinforce-ap")
    assert row[4] == f"{mean:.2f} [{lo:.2f}, {hi:.2f}]"
    assert row[5] == f"{d:+.2f} [{dlo:+.2f}, {dhi:+.2f}]"
    succ = [c for c in cells if c["where"]["algo"] == "reinforce-ap"][0]["final"]["succ"]
    top = [c for c in cells if c["where"]["algo"] == "sweep-cover"][0]["final"]["succ"]
    d, dlo, dhi = bands.difference_ci(succ["per_seed"], top["per_seed"])
    assert row[1] == f"{d:+.2f} [{dlo:+.2f}, {dhi:+.2f}]"
    assert _row(md, "sweep-cover (ceiling)")[0].startswith("100.00 [100.00, 100.00]")
    # qmix never finds all 15 targets: no last-target step, no distance on it
    assert _row(md, "qmix")[4:] == ["—", "—"]
    # the paper protocol reads the checkpoint episodes
    assert ceiling.ceiling_markdown(cells, store, "paper").startswith("paper protocol;")


def test_missing_cells_are_named(fake_section):
    cells, store, _ = fake_section
    assert "no runs of §5.4" in ceiling.ceiling_markdown(None, store)
    no_top = [c for c in cells if c["where"]["algo"] != "sweep-cover"]
    assert "no runs for sweep-cover" in ceiling.ceiling_markdown(no_top, store)
    no_maven = [c for c in cells if c["where"]["algo"] != "maven"]
    md = ceiling.ceiling_markdown(no_maven, store)
    assert "No runs yet for maven." in md and "| maven |" not in md
    with pytest.raises(ValueError, match="protocol"):
        ceiling.ceiling_markdown(cells, store, "train")
