"""The figures read without the code: axis labels with units, legends, and a caption saying what
the lines, bands and error bars are (checked on the matplotlib figures of fake sections)."""

from __future__ import annotations

import numpy as np
import pytest
from exp_fakes import fake_result

from mtsearch.experiments import plots
from mtsearch.experiments.curves import moving_average
from mtsearch.experiments.grids import QUICK, section_cells
from mtsearch.experiments.section import run_section
from mtsearch.runs import RunStore


@pytest.fixture(scope="module")
def sections(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    store = RunStore(root / "runs")
    out = {}
    for sec in ("5.2.1", "5.2.2", "5.3", "5.4"):
        for cell in section_cells(sec, QUICK, 2):
            for spec in cell.specs:
                if not store.has(spec):
                    store.save(fake_result(spec))
        out[sec] = run_section(sec, "quick", results_dir=root, workers=1, figures=False)
    return out


@pytest.fixture(scope="module")
def figures(sections):
    """Every figure of the sections by file stem, as drawn (before `save_figure` writes it)."""
    drawn = {}
    save = plots.save_figure

    def keep(fig, path):
        drawn[path.stem] = fig
        return save(fig, path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots, "save_figure", keep)
        for res in sections.values():
            plots.section_figures(res)
    return drawn


def _caption(fig) -> str:
    return " ".join(t.get_text() for t in fig.texts)


def _legend(fig) -> list[str]:
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def test_fig10_metrics_have_units_and_the_error_bars_are_named(figures):
    fig = figures["fig10"]
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "success rate (%, all targets found)",
        "targets found per episode",
        "episode length (steps)",
        "J* = 0.75·targets + 0.25·reward/100",
    ]
    assert {ax.get_xlabel() for ax in fig.axes} == {"number of targets N_T"}
    legend = fig.axes[0].get_legend()
    assert legend.get_title().get_text() == "agents"
    assert [t.get_text() for t in legend.get_texts()] == ["N_R = 1", "N_R = 3", "N_R = 5"]
    # the error bars drawn are lo_seeds / hi_seeds: the bootstrap CI over per-seed means
    assert "error bar: 95 % bootstrap CI over the seeds' means" in _caption(fig)


def test_training_curves_name_axes_and_the_band(figures, sections):
    for sec, fid in (("5.2.1", "fig8"), ("5.2.2", "fig11_nt15"), ("5.4", "fig15")):
        fig = figures[fid]
        assert {ax.get_xlabel() for ax in fig.axes} == {"training episode"}
        ylabels = [ax.get_ylabel() for ax in fig.axes]
        assert ylabels[:2] == ["targets found per episode", "episode reward (undiscounted)"]
        caption = _caption(fig)
        window = plots._window(len(sections[sec].cells[0].runs[0].curves["targets_found"]))
        assert f"Line: mean over the 2 seeds of each seed's {window}-episode trailing" in caption
        assert "shaded band: min–max over the 2 seeds" in caption
    assert "faint band: min–max of its per-seed means" in _caption(figures["fig15"])
    assert "sweep (reference)" in _legend(figures["fig15"])


def test_band_drawn_is_the_min_max_over_seeds(figures, sections):
    # what the caption says is what fill_between draws: the first cell's band in the first panel
    fig = figures["fig8"]
    cell = next(c for c in sections["5.2.1"].cells if c.cell.where["start"] == "centralized")
    curves = [r.curves["targets_found"] for r in cell.runs]
    _, lo, hi = plots.seed_band(curves, plots._window(len(curves[0])))
    band = fig.axes[0].collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == pytest.approx(lo.min()) and band.max() == pytest.approx(hi.max())
    smoothed = np.stack([moving_average(c, plots._window(len(c))) for c in curves])
    assert np.allclose(lo, smoothed.min(axis=0)) and np.allclose(hi, smoothed.max(axis=0))


def test_trajectories_have_axis_labels_and_a_legend_for_found_and_unfound_targets(figures):
    for fid in ("fig13", "fig14"):
        fig = figures[fid]
        panels = [ax for ax in fig.axes if ax.axison]
        assert panels and all(ax.get_xlabel() == "x (units)" for ax in panels)
        assert all(ax.get_ylabel() == "y (units)" for ax in panels)
        assert all(
            ax.get_title().startswith("step ") and ", reward " in ax.get_title() for ax in panels
        )
        assert _legend(fig) == [
            "target not found yet",
            "target found",
            "agent 0",
            "agent 1",
            "agent 2",
        ]
        assert "reward: accumulated up to that step" in _caption(fig)
    fig16 = figures["fig16"]
    assert "target found" in _legend(fig16) and "invalid: share of agent steps" in _caption(fig16)
