"""One run's per-episode training statistics as a figure (`mtsearch show --curves RUN`).

A run still training is read from its live training log (mtsearch.algos.training_log); a
finished one from the curves of its stored run file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mtsearch.algos.partial import PARTIAL_DIR
from mtsearch.algos.training_log import LOG_DIR, log_path, read_log
from mtsearch.runs import RunStore

FIRST = ("reward", "targets_found")  # panels in this order, then the rest as stored
PANELS_PER_ROW = 3


class CurvesError(ValueError):
    """RUN names no run, or more than one."""


class RunCurves(NamedTuple):
    key: str  # RunSpec key
    label: str  # run name (algo-key) when stored, else the key
    source: Path  # the CSV or run file read
    columns: dict[str, np.ndarray]  # "episode" and one array per statistic


def run_curves(run: str, runs_dir: str | os.PathLike[str]) -> RunCurves:
    """The statistics of RUN: a run file (.json/.npz/.csv), or a run key or unique prefix of one
    (or of a run name) in the store `runs_dir`, whose live training log wins over its file."""
    path = Path(run)
    if path.suffix == ".csv":
        return RunCurves(path.stem, path.stem, path, read_log(path))
    if path.suffix in (".json", ".npz") or os.sep in run or path.exists():
        if path.is_dir():
            raise CurvesError(f"{run} is a folder; --curves shows one run")
        return _stored(path)
    store = RunStore(runs_dir)
    names = {p.stem.rsplit("-", 1)[-1]: p for p in store.paths()}
    logs = Path(runs_dir) / PARTIAL_DIR
    live = {p.stem for p in (logs / LOG_DIR).glob("*.csv")}
    matches = sorted(
        key
        for key in set(names) | live
        if key.startswith(run) or (key in names and names[key].stem.startswith(run))
    )
    if not matches:
        raise CurvesError(f"no run {run!r} in {runs_dir} (no stored run or training log)")
    if len(matches) > 1:
        shown = ", ".join(matches[:5]) + (", ..." if len(matches) > 5 else "")
        raise CurvesError(f"{run!r} is ambiguous in {runs_dir}: {len(matches)} runs ({shown})")
    key = matches[0]
    label = names[key].stem if key in names else key
    if key in live:
        csv = log_path(logs, key)
        return RunCurves(key, label, csv, read_log(csv))
    return _stored(names[key])


def _stored(path: Path) -> RunCurves:
    result = RunStore(path.parent).load_path(path)
    # Per-episode scalars only: a training log has one number per episode and column too.
    curves = {k: v for k, v in result.curves.items() if np.ndim(v) == 1}
    n = min((len(v) for v in curves.values()), default=0)
    columns = {"episode": np.arange(n, dtype=np.int64)}
    columns.update({k: np.asarray(v, dtype=np.float64)[:n] for k, v in curves.items()})
    return RunCurves(result.spec.key, result.spec.name, path, columns)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` finite values (NaN where there are none); the
    first points average what exists so far. Every figure's smoothing."""
    values = np.asarray(values, dtype=np.float64)
    if window <= 1:
        return values
    finite = np.isfinite(values)
    total = np.cumsum(np.insert(np.where(finite, values, 0.0), 0, 0.0))
    count = np.cumsum(np.insert(finite, 0, False).astype(np.int64))
    idx = np.arange(1, values.size + 1)
    lo = np.maximum(idx - window, 0)
    n = count[idx] - count[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (total[idx] - total[lo]) / n, np.nan)


def panel_order(columns: Mapping[str, np.ndarray]) -> list[str]:
    names = [c for c in columns if c != "episode"]
    return [c for c in FIRST if c in names] + [c for c in names if c not in FIRST]


def plot_run_curves(curves: RunCurves, path: Path) -> Path:
    """One small panel per statistic: each episode's value, and its moving average."""
    names = panel_order(curves.columns)
    episode = curves.columns["episode"]
    window = max(1, episode.size // 50)
    cols = min(PANELS_PER_ROW, len(names))
    rows = math.ceil(len(names) / cols)
    # Figure + Agg canvas directly: no pyplot, so no global backend is chosen or changed.
    fig = Figure(figsize=(4.2 * cols, 3.0 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, name in zip(axes, names, strict=False):
        values = curves.columns[name]
        ax.plot(episode, values, lw=0.6, alpha=0.35, color="tab:blue")
        ax.plot(episode, moving_average(values, window), lw=1.2, color="tab:blue")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("training episode", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    fig.suptitle(f"{curves.label}: {episode.size} episodes (moving average of {window})")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
