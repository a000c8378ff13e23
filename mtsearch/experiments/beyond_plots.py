"""SPEC §7's study figures: succ and rate_tgt against the targets' speed, trajectories among
obstacles, and a GIF of an episode whose targets move."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from mtsearch.experiments.beyond import CEILING, CONDITIONS, ROW_NAMES, WALK
from mtsearch.experiments.plots import (
    METRIC_LABELS,
    add_caption,
    episode_gif,
    plot_algorithm_trajectories,
    save_figure,
)
from mtsearch.experiments.section_types import CellResult

SPEED_METRICS = ("succ", "rate_tgt")
LABELS = {**METRIC_LABELS, "rate_tgt": "target search rate (%, targets found / N_T)"}
OBSTACLE_CONDITION = "obstacles-8"  # the denser layout shows the detours best
GIF_CONDITION = WALK[-1]  # the fastest random walk: the longest target tracks


def _at(cells: Sequence[CellResult], condition: str, row: str) -> CellResult | None:
    for c in cells:
        if c.cell.where["condition"] == condition and c.cell.where["row"] == row:
            return c
    return None


def plot_speed(cells: Sequence[CellResult], path: Path) -> Path:
    """succ and rate_tgt (columns) under each protocol (rows) against the random walk's v_max,
    one line per algorithm, error bars the 95 % stratified-bootstrap CI."""
    speeds = {c.name: c.walk_speed for c in CONDITIONS if c.name in WALK}
    fig, axes = plt.subplots(2, len(SPEED_METRICS), figsize=(11, 8), squeeze=False)
    # Offsets keep the error bars of algorithms at one speed apart.
    offsets = np.linspace(-0.006, 0.006, len(ROW_NAMES))
    for i, protocol in enumerate(("final", "paper")):
        for j, metric in enumerate(SPEED_METRICS):
            ax = axes[i][j]
            for k, row in enumerate(ROW_NAMES):
                pts = [(speeds[w], _at(cells, w, row)) for w in WALK]
                pts = [(v, c.stats[protocol][metric]) for v, c in pts if c is not None]
                if not pts:
                    continue
                x = np.array([v for v, _ in pts]) + offsets[k]
                y = np.array([st["mean"] for _, st in pts], dtype=float)
                err = np.array(
                    [[m - st["lo"], st["hi"] - m] for m, (_, st) in zip(y, pts, strict=True)]
                )
                ls = "--" if row.startswith("sweep") or row == "random" else "-"
                ax.errorbar(x, y, yerr=err.T, marker="o", ms=3, ls=ls, capsize=2, label=row)
            ax.set_xlabel("random walk v_max (× V_R; 0 = static)")
            ax.set_ylabel(LABELS.get(metric, metric), fontsize=9)
            ax.set_title(f"{protocol} protocol", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("SPEC §7: algorithms of Table 5's configuration as targets move")
    add_caption(
        fig,
        "Point: mean over the pooled episodes of the protocol (final: the trained policy's "
        "greedy episodes; paper: the ε = 0 checkpoint episodes) of every seed; error bar: 95 % "
        "stratified-bootstrap CI. Dashed: references that do not learn. Points at one speed "
        "are spread slightly apart.",
    )
    return save_figure(fig, path)


def best_learner(cells: Sequence[CellResult], condition: str) -> CellResult | None:
    """The learner cell of `condition` with the highest final succ, then rate_tgt."""
    hits = [c for c in cells if c.cell.where["condition"] == condition and not c.cell.reference]

    def score(c: CellResult) -> tuple[float, float]:
        return tuple(float(c.stats["final"][m]["mean"]) for m in SPEED_METRICS)

    return max(hits, key=score, default=None)


def beyond_figures(cells: Sequence[CellResult], out_dir: Path) -> dict[str, Path]:
    """Every figure whose cells are stored, by name."""
    figs = {}
    if any(_at(cells, w, r) for w in WALK for r in ROW_NAMES):
        figs["speed"] = plot_speed(cells, out_dir / "speed.png")
    learner, sweep = (
        best_learner(cells, OBSTACLE_CONDITION),
        _at(cells, OBSTACLE_CONDITION, CEILING),
    )
    shown = [c for c in (learner, sweep) if c is not None]
    if shown:
        title = f"{OBSTACLE_CONDITION}: the best learner's and {CEILING}'s best run"
        figs["obstacles"] = plot_algorithm_trajectories(shown, out_dir / "obstacles.png", title)
    moving = best_learner(cells, GIF_CONDITION)
    if moving is not None:
        best = moving.best_run()
        env = best.spec.env
        figs["moving_gif"] = episode_gif(
            best.trajectory, out_dir / "moving.gif", env.width, env.height
        )
    return figs
