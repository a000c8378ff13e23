"""The paper's figures from our runs: curves with a band over seeds, histograms, trajectories.

Every function writes PNGs (or a GIF) and returns their paths; `section_figures` makes all the
figures of one section under <results_dir>/<section>/figures/.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from mtsearch.env.viewer import draw_obstacles, draw_target_tracks  # noqa: E402
from mtsearch.experiments import conciseness  # noqa: E402
from mtsearch.experiments.curves import moving_average  # noqa: E402
from mtsearch.experiments.grids import HEURISTICS  # noqa: E402
from mtsearch.experiments.section_types import CellResult, SectionResult  # noqa: E402

AGENT_COLORS = ("tab:green", "tab:red", "tab:purple", "tab:blue", "tab:brown")
CURVE_KEYS = (
    ("targets_found", "targets found per episode"),
    ("reward", "episode reward (undiscounted)"),
)
TIME_KEY = ("length", "episode length (steps)")
# Axis labels of the paper-protocol metrics (mtsearch.metrics; J* is Eq. 10 under SPEC §3).
METRIC_LABELS = {
    "succ": "success rate (%, all targets found)",
    "avg_tgt": "targets found per episode",
    "avg_time_steps": "episode length (steps)",
    "J_star": "J* = 0.75·targets + 0.25·reward/100",
}
FOUND_COLOR, UNFOUND_COLOR = "orange", "black"
# Levels of the policies that do not learn: greys, apart from the learners' colour cycle.
REFERENCE_STYLES = (("tab:gray", ":"), ("black", "--"))


def seed_band(
    curves: Sequence[np.ndarray], window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds of the smoothed curves, and the min / max over seeds."""
    n = min(len(c) for c in curves)
    stack = np.stack([moving_average(np.asarray(c)[:n], window) for c in curves])
    return stack.mean(axis=0), stack.min(axis=0), stack.max(axis=0)


def _window(n: int) -> int:
    return max(1, n // 50)


def plot_curves(
    groups: Sequence[tuple[str, CellResult]],
    path: Path,
    title: str,
    keys: Sequence[tuple[str, str]] = CURVE_KEYS,
    references: Sequence[tuple[str, CellResult]] = (),
) -> Path:
    """One panel per curve key, one line per labelled cell, band = min..max over seeds.
    References (policies that do not learn) are dashed levels across the whole x range: their
    mean over every episode, band = min..max of the per-seed means."""
    fig, axes = plt.subplots(1, len(keys), figsize=(5.2 * len(keys), 4.3), squeeze=False)
    for ax, (key, ylabel) in zip(axes[0], keys, strict=True):
        for label, cr in groups:
            curves = [np.asarray(r.curves[key]) for r in cr.runs if key in r.curves]
            if not curves:
                continue
            mean, lo, hi = seed_band(curves, _window(len(curves[0])))
            x = np.arange(1, mean.size + 1)
            (line,) = ax.plot(x, mean, label=label, lw=1.2)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        for (label, cr), (color, ls) in zip(references, REFERENCE_STYLES, strict=False):
            levels = [float(np.mean(r.curves[key])) for r in cr.runs if key in r.curves]
            if not levels:
                continue
            ax.axhline(np.mean(levels), color=color, ls=ls, lw=1.0, label=f"{label} (reference)")
            ax.axhspan(min(levels), max(levels), color=color, alpha=0.08, lw=0)
        ax.set_xlabel("training episode")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    add_caption(fig, _curves_caption(groups, references))
    return save_figure(fig, path)


def _seeds(cells: Sequence[CellResult]) -> str:
    counts = sorted({len(cr.runs) for cr in cells})
    if not counts:  # only references drawn: a section whose learners are all in training
        return "the seeds"
    if len(counts) == 1:
        return f"the {counts[0]} seeds"
    return f"the seeds ({counts[0]}–{counts[-1]} per cell)"  # a section still in training


def _curves_caption(
    groups: Sequence[tuple[str, CellResult]], references: Sequence[tuple[str, CellResult]]
) -> str:
    cells = [cr for _, cr in groups]
    n = min((len(r.curves["targets_found"]) for cr in cells for r in cr.runs), default=0)
    text = (
        f"Line: mean over {_seeds(cells)} of each seed's {_window(n)}-episode trailing moving "
        f"average of its training episodes; shaded band: min–max over {_seeds(cells)}."
    )
    if references:
        text += (
            " Reference (does not learn): horizontal line at its mean over all episodes, "
            "faint band: min–max of its per-seed means."
        )
    return text


def add_caption(fig, text: str, handles: Sequence[Line2D] = ()) -> None:
    """What the lines, bands or error bars are, as a caption under the panels (with a legend of
    every panel above it, if given), so the figure reads without the code."""
    width, height = fig.get_size_inches()
    # About 14 characters of 8 pt text per inch, 0.15 in per line: room for the wrapped text.
    caption_in = 0.15 * math.ceil(len(text) / (14 * width)) + 0.1
    fig.text(0.5, 0.05 / height, text, ha="center", va="bottom", fontsize=8, wrap=True)
    bottom_in = caption_in
    if handles:
        ncol = max(2, min(len(handles), int(width / 1.5)))
        fig.legend(
            handles=handles,
            loc="lower center",
            bbox_to_anchor=(0.5, caption_in / height),
            ncol=ncol,
            fontsize=8,
        )
        bottom_in += 0.25 * math.ceil(len(handles) / ncol) + 0.1
    fig.tight_layout(rect=(0, bottom_in / height, 1, 1))


def plot_histograms(
    cells: Sequence[CellResult], path: Path, title: str, metrics: Sequence[str]
) -> Path:
    """Fig. 10: bars per N_T, one bar per N_R, error bars = 95 % CI over seeds (paper protocol)."""
    n_agents = sorted({c.cell.where["n_agents"] for c in cells})
    n_targets = sorted({c.cell.where["n_targets"] for c in cells})
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.6 * len(metrics), 3.8), squeeze=False)
    width = 0.8 / len(n_agents)
    for ax, metric in zip(axes[0], metrics, strict=True):
        for i, n_r in enumerate(n_agents):
            means, errs = [], [[], []]
            for n_t in n_targets:
                hit = [
                    c
                    for c in cells
                    if c.cell.where["n_agents"] == n_r and c.cell.where["n_targets"] == n_t
                ]
                st = hit[0].stats["paper"][metric] if hit else {}
                m = _f(st.get("mean"))
                means.append(m)
                errs[0].append(max(0.0, m - _f(st.get("lo_seeds"), m)))
                errs[1].append(max(0.0, _f(st.get("hi_seeds"), m) - m))
            x = np.arange(len(n_targets)) + (i - (len(n_agents) - 1) / 2) * width
            ax.bar(x, means, width, yerr=errs, capsize=2, label=f"N_R = {n_r}")
        ax.set_xticks(np.arange(len(n_targets)), [str(t) for t in n_targets])
        ax.set_xlabel("number of targets N_T")
        ax.set_ylabel(METRIC_LABELS.get(metric, metric), fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].legend(title="agents", fontsize=8, title_fontsize=8)
    fig.suptitle(title)
    add_caption(
        fig,
        "Bar: mean over the pooled paper-protocol episodes (the ε = 0 checkpoint episodes of "
        f"each of {_seeds(cells)}); error bar: 95 % bootstrap CI over the seeds' means.",
    )
    return save_figure(fig, path)


def _f(v, default: float = np.nan) -> float:
    return default if v is None else float(v)


def _draw_state(ax, traj: dict, step: int, width: float, height: float) -> None:
    pos = np.asarray(traj["positions"])
    step = min(step, len(pos) - 1)
    targets = np.asarray(traj["targets"])
    if "obstacles" in traj:  # SPEC §7
        draw_obstacles(ax, traj["obstacles"], float(traj["obstacle_radius"]))
    if "target_positions" in traj:  # moving targets: where they were then, and their tracks
        tracks = np.asarray(traj["target_positions"])[: step + 1]
        draw_target_tracks(ax, tracks)
        targets = tracks[-1]
    found_step = np.asarray(traj["found_step"])
    found = (found_step >= 0) & (found_step <= step)
    ax.scatter(*targets[~found].T, marker="^", c=UNFOUND_COLOR, s=28)
    ax.scatter(*targets[found].T, marker="^", c=FOUND_COLOR, s=28)
    for i in range(pos.shape[1]):
        color = AGENT_COLORS[i % len(AGENT_COLORS)]
        ax.plot(pos[: step + 1, i, 0], pos[: step + 1, i, 1], color=color, lw=1)
        ax.scatter(pos[step, i, 0], pos[step, i, 1], color=color, s=30, zorder=3)
    reward = np.asarray(traj["reward"])
    total = float(reward[:step].sum()) if step else 0.0
    ax.set_title(f"step {step}, reward {total:.1f}", fontsize=9)
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (units)", fontsize=7)
    ax.set_ylabel("y (units)", fontsize=7)
    ax.tick_params(labelsize=7)


def _state_handles(n_agents: int) -> list[Line2D]:
    """Legend of a trajectory panel: target markers by state, one path colour per agent."""
    targets = [
        Line2D([], [], ls="", marker="^", color=UNFOUND_COLOR, label="target not found yet"),
        Line2D([], [], ls="", marker="^", color=FOUND_COLOR, label="target found"),
    ]
    agents = [
        Line2D([], [], color=AGENT_COLORS[i % len(AGENT_COLORS)], marker="o", label=f"agent {i}")
        for i in range(n_agents)
    ]
    return targets + agents


STATE_CAPTION = (
    "Each agent's path up to the panel's step, dot: its position then; reward: accumulated up "
    "to that step. Area m × n in units; agents move 1 unit per step."
)


def plot_snapshots(
    traj: dict, steps: Sequence[int], path: Path, title: str, width=100.0, height=100.0
) -> Path:
    """Figs 13, 14, 16: the trajectory up to each listed step, and the whole episode last.

    Each panel's reward is the one accumulated up to its step (the paper's is unspecified).
    """
    last = len(np.asarray(traj["positions"])) - 1
    # Steps past a shorter episode's end would repeat its last frame.
    panels = [s for s in steps if s < last] + [last]
    cols = (len(panels) + 1) // 2
    # at least 6 in wide, so the legend and caption below fit a short episode's 1-2 panels
    fig, axes = plt.subplots(2, cols, figsize=(max(3.0 * cols, 6.0), 7.0))
    flat = axes.ravel()
    for ax, step in zip(flat, panels, strict=False):
        _draw_state(ax, traj, step, width, height)
    for ax in flat[len(panels) :]:
        ax.axis("off")
    fig.suptitle(title)
    add_caption(fig, STATE_CAPTION, _state_handles(np.asarray(traj["positions"]).shape[1]))
    return save_figure(fig, path)


def episode_gif(traj: dict, path: Path, width=100.0, height=100.0, frames: int = 60) -> Path:
    """An animated GIF of one recorded episode (pillow writer)."""
    last = len(np.asarray(traj["positions"])) - 1
    steps = np.unique(np.linspace(0, last, min(frames, last + 1)).astype(int))
    fig, ax = plt.subplots(figsize=(4.6, 5.6))

    def draw(step):
        ax.clear()
        _draw_state(ax, traj, int(step), width, height)

    draw(0)  # lays the caption out around a drawn panel; the frames keep its place
    add_caption(fig, STATE_CAPTION, _state_handles(np.asarray(traj["positions"]).shape[1]))

    anim = animation.FuncAnimation(fig, draw, frames=steps)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=animation.PillowWriter(fps=8))
    plt.close(fig)
    return path


def plot_algorithm_trajectories(
    cells: Sequence[CellResult], path: Path, title: str | None = None
) -> Path:
    """Fig. 16: each algorithm's best run, its whole greedy episode above its training curve."""
    fig, axes = plt.subplots(2, len(cells), figsize=(3.0 * len(cells), 7.0), squeeze=False)
    for j, c in enumerate(cells):
        best = c.best_run()
        env = best.spec.env
        traj = best.trajectory
        _draw_state(axes[0][j], traj, len(np.asarray(traj["positions"])) - 1, env.width, env.height)
        share = conciseness.invalid_share(traj, env)
        name = c.cell.where.get("row", c.cell.where["algo"])  # a study's row: algo and reading
        axes[0][j].set_title(f"{name} (seed {best.spec.seed}, invalid {share:.2f})", fontsize=9)
        curve = np.asarray(best.curves.get("targets_found", []), dtype=np.float64)
        if curve.size:
            smoothed = moving_average(curve, _window(curve.size))
            axes[1][j].plot(np.arange(1, curve.size + 1), smoothed, lw=1)
        axes[1][j].set_xlabel("training episode", fontsize=8)
        axes[1][j].set_ylabel("targets found per episode", fontsize=8)
        axes[1][j].tick_params(labelsize=7)
    fig.suptitle(title or f"fig16: best run per algorithm (invalid = {conciseness.METRIC})")
    n_agents = max(np.asarray(c.best_run().trajectory["positions"]).shape[1] for c in cells)
    text = (
        "Top: the best run's whole greedy episode (each agent's path, dot: its last position; "
        "area m × n in units); invalid: share of agent steps whose detection disk senses no "
        "ground unsensed before. Bottom: its training curve, trailing moving average over 1/50 "
        "of its episodes."
    )
    add_caption(fig, text, _state_handles(n_agents))
    return save_figure(fig, path)


def save_figure(fig, path: Path) -> Path:
    """The figure as a PNG at `path` (folders made), closed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _label(where: dict, keys: Sequence[str]) -> str:
    names = {"omega2": "ω₂", "n_agents": "N_R", "n_targets": "N_T", "algo": ""}
    return ", ".join(f"{names[k]} = {where[k]}" if names[k] else str(where[k]) for k in keys)


def section_figures(res: SectionResult) -> dict[str, Path]:
    """All figures of one section, keyed by the paper's figure id (plus 'gif')."""
    out_dir = res.out_dir / "figures"
    cells = res.cells
    sec = res.section
    keys3 = (*CURVE_KEYS, TIME_KEY)
    figs: dict[str, Path] = {}
    if sec == "5.2.1":
        for fid, start in (("fig8", "centralized"), ("fig9", "distributed")):
            groups = [
                (_label(c.cell.where, ["omega2"]), c)
                for c in cells
                if c.cell.where["start"] == start
            ]
            figs[fid] = plot_curves(groups, out_dir / f"{fid}.png", f"{fid}: ω₂, {start} mode")
    elif sec == "5.2.2":
        figs["fig10"] = plot_histograms(
            cells,
            out_dir / "fig10.png",
            "fig10: paper protocol by N_R and N_T",
            ("succ", "avg_tgt", "avg_time_steps", "J_star"),
        )
        for n_t in sorted({c.cell.where["n_targets"] for c in cells}):
            groups = [
                (_label(c.cell.where, ["n_agents"]), c)
                for c in cells
                if c.cell.where["n_targets"] == n_t
            ]
            figs[f"fig11_nt{n_t}"] = plot_curves(
                groups, out_dir / f"fig11_nt{n_t}.png", f"fig11: N_T = {n_t}", keys3
            )
    elif sec == "5.2.3":
        for n_r in sorted({c.cell.where["n_agents"] for c in cells}):
            groups = [
                (_label(c.cell.where, ["n_targets"]), c)
                for c in cells
                if c.cell.where["n_agents"] == n_r
            ]
            figs[f"fig12_nr{n_r}"] = plot_curves(
                groups, out_dir / f"fig12_nr{n_r}.png", f"fig12: N_R = {n_r}", keys3
            )
    elif sec == "5.3":
        for fid, start in (("fig13", "centralized"), ("fig14", "distributed")):
            (cr,) = [c for c in cells if c.cell.where["start"] == start]
            best = cr.best_run()
            title = f"{fid}: {start}, ω₂ = {cr.cell.where['omega2']}, seed {best.spec.seed}"
            env = best.spec.env
            steps = res.paper.figures[fid]["snapshots"]  # the paper's iteration numbers
            figs[fid] = plot_snapshots(
                best.trajectory, steps, out_dir / f"{fid}.png", title, env.width, env.height
            )
            figs[f"{fid}_gif"] = episode_gif(
                best.trajectory, out_dir / f"{fid}.gif", env.width, env.height
            )
    elif sec == "5.4":
        groups = [(c.cell.where["algo"], c) for c in cells]
        figs["fig15"] = plot_curves(
            [g for g in groups if g[0] not in HEURISTICS],
            out_dir / "fig15.png",
            "fig15: algorithms, N_R = 3, N_T = 15, distributed mode",
            keys3,
            references=[g for g in groups if g[0] in HEURISTICS],
        )
        figs["fig16"] = plot_algorithm_trajectories(cells, out_dir / "fig16.png")
    return figs
