"""Every §5 notebook executes under papermill with profile quick and writes its outputs; no
executed notebook, those committed under results/notebooks included, holds stderr or errors."""

from __future__ import annotations

import json

import nbformat
import pytest

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments.grids import BEYOND, MODEL_NOTEBOOKS, NOTEBOOKS
from mtsearch.experiments.reproduce import execute_notebook
from tests.notebook_checks import stray_outputs

EXPECTED_FIGURES = {
    "5.2.1": {"fig8", "fig9"},
    "5.2.2": {"fig10", "fig11_nt1", "fig11_nt15"},
    "5.2.3": {"fig12_nr3", "fig12_nr5"},
    "5.3": {"fig13", "fig14", "fig13_gif", "fig14_gif"},
    "5.4": {"fig15", "fig16"},
}


@pytest.mark.parametrize("name", [*MODEL_NOTEBOOKS.values(), *NOTEBOOKS.values()])
def test_committed_notebook_holds_no_stderr_or_error(name):
    paper_run = (REPO_ROOT / "results" / BEYOND / "metrics.json").exists()
    if name == NOTEBOOKS[BEYOND] and not paper_run:
        pytest.skip("SPEC §7's study has not run at the paper budget yet")
    nb = nbformat.read(REPO_ROOT / "results" / "notebooks" / name, as_version=4)
    assert not stray_outputs(nb)


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    # One folder for all notebooks, as make reproduce uses: §5.3 reuses §5.2.1's runs.
    return tmp_path_factory.mktemp("quick_results")


@pytest.mark.slow
@pytest.mark.parametrize("section", list(NOTEBOOKS))
def test_notebook_runs_under_papermill(section, results_dir):
    params = {"profile": "quick", "results_dir": str(results_dir), "seeds": None, "workers": 1}
    out = execute_notebook(section, results_dir, params)
    nb = nbformat.read(out, as_version=4)
    assert nb.metadata["papermill"]["parameters"]["profile"] == "quick"
    assert not stray_outputs(nb)
    shown = "".join(
        o.get("data", {}).get("text/markdown", "") for c in nb.cells for o in c.get("outputs", [])
    )
    data = json.loads((results_dir / section / "metrics.json").read_text())
    if section == "sensitivity":
        assert data["budget"]["full"] == {"episodes": 20, "max_steps": 40, "seeds": 2}
        assert len(data["selected"]) == 2 and "**(b) Full budget**" in shown
        return
    if section == BEYOND:
        assert data["budget"] == {"episodes": 20, "max_steps": 40, "seeds": 2}
        assert set(data["figures"]) == {"speed", "obstacles", "moving_gif"}
        assert "The static ceiling (sweep-cover)" in shown and "**succ, final protocol**" in shown
        shown_images = [
            o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})
        ]
        assert len(shown_images) == 2  # speed and obstacles (the GIF is shown as image/gif)
        return
    if section == "readings":
        assert data["budget"]["screen"] == {"episodes": 10, "max_steps": 40, "seeds": 2}
        assert len(data["selected"]) == 3 and "**Full budget**" in shown
        assert "P(best arm) per seed" in shown and "final entropy per seed" in shown
        for stage in ("screen", "full"):
            assert (results_dir / section / "figures" / f"diagnostics_{stage}.png").exists()
        joint = data["joint"]  # stage 2, every stage of it trained at the quick budget
        assert len(joint["effects"]) == 19 and len(joint["selected"]) == 3
        assert joint["fresh_seeds"] == [100, 101] and joint["confirm"]
        assert "Main effects and two-way interactions" in shown
        assert (results_dir / section / "figures" / "factorial_effects.png").exists()
        return
    assert data["profile"] == "quick" and data["budget"] == {"episodes": 20, "max_steps": 40}
    assert set(data["figures"]) >= EXPECTED_FIGURES[section]
    for rel in data["figures"].values():
        assert (results_dir / section / rel).stat().st_size > 1000
    assert all(len(c["seeds"]) == 2 for c in data["cells"])
    # a value the paper prints in the section's table (Tables 2, 4, 5), shown beside ours
    paper_value = {"5.2.1": "| 14.51 |", "5.2.3": "| 62.75 |", "5.4": "| 37.25 |"}
    if section in paper_value:
        assert paper_value[section] in shown
    assert "**Claims**" in shown
