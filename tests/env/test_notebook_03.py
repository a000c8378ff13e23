"""notebooks/03_model.ipynb executes under papermill and writes its three figures."""

from pathlib import Path

import nbformat
import papermill
import pytest

from tests.notebook_checks import stray_outputs

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "03_model.ipynb"
FIGURES = ("odor_avoidance", "start_layouts", "random_trajectory")


@pytest.mark.slow
def test_notebook_03_runs_and_saves_figures(tmp_path):
    out = tmp_path / "03_model.ipynb"
    papermill.execute_notebook(
        str(NOTEBOOK),
        str(out),
        parameters={"seed": 1, "results_dir": str(tmp_path / "results")},
        kernel_name="python3",
        cwd=str(NOTEBOOK.parent),
        progress_bar=False,
    )
    nb = nbformat.read(out, as_version=4)
    assert nb.metadata["papermill"]["parameters"]["seed"] == 1
    assert not stray_outputs(nb)
    for name in FIGURES:
        path = tmp_path / "results" / "03_model" / "figures" / f"{name}.png"
        assert path.stat().st_size > 5000
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "targets found:" in printed
