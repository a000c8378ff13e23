"""`mtsearch show`: the metrics table (or csv / json records) of a run file or a folder of
runs; with --curves, one run's per-episode curves as a PNG."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mtsearch.cli.flags import HelpFormatter
from mtsearch.cli.records import format_csv, run_record
from mtsearch.cli.table import format_table, terminal_width
from mtsearch.cli.train import RUNS_DIR
from mtsearch.runs import RunStore, RunStoreError

SHOW_FORMATS = ("table", "csv", "json")


def add_parser(sub) -> None:
    show = sub.add_parser(
        "show",
        help="metrics table of a run file or of a folder of runs; --curves: one run's curves",
        formatter_class=HelpFormatter,
    )
    show.add_argument(
        "path",
        metavar="RUN_OR_DIR",
        help="a run's .json/.npz, or a run folder; with --curves a run file, or a run key "
        "(or a unique prefix of one) in --runs-dir",
    )
    show.add_argument(
        "--format",
        choices=SHOW_FORMATS,
        default="table",
        help="table: grouped by algorithm, fits the terminal; csv, json: one record per run",
    )
    show.add_argument(
        "--curves",
        action="store_true",
        help="plot the run's per-episode statistics into a PNG, from its live training log "
        "while it trains, else from its stored run (default off)",
    )
    show.add_argument(
        "--runs-dir",
        default=None,
        help=f"run store where --curves looks up a run key (default {RUNS_DIR})",
    )
    show.add_argument(
        "--out", default=None, help="PNG that --curves writes (default KEY-curves.png here)"
    )
    show.set_defaults(run=run, command_parser=show)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """The table, csv or json of the runs at RUN_OR_DIR; with --curves, `_show_curves`."""
    if args.curves:
        return _show_curves(args)
    for flag, value in (("--out", args.out), ("--runs-dir", args.runs_dir)):
        if value is not None:
            parser.error(f"argument {flag}: only with --curves")
    path = Path(args.path)
    try:
        if path.is_dir():
            store = RunStore(path)
            if not store.paths():
                parser.error(f"argument RUN_OR_DIR: {path} holds no run files (*.json)")
            results = list(store.iter_results())
        elif path.exists() or path.with_suffix(".json").exists():
            results = [RunStore(path.parent).load_path(path)]
        else:
            parser.error(f"argument RUN_OR_DIR: {path} does not exist")
    except RunStoreError as err:
        print(f"mtsearch show: error: {err}", file=sys.stderr)
        return 1
    if args.format == "json":
        print(json.dumps([run_record(r) for r in results], indent=1))
    elif args.format == "csv":
        sys.stdout.write(format_csv(results))
    else:
        print(format_table(results, terminal_width()))
    return 0


def _show_curves(args: argparse.Namespace) -> int:
    """Plot one run's curves; every failure is one line naming the argument, exit 1."""

    def error(text: str) -> int:
        print(f"mtsearch show: error: {text}", file=sys.stderr)
        return 1

    try:
        from mtsearch.algos.training_log import TrainingLogError
        from mtsearch.experiments.curves import (
            CurvesError,
            panel_order,
            plot_run_curves,
            run_curves,
        )
    except ImportError as err:
        return error(f"argument --curves: plotting is not available ({err})")
    try:
        curves = run_curves(args.path, args.runs_dir or RUNS_DIR)
    except (CurvesError, TrainingLogError, RunStoreError) as err:
        return error(f"argument RUN_OR_DIR: {err}")
    episode = curves.columns["episode"]
    if episode.size == 0:
        return error(f"argument RUN_OR_DIR: {curves.source} has no episodes yet")
    out = Path(args.out) if args.out else Path(f"{curves.key}-curves.png")
    try:
        plot_run_curves(curves, out)
    except (OSError, ValueError) as err:
        return error(f"argument --out: cannot write {out} ({err})")
    print(f"wrote {out} ({curves.label}, from {curves.source})")
    last = " ".join(f"{k}={curves.columns[k][-1]:.6g}" for k in panel_order(curves.columns))
    print(f"episode {episode[-1]}: {last}")
    return 0
