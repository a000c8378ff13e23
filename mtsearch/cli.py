"""python -m mtsearch {train, show, reproduce}.

`train` gets one flag per EnvConfig field and per field of the chosen algorithm's config
(kebab-case, typed), so every reading of SPEC is reachable from the command line.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import re
import shutil
import socket
import sys
import tempfile
import textwrap
import types
import typing
import urllib.parse
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from mtsearch.algos.partial import PartialStateError, TrainingDiverged
from mtsearch.checkout import missing_checkout
from mtsearch.config import START_MODES, TARGET_MODES, EnvConfig
from mtsearch.runs import RunResult, RunSpec, RunStore, RunStoreError

DEFAULT_ALGO = "reinforce-ap"
RUNS_DIR = "results/runs"
CHOICES = {"start": START_MODES, "target_mode": TARGET_MODES}
CORE_FLAGS = ("algo", "env", "seeds", "runs_dir", "device", "workers", "scheduler")
ENVS = ("search", "two-step", "matrix-qtran")
# (metric key, column, format, what the column means: printed as the table's legend)
TABLE_METRICS = (
    ("succ", "succ%", "{:.2f}", "episodes that found all N_T targets, %"),
    ("avg_tgt", "avg_tgt", "{:.2f}", "targets found per episode (J_t, Eq. 8)"),
    ("avg_rew", "avg_rew", "{:.1f}", "undiscounted reward per episode"),
    ("avg_time_discovery", "t_disc", "{:.1f}", "mean step at which a target was found"),
    ("avg_time_steps", "t_steps", "{:.1f}", "episode length, steps"),
    ("avg_time_ms", "t_ms", "{:.2f}", "wall-clock time per evaluation episode, ms"),
    ("rate_tgt", "rate%", "{:.2f}", "targets found / N_T, %"),
    ("J_star", "J*", "{:.2f}", "total benefit omega1*J_t + (1 - omega1)*reward/100 (Eq. 10)"),
)
SHOW_PROTOCOLS = ("paper", "final")
PROTOCOL_LEGEND = (
    "protocol: paper = one greedy episode at each checkpoint during training (--checkpoints), "
    "final = --final-episodes greedy episodes after training; each value is the mean over "
    "the seeds listed"
)
SHOW_FORMATS = ("table", "csv", "json")
PIPE_WIDTH = 100  # table width when stdout is no terminal
MIN_WIDTH = 40  # narrower terminals get lines of this width
NO_LABEL = "-"  # the config label of an algorithm's only config
# Dask's own connect waits 30 s and ends in a traceback; a plain TCP dial answers sooner.
SCHEDULER_TIMEOUT_S = 3.0
DIALED_SCHEMES = ("tcp", "tls", "ws", "wss")  # inproc and ucx: nothing to dial from here
DASK_PORT = 8786


class HelpFormatter(argparse.HelpFormatter):
    """Adds '(default X)' to every flag whose help does not state its default itself."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or "default" in text:
            return text
        if action.default is None or action.default is argparse.SUPPRESS:
            return text
        return f"{text} (default {str(action.default).replace('%', '%%')})"


class TrainError(RuntimeError):
    """Some populations failed to train; the others are stored."""


def get_algorithm(name: str) -> Any:
    from mtsearch.algos.registry import get_algorithm as lookup

    return lookup(name)


def algorithm_names() -> tuple[str, ...]:
    from mtsearch.algos.registry import ALGORITHMS

    return tuple(ALGORITHMS)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["reproduce"] and (problem := missing_checkout("reproduce")):
        # Before parsing: its flags are not the problem, and a wheel has nothing to run.
        print(f"mtsearch reproduce: error: {problem}", file=sys.stderr)
        return 2
    parser = build_parser(_algo_in(argv), with_reproduce=argv[:1] == ["reproduce"])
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
        "--device", type=_device, default="cpu", help="torch device: cpu, cuda or cuda:N"
    )
    train.add_argument(
        "--workers", type=_positive_int, default=1, help="local processes (default 1)"
    )
    train.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="Dask scheduler to send the runs to (default $MTSEARCH_SCHEDULER, else local)",
    )
    env_group = train.add_argument_group("environment (EnvConfig; defaults: SPEC §1)")
    _add_dataclass_flags(env_group, EnvConfig, "env", taken=CORE_FLAGS)
    if algo in names:
        cls = get_algorithm(algo).config_cls
        taken = CORE_FLAGS + tuple(f.name for f in dataclasses.fields(EnvConfig))
        _add_dataclass_flags(
            train.add_argument_group(f"{algo} ({cls.__name__})"), cls, "algo", taken
        )
    train.set_defaults(run=_train, command_parser=train)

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
    show.set_defaults(run=_show, command_parser=show)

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
    return parser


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
    _check_scheduler(parser, getattr(args, "scheduler", None))
    if hasattr(args, "device"):
        try:
            _device(args.device)
        except argparse.ArgumentTypeError as err:
            parser.error(f"argument --device: {err}")
    if hasattr(args, "results_dir"):
        results = _results_dir(args)
        _check_writable(parser, "--results-dir", results)
        # The run store is checked where it exists; a notebook-only section never makes it.
        if (results / "runs").exists():
            _check_writable(parser, "--results-dir", results / "runs")


def _algo_in(argv: list[str]) -> str | None:
    if not argv or argv[0] != "train":
        return None
    for k, a in enumerate(argv):
        if a == "--algo" and k + 1 < len(argv):
            return argv[k + 1]
        if a.startswith("--algo="):
            return a.split("=", 1)[1]
    return DEFAULT_ALGO


# ---- typed flags from dataclass fields ------------------------------------------------------


def _add_dataclass_flags(group, cls: type, prefix: str, taken: Iterable[str]) -> None:
    hints = typing.get_type_hints(cls)
    taken = set(taken)
    for f in dataclasses.fields(cls):
        parse, metavar, choices = _parser_for(f.name, hints[f.name])
        if choices is None and hints[f.name] is str:
            choices = _checked_choices(cls, f.name)
            metavar = "{" + ",".join(choices) + "}" if choices else metavar
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        text = f"default {_show_value(default)}"
        if choices is not None:
            text = "one of " + ", ".join(str(c) for c in choices) + "; " + text
        group.add_argument(
            _flag(f.name, prefix, taken),
            dest=f"{prefix}:{f.name}",
            type=parse,
            metavar=metavar,
            default=argparse.SUPPRESS,
            help=text,
        )


def _checked_choices(cls: type, name: str) -> tuple[str, ...] | None:
    """The values a config's own check allows for a text field, read from its 'allowed one of'
    answer to a value no field takes: the help lists them without a copy kept here."""
    try:
        cls(**{name: "\0"})
    except (ValueError, TypeError) as err:
        m = re.search(rf"\.{name} = .* is invalid: allowed one of (.*)$", str(err))
        if m:
            return tuple(re.findall(r"'([^']*)'", m.group(1)))
    return None


def _parser_for(name: str, tp: Any) -> tuple[Callable[[str], Any], str, tuple | None]:
    if name in CHOICES:
        choices = CHOICES[name]
        return _choice(choices), "{" + ",".join(str(c) for c in choices) + "}", choices
    if tp is bool:
        return _bool, "{true,false}", None
    if tp is int:
        return _typed(int, "an integer"), "INT", None
    if tp is float:
        return _typed(float, "a number"), "X", None
    if tp is str:
        return str, "TEXT", None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        parse, metavar, choices = _parser_for(name, inner)
        return _or_none(parse), f"{metavar}|none", choices
    if origin is tuple:
        item = args[0]
        if typing.get_origin(item) is tuple:
            return _points, "X:Y,X:Y,...", None
        kind = _typed(item, "a number" if item is float else "an integer")
        return _list_of(kind), "A,B,...", None
    return str, "TEXT", None


def _typed(kind: type, what: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None

    return parse


def _bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "1", "yes"):
        return True
    if lowered in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _choice(choices: tuple) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        for c in choices:
            if str(c) == text.strip():
                return c
        allowed = ", ".join(str(c) for c in choices)
        raise argparse.ArgumentTypeError(f"expected one of {allowed}, got {text!r}")

    return parse


def _list_of(item: Callable[[str], Any]) -> Callable[[str], tuple]:
    def parse(text: str) -> tuple:
        parts = [p for p in text.split(",") if p.strip()]
        if not parts:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
        return tuple(item(p.strip()) for p in parts)

    return parse


def _points(text: str) -> tuple:
    num = _typed(float, "a number")
    points = []
    for part in (p for p in text.split(",") if p.strip()):
        xy = part.split(":")
        if len(xy) != 2:
            raise argparse.ArgumentTypeError(
                f"expected X:Y pairs separated by commas, got {text!r}"
            )
        points.append((num(xy[0]), num(xy[1])))
    return tuple(points)


def _or_none(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def wrapped(text: str) -> Any:
        return None if text.strip().lower() == "none" else parse(text)

    return wrapped


def _positive_int(text: str) -> int:
    value = _typed(int, "an integer")(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _device(text: str) -> str:
    """A torch device this machine has, checked before any work (cuda:7 on a 1-GPU box)."""
    if text == "cpu":
        return text  # no torch import for the default
    import torch

    try:
        dev = torch.device(text)
    except RuntimeError:
        dev = None
    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if dev is not None and dev.type == "cpu":
        return text
    if dev is not None and dev.type == "cuda" and n and (dev.index or 0) < n:
        return text
    if not n:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: no CUDA device here; allowed cpu")
    allowed = ", ".join(["cpu", "cuda", *(f"cuda:{k}" for k in range(n))])
    raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed {allowed}")


def _show_value(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(":".join(map(str, v)) if isinstance(v, tuple) else str(v) for v in value)
    return str(value)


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


def _results_dir(args: argparse.Namespace) -> Path:
    from mtsearch.experiments.section import default_results_dir

    return Path(args.results_dir or default_results_dir(getattr(args, "profile", "paper")))


def _check_writable(parser: argparse.ArgumentParser, flag: str, folder: Path) -> None:
    """Create the folder and write a probe file in it, so a bad path fails before training
    rather than when the first run is saved."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-probe-"):
            pass
    except OSError as err:
        parser.error(f"argument {flag}: {folder} is not a writable folder ({err.strerror or err})")


def _check_scheduler(parser: argparse.ArgumentParser, given: str | None) -> None:
    """--scheduler (else $MTSEARCH_SCHEDULER) well formed and answering, before any work."""
    from mtsearch.experiments.executor import SCHEDULER_ENV, scheduler_address

    flag = "--scheduler" if given else "$" + SCHEDULER_ENV
    try:
        address = scheduler_address(given)
    except ValueError as err:
        parser.error(f"argument {flag}: {str(err).split(' = ', 1)[-1]}")
    if address is None or address.partition("://")[0] not in DIALED_SCHEMES:
        return
    tried = address.partition("://")[2]
    try:
        parts = urllib.parse.urlsplit("//" + tried)
        tried = f"{parts.hostname}:{parts.port or DASK_PORT}"
        socket.create_connection(
            (parts.hostname, parts.port or DASK_PORT), timeout=SCHEDULER_TIMEOUT_S
        ).close()
    except (OSError, ValueError) as err:
        reason = getattr(err, "strerror", None) or str(err) or type(err).__name__
        parser.error(
            f"argument {flag}: {address} is unreachable (tried {tried} for up to "
            f"{SCHEDULER_TIMEOUT_S:g} s: {reason})"
        )


def _config_error(
    parser: argparse.ArgumentParser,
    err: ValueError,
    prefix: str,
    taken: Iterable[str],
    given: dict[str, Any],
    build: Callable[[dict[str, Any]], Any],
) -> None:
    """Turn 'Owner.field = value is invalid: ...' into argparse's 'argument --flag: ...'. A field
    left at its default is no flag the user typed: name the flag that made the default invalid.
    `build` makes the config from some of the `given` fields."""
    m = re.match(r"^[\w.]+?\.(\w+)((?:\[\d+\])*) = (.*)$", str(err), re.S)
    if m is None:
        parser.error(str(err))
    name, index, rest = m.groups()
    flag = _flag(name, prefix, taken)
    value, _, allowed = rest.partition(" is invalid: allowed ")
    if name in given or not allowed:
        parser.error(f"argument {flag}{index}: {rest}")
    culprits = [k for k in given if _fails_on(build, {k: given[k]}, name)]
    if not culprits:
        parser.error(f"argument {flag}: its default {value} is invalid here: allowed {allowed}")
    set_by = " ".join(f"{_flag(k, prefix, taken)} {_show_value(given[k])}" for k in culprits)
    parser.error(f"{set_by} needs {flag} {_needs(allowed, value)} (default {value})")


def _fails_on(build: Callable[[dict[str, Any]], Any], kw: dict[str, Any], name: str) -> bool:
    try:
        build(kw)
    except ValueError as err:
        return re.match(rf"^[\w.]+?\.{name}\b", str(err)) is not None
    return False


def _needs(allowed: str, value: str) -> str:
    """'an integer in [2, 6]' missed by a default of 51 -> 'at most 6'."""
    m = re.fullmatch(r"an integer (?:in \[(-?\d+), (-?\d+)\]|>= (-?\d+))", allowed)
    if m is None or not re.fullmatch(r"-?\d+", value):
        return f"to be {allowed}"
    lo, hi = int(m.group(1) or m.group(3)), m.group(2) and int(m.group(2))
    if hi is not None and int(value) > hi:
        return f"at most {hi}"
    if int(value) < lo:
        return f"at least {lo}"
    return f"to be {allowed}"


def _flag(name: str, prefix: str, taken: Iterable[str]) -> str:
    """--field, or --prefix-field where a core or env flag already has that name."""
    return "--" + (name if name not in taken else f"{prefix}_{name}").replace("_", "-")


# ---- train ----------------------------------------------------------------------------------


def _train(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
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
        _config_error(parser, err, "env", CORE_FLAGS, env_kw, lambda kw: EnvConfig(**kw))
    algorithm = get_algorithm(args.algo)
    if args.env != "search":
        if "game" not in {f.name for f in dataclasses.fields(algorithm.config_cls)}:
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

        _config_error(parser, err, "algo", env_fields, algo_kw, build)
    _check_scheduler(parser, args.scheduler)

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
        _check_writable(parser, "--runs-dir", store.root)
        try:
            _train_specs(algorithm, todo, store, args)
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
    print(format_table(results, _terminal_width()))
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


# ---- show -----------------------------------------------------------------------------------


def _show(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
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
        print(format_table(results, _terminal_width()))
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


def _terminal_width() -> int:
    if not sys.stdout.isatty():
        return PIPE_WIDTH
    return max(MIN_WIDTH, shutil.get_terminal_size((PIPE_WIDTH, 24)).columns)


def format_table(results: Sequence[RunResult], width: int = PIPE_WIDTH) -> str:
    """One block per algorithm, one entry per config (mean over its seeds) naming only the
    fields that differ within the algorithm, lines at most `width`; then a legend."""
    by_algo: dict[str, list[RunResult]] = {}
    for r in sorted(results, key=lambda r: (r.spec.algo, r.spec.seed)):
        by_algo.setdefault(r.spec.algo, []).append(r)
    blocks = [_algo_block(algo, runs, width) for algo, runs in by_algo.items()]
    return "\n\n".join([*blocks, _legend(width)])


def _algo_block(algo: str, runs: Sequence[RunResult], width: int) -> str:
    configs: dict[str, list[RunResult]] = {}
    for r in runs:
        configs.setdefault(_config_id(r.spec), []).append(r)
    flat = [_fields(group[0].spec) for group in configs.values()]
    varying = [k for k in dict.fromkeys(k for f in flat for k in f) if _differs(flat, k)]
    shared = {k: v for k, v in flat[0].items() if k not in varying}
    title = _title(algo, len(runs), len(configs), shared, varying)
    entries = []
    for f, group in zip(flat, configs.values(), strict=True):
        label = _label(f, varying)
        rows = [
            [_seed_ranges([r.spec.seed for r in group]) if p == SHOW_PROTOCOLS[0] else "", p]
            + [_mean_cell(group, p, key, fmt) for key, _, fmt, _ in TABLE_METRICS]
            for p in SHOW_PROTOCOLS
        ]
        entries.append((label, rows))
    header = ["config", "seeds", "protocol", *(h for _, h, _, _ in TABLE_METRICS)]
    return "\n".join(
        textwrap.wrap(title, width, subsequent_indent="  ") + _grid(header, entries, width)
    )


def _title(
    algo: str, n_runs: int, n_configs: int, shared: dict[str, Any], varying: Sequence[str]
) -> str:
    """'qmix (3x15, distributed): 5 runs, 1 config', the setting only where all runs share it."""
    setting = []
    if {"n_agents", "n_targets"} <= set(shared):
        setting.append(f"{shared['n_agents']}x{shared['n_targets']}")
    if "start" in shared:
        setting.append(shared["start"])
    title = f"{algo} ({', '.join(setting)}): " if setting else f"{algo}: "
    title += f"{_count(n_runs, 'run')}, {_count(n_configs, 'config')}"
    return title + ("; differing: " + ", ".join(varying) if varying else "")


def _label(fields: dict[str, Any], varying: Sequence[str]) -> str:
    """The differing fields as key=value, N_R and N_T together as N_RxN_T."""
    parts = []
    if {"n_agents", "n_targets"} & set(varying):
        parts.append(f"{fields['n_agents']}x{fields['n_targets']}")
    skip = {"n_agents", "n_targets"}
    parts += [f"{k}={_show_value(fields[k])}" for k in varying if k in fields and k not in skip]
    return " ".join(parts) or NO_LABEL


def _fields(spec: RunSpec) -> dict[str, Any]:
    return {**spec.env.to_dict(), **spec.algo_config}


def _differs(flat: Sequence[dict[str, Any]], key: str) -> bool:
    return len({_show_value(f.get(key)) for f in flat}) > 1


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _mean_cell(runs: Sequence[RunResult], protocol: str, key: str, fmt: str) -> str:
    values = [r.metrics.get(protocol, {}).get(key, math.nan) for r in runs]
    values = [v for v in values if v is not None and not math.isnan(v)]
    return fmt.format(sum(values) / len(values)) if values else "-"


def _seed_ranges(seeds: Sequence[int]) -> str:
    """[0, 1, 2, 5] -> '0-2,5'."""
    parts: list[list[int]] = []
    for s in sorted(seeds):
        if parts and s == parts[-1][-1] + 1:
            parts[-1].append(s)
        else:
            parts.append([s])
    return ",".join(str(p[0]) if len(p) == 1 else f"{p[0]}-{p[-1]}" for p in parts)


GAP = "  "


def _grid(header: list[str], entries: list[tuple[str, list[list[str]]]], width: int) -> list[str]:
    """Rows under `header`, each entry's label in the first column when the whole table fits
    the width, else on lines of its own above its rows. Metric columns that still do not fit
    go to further blocks that repeat the labels and the key columns (seeds, protocol)."""
    cells = [header[1:], *(row for _, rows in entries for row in rows)]
    widths = [max(len(row[k]) for row in cells) for k in range(len(header) - 1)]
    label_w = max(len(header[0]), *(len(label) for label, _ in entries))
    above = _span(label_w, widths) > width
    lead_w, keys = (0 if above else label_w), 2
    blocks: list[list[int]] = [[]]
    for k in range(keys, len(widths)):
        cols = [*range(keys), *blocks[-1], k]
        if blocks[-1] and _span(lead_w, [widths[c] for c in cols]) > width:
            blocks.append([])
        blocks[-1].append(k)
    lines = []
    for block in blocks:
        cols = [*range(keys), *block]
        w = [lead_w, *(widths[c] for c in cols)]
        lines.append(_line(["" if above else header[0], *(header[c + 1] for c in cols)], w))
        for label, rows in entries:
            if above and label != NO_LABEL:
                lines += textwrap.wrap(label, width, break_on_hyphens=False)
            for k, row in enumerate(rows):
                lead = "" if above or k else label
                lines.append(_line([lead, *(row[c] for c in cols)], w))
    return lines


def _span(config_w: int, widths: Sequence[int]) -> int:
    return config_w + sum(widths) + len(GAP) * len(widths)


def _line(cells: Sequence[str], widths: Sequence[int]) -> str:
    return GAP.join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()


def _legend(width: int) -> str:
    col = max(len(h) for _, h, _, _ in TABLE_METRICS) + 2
    lines = []
    for _, header, _, meaning in TABLE_METRICS:
        lines += textwrap.wrap(header.ljust(col) + meaning, width, subsequent_indent=" " * col)
    return "\n".join(lines + textwrap.wrap(PROTOCOL_LEGEND, width, subsequent_indent="  "))


def _config_id(spec: RunSpec) -> str:
    return spec.replace(seed=0).key


def run_record(result: RunResult) -> dict[str, Any]:
    """Everything a script needs of one run: its spec, its metrics, its speed (NaN as null)."""
    return _no_nan(
        {
            "name": result.spec.name,
            "algo": result.spec.algo,
            "seed": result.spec.seed,
            **result.spec.to_dict(),
            "metrics": result.metrics,
            "wall_time_s": result.wall_time_s,
            "episodes_per_s": result.episodes_per_s,
        }
    )


def _no_nan(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_no_nan(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def format_csv(results: Sequence[RunResult]) -> str:
    """One row per run; nested fields as dotted columns (env.n_targets, metrics.paper.succ),
    lists as JSON, missing and NaN values empty."""
    rows = [_flatten(run_record(r)) for r in results]
    columns = list(dict.fromkeys(k for row in rows for k in row))
    out = io.StringIO()
    writer = csv.DictWriter(out, columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def _flatten(record: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        elif isinstance(value, list):
            flat[prefix + key] = json.dumps(value)
        else:
            flat[prefix + key] = "" if value is None else value
    return flat


def _unavailable(err: ImportError) -> Callable[[argparse.Namespace, Any], int]:
    def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
        parser.error(f"the reproduction pipeline is not available ({err})")
        return 2

    return run
