"""`mtsearch train`: train runs (one per seed) into the run store, then print their table.

Its flags are the core ones, one per EnvConfig field and one per field of the chosen
algorithm's config (`flags.py`); training runs in this process, or through the pipeline's
executor with --workers or a scheduler.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from collections.abc import Sequence
from typing import Any

from mtsearch.algos.configs import config_class
from mtsearch.algos.partial import PartialStateError, TrainingDiverged
from mtsearch.algos.registry import ALGORITHMS, get_algorithm
from mtsearch.cli.checks import check_scheduler, check_writable, device
from mtsearch.cli.flags import HelpFormatter, add_dataclass_flags, config_error, positive_int
from mtsearch.cli.table import format_table, terminal_width
from mtsearch.config import EnvConfig
from mtsearch.runs import RunResult, RunSpec, RunStore, RunStoreError

DEFAULT_ALGO = "reinforce-ap"
RUNS_DIR = "results/runs"
CORE_FLAGS = ("algo", "env", "seeds", "runs_dir", "device", "workers", "scheduler")
ENVS = ("search", "two-step", "matrix-qtran")


class TrainError(RuntimeError):
    """Some populations failed to train; the others are stored."""


def algorithm_names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def add_parser(sub, algo: str | None) -> None:
    """`train`, with the flags of `algo`'s config where `algo` is a registered name."""
    names = algorithm_names()
    train = sub.add_parser(
        "train",
        help="train runs (one per seed) into the run store",
        formatter_class=HelpFormatter,
        usage="mtsearch train [--algo NAME] [--seeds SEEDS] [--ENV-FIELD VALUE ...] "
        "[--ALGO-FIELD VALUE ...] (-h lists every flag)",
    )
    train.add_argument(
        "--algo", default=DEFAULT_ALGO, choices=names, help=f"algorithm (default {DEFAULT_ALGO})"
    )
    train.add_argument(
        "--env",
        default="search",
        choices=ENVS,
        help="search: the paper's model (EnvConfig flags below); else a published game "
        "(algorithms with a `game` setting only)",
    )
    train.add_argument(
        "--seeds", default="0", help='seeds: "3", "0-4", "0,2,5" or a mix like "0-2,7"'
    )
    train.add_argument("--runs-dir", default=RUNS_DIR, help="run store folder")
    train.add_argument(
        "--device", type=device, default="cpu", help="torch device: cpu, cuda or cuda:N"
    )
    train.add_argument(
        "--workers", type=positive_int, default=1, help="local processes (default 1)"
    )
    train.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="Dask scheduler to send the runs to (default $MTSEARCH_SCHEDULER, else local)",
    )
    env_group = train.add_argument_group("environment (EnvConfig; defaults: SPEC §1)")
    add_dataclass_flags(env_group, EnvConfig, "env", taken=CORE_FLAGS)
    if algo in names:
        cls = config_class(algo)
        taken = CORE_FLAGS + tuple(f.name for f in dataclasses.fields(EnvConfig))
        add_dataclass_flags(
            train.add_argument_group(f"{algo} ({cls.__name__})"), cls, "algo", taken
        )
    train.set_defaults(run=run, command_parser=train)


def algo_in(argv: list[str]) -> str | None:
    """The algorithm whose config flags `train` offers, read from argv before parsing (the
    parser depends on it); None for another command."""
    if not argv or argv[0] != "train":
        return None
    for k, a in enumerate(argv):
        if a == "--algo" and k + 1 < len(argv):
            return argv[k + 1]
        if a.startswith("--algo="):
            return a.split("=", 1)[1]
    return DEFAULT_ALGO


def parse_seeds(text: str) -> list[int]:
    """'3' -> [3]; '0-4' -> [0..4]; '0,2,5' -> [0, 2, 5]; ranges and lists mix."""
    seeds: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if m is None:
            raise ValueError(f"{text!r} is invalid: allowed N, A-B or a comma list of them")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"{text!r} is invalid: range {part.strip()} runs backwards")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{text!r} is invalid: a seed is listed twice")
    return seeds


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Check every flag, skip the runs already stored, train the others, print the table."""
    given = vars(args)
    env_kw = {k.split(":", 1)[1]: v for k, v in given.items() if k.startswith("env:")}
    algo_kw = {k.split(":", 1)[1]: v for k, v in given.items() if k.startswith("algo:")}
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as err:
        parser.error(f"argument --seeds: {err}")
    try:
        env = EnvConfig(**env_kw)
    except ValueError as err:
        config_error(parser, err, "env", CORE_FLAGS, env_kw, lambda kw: EnvConfig(**kw))
    if args.env != "search":
        if "game" not in {f.name for f in dataclasses.fields(config_class(args.algo))}:
            parser.error(f"argument --env: {args.algo} runs only on 'search'")
        if algo_kw.get("game", args.env) != args.env:
            parser.error(f"argument --env: {args.env!r} contradicts --game {algo_kw['game']!r}")
        algo_kw["game"] = args.env
    env_fields = CORE_FLAGS + tuple(f.name for f in dataclasses.fields(EnvConfig))
    try:
        specs = [RunSpec(args.algo, env, algo_kw, s) for s in seeds]
    except ValueError as err:

        def build(kw: dict[str, Any]) -> RunSpec:
            return RunSpec(args.algo, env, kw, seeds[0])

        config_error(parser, err, "algo", env_fields, algo_kw, build)
    check_scheduler(parser, args.scheduler)

    store = RunStore(args.runs_dir)
    todo = []
    try:
        for spec in specs:
            if store.has(spec):
                print(f"skip {spec.name} (seed {spec.seed}): already in {args.runs_dir}")
            else:
                todo.append(spec)
    except RunStoreError as err:
        print(f"mtsearch train: error: {err}", file=sys.stderr)
        return 1
    if todo:
        check_writable(parser, "--runs-dir", store.root)
        try:
            _train_specs(get_algorithm(args.algo), todo, store, args)
        except (RunStoreError, TrainError, PartialStateError, TrainingDiverged) as err:
            print(f"mtsearch train: error: {err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            kept = sum(store.json_path(s).exists() for s in todo)
            print(
                f"\ninterrupted: {kept} of {len(todo)} new runs are stored; run the same "
                "command again to resume the others from their last checkpoint",
                file=sys.stderr,
            )
            return 130
    results = [store.load(s) for s in specs]
    print(format_table(results, terminal_width()))
    return 0


def _populations(algorithm: Any, specs: Sequence[RunSpec]) -> list[list[RunSpec]]:
    """Specs grouped by the algorithm's population key, in first-seen order."""
    groups: dict[Any, list[RunSpec]] = {}
    for spec in specs:
        groups.setdefault(algorithm.population_key(spec), []).append(spec)
    return list(groups.values())


def _episodes(spec: RunSpec) -> int:
    return int(spec.algo_config.get("episodes", 0))


def _train_specs(algorithm: Any, todo: list[RunSpec], store: RunStore, args) -> None:
    """In process: save each run as its trainer yields it. With workers or a scheduler: the
    pipeline's executor (mtsearch.experiments.executor), which saves each finished task."""
    from mtsearch.algos.partial import discard_partial
    from mtsearch.experiments.claims import TaskClaims
    from mtsearch.experiments.executor import (
        ExecutorError,
        TrainingProgress,
        partial_dir,
        resume_options,
        run_specs,
        scheduler_address,
    )

    local = scheduler_address(args.scheduler) is None
    progress = TrainingProgress(sum(_episodes(s) for s in todo), warm_up=local)
    progress.begin()
    try:
        if args.workers == 1 and local:
            resume = resume_options(algorithm, partial_dir(store))
            claims = TaskClaims(store, _populations(algorithm, todo))
            for population, claim in claims.in_turn():
                with claim:
                    results = algorithm.train(
                        population, device=args.device, progress=progress, **resume
                    )
                    if resume:
                        # Saved together: a rerun then finds the same population and resumes it.
                        results = list(results)
                    for result in results:
                        _save(store, result, progress)
                    discard_partial(partial_dir(store), [s.key for s in population])
        else:
            try:
                run_specs(
                    todo,
                    store,
                    workers=args.workers,
                    scheduler=args.scheduler,
                    device=args.device,
                    progress=progress,
                )
            except ExecutorError as err:
                raise TrainError(str(err)) from err
    finally:
        progress.close()


def _save(store: RunStore, result: RunResult, progress: Any) -> None:
    store.save(result)
    succ = result.metrics.get("paper", {}).get("succ", math.nan)
    progress.write(f"saved {result.spec.name} (seed {result.spec.seed}, paper succ {succ:.2f}%)")
