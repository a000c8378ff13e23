"""notebooks/04_algorithm.ipynb executes under papermill and writes its three figures."""

from pathlib import Path

import nbformat
import papermill
import pytest

from tests.notebook_checks import stray_outputs

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "04_algorithm.ipynb"
FIGURES = ("eq21_frequencies", "beta_trace", "training_curves", "diagnostics")


@pytest.mark.slow
def test_notebook_04_runs_and_saves_figures(tmp_path):
    out = tmp_path / "04_algorithm.ipynb"
    papermill.execute_notebook(
        str(NOTEBOOK),
        str(out),
        parameters={
            "episodes": 4,
            "seeds": [3],
            "samples": 400,
            "results_dir": str(tmp_path / "results"),
        },
        kernel_name="python3",
        cwd=str(NOTEBOOK.parent),
        progress_bar=False,
    )
    nb = nbformat.read(out, as_version=4)
    assert nb.metadata["papermill"]["parameters"]["seeds"] == [3]
    assert not stray_outputs(nb)
    for name in FIGURES:
        path = tmp_path / "results" / "04_algorithm" / "figures" / f"{name}.png"
        assert path.stat().st_size > 5000
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "targets found, last" in printed and "actions chosen:" in printed
    assert "entropy, last" in printed and "no stored Table 3 runs" in printed
