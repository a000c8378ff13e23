"""python -m mtsearch {train, show, reproduce}: the parser and the dispatch to a command.

Each command is a module that adds its subparser and runs it (train.py, show.py,
reproduce.py); flags.py is the bridge from config dataclasses to typed flags, checks.py what
a command checks before any work, table.py and records.py the formats of stored runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mtsearch.checkout import missing_checkout
from mtsearch.cli import reproduce, show, train
from mtsearch.cli.flags import HelpFormatter


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["reproduce"] and (problem := missing_checkout("reproduce")):
        # Before parsing: its flags are not the problem, and a wheel has nothing to run.
        print(f"mtsearch reproduce: error: {problem}", file=sys.stderr)
        return 2
    parser = build_parser(train.algo_in(argv), with_reproduce=argv[:1] == ["reproduce"])
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        parser.print_help()
        return 2
    if extra:
        args.command_parser.error(f"unrecognized arguments: {' '.join(extra)}")
    return args.run(args, args.command_parser)


def build_parser(algo: str | None = None, with_reproduce: bool = False) -> argparse.ArgumentParser:
    """The parser; `algo` picks whose config fields `train` offers as flags, and the
    reproduction pipeline's own flags are imported only when `with_reproduce`."""
    parser = argparse.ArgumentParser(
        prog="mtsearch",
        description="Multi-agent massive-target search (Wang & Fang).",
        formatter_class=HelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="{train,show,reproduce}")
    train.add_parser(sub, algo)
    show.add_parser(sub)
    reproduce.add_parser(sub, with_reproduce)
    return parser
