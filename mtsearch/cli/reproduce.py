"""`mtsearch reproduce`: the paper's pipeline (mtsearch.experiments.reproduce), which brings
its own flags; what it would find out only after some work is checked first."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mtsearch.cli.checks import check_scheduler, check_writable, device
from mtsearch.cli.flags import HelpFormatter


def add_parser(sub, with_reproduce: bool) -> None:
    """`reproduce`; the pipeline's own flags are imported only when `with_reproduce`."""
    repro = sub.add_parser(
        "reproduce",
        help="the paper's experiments (mtsearch.experiments)",
        formatter_class=HelpFormatter,
    )
    repro.set_defaults(command_parser=repro)
    if with_reproduce:
        try:
            from mtsearch.experiments import reproduce as reproduce_module
        except ImportError as err:
            repro.set_defaults(run=_unavailable(err))
        else:
            reproduce_module.add_arguments(repro)
            repro.set_defaults(run=lambda args, p: _reproduce(reproduce_module, args, p))


def _reproduce(module: Any, args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """The pipeline, with its input errors (corrupt result files, failed tasks) as one line."""
    from mtsearch.experiments.executor import ExecutorError

    _check_reproduce_args(parser, args)
    try:
        return module.main(args) or 0
    except (ValueError, ExecutorError) as err:
        print(f"mtsearch reproduce: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "\ninterrupted: finished runs are stored; run the same command again to resume "
            "the others from their last checkpoint",
            file=sys.stderr,
        )
        return 130


def _check_reproduce_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """What the pipeline would find out only after some work: a dead scheduler, a GPU this
    machine lacks (its own --device check knows no GPU count), an unwritable results folder."""
    check_scheduler(parser, getattr(args, "scheduler", None))
    if hasattr(args, "device"):
        try:
            device(args.device)
        except argparse.ArgumentTypeError as err:
            parser.error(f"argument --device: {err}")
    if hasattr(args, "results_dir"):
        results = _results_dir(args)
        check_writable(parser, "--results-dir", results)
        # The run store is checked where it exists; a notebook-only section never makes it.
        if (results / "runs").exists():
            check_writable(parser, "--results-dir", results / "runs")


def _results_dir(args: argparse.Namespace) -> Path:
    from mtsearch.experiments.section import default_results_dir

    return Path(args.results_dir or default_results_dir(getattr(args, "profile", "paper")))


def _unavailable(err: ImportError) -> Callable[[argparse.Namespace, Any], int]:
    def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
        parser.error(f"the reproduction pipeline is not available ({err})")
        return 2

    return run
