"""python -m mtsearch reproduce: train what the profile needs, run the notebooks, write the report.

Killing it loses only the populations in flight: stored runs are skipped on the next start.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from jupyter_client import AsyncKernelManager

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments import beyond, readings_study, sensitivity
from mtsearch.experiments.executor import (
    TrainingProgress,
    check_scheduler,
    run_specs,
    scheduler_address,
)
from mtsearch.experiments.grids import (
    BEYOND,
    MODEL_NOTEBOOKS,
    MODEL_SECTIONS,
    NOTEBOOKS,
    PROFILES,
    READINGS_SECTION,
    RUNNABLE,
    SECTIONS,
    SENSITIVITY,
    get_profile,
    of_algos,
    profile_specs,
    section_cells,
    sections_of,
    unique_specs,
)
from mtsearch.experiments.readme import write_readme_results
from mtsearch.experiments.report import summary_rows, write_report
from mtsearch.experiments.section import default_results_dir
from mtsearch.runs import RunStore

NOTEBOOK_DIR = REPO_ROOT / "notebooks"
# The two-stage studies of Table 3 under other readings, by section id.
STUDIES = {SENSITIVITY: sensitivity.STUDY, READINGS_SECTION: readings_study.STUDY}
# The sections whose notebooks take --algos (the studies' stages need all their runs).
TRAINS_ALGOS = (*SECTIONS, BEYOND)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed an integer >= 1")
    return value


def _device(text: str) -> str:
    import torch

    try:
        dev = torch.device(text)
    except RuntimeError:
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda"):
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed cpu, cuda or cuda:N")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: no CUDA device here; use cpu")
    return text


def _algos(text: str) -> tuple[str, ...]:
    from mtsearch.algos.registry import ALGORITHMS

    names = tuple(a.strip() for a in text.split(",") if a.strip())
    bad = [a for a in names if a not in ALGORITHMS]
    if not names or bad:
        allowed = ", ".join(ALGORITHMS)
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed a comma list of {allowed}")
    return names


def _scheduler(text: str) -> str:
    try:
        check_scheduler("--scheduler", text)
    except ValueError as err:
        allowed = str(err).split("is invalid: ", 1)[-1]
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: {allowed}") from err
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile", choices=PROFILES, default="paper", help="budget (default paper)"
    )
    parser.add_argument(
        "--section",
        choices=(*RUNNABLE, "all"),
        default="all",
        help="one paper section (3 and 4: their notebooks only), sensitivity (Table 3 under "
        "other SPEC readings), readings, beyond (SPEC §7: moving targets, obstacles), or all",
    )
    parser.add_argument(
        "--workers", type=_positive_int, default=os.cpu_count() or 1, help="local processes"
    )
    parser.add_argument(
        "--scheduler",
        type=_scheduler,
        default=None,
        metavar="tcp://HOST:PORT",
        help="Dask scheduler to send the runs to (default $MTSEARCH_SCHEDULER, else local)",
    )
    parser.add_argument(
        "--results-dir",
        default=None,
        help="output folder (default results/ for paper, results/quick/ for quick)",
    )
    parser.add_argument(
        "--device", type=_device, default="cpu", help="torch device of the trainers (cpu, cuda:N)"
    )
    parser.add_argument(
        "--seeds", type=_positive_int, default=None, help="seeds per cell (default: the profile's)"
    )
    parser.add_argument(
        "--algos",
        type=_algos,
        default=None,
        metavar="A,B",
        help="train only these algorithms' runs (default all); the notebooks and the report "
        "show every run stored, the others as not run",
    )


def execute_notebook(section: str, results_dir: Path, parameters: dict[str, Any]) -> Path:
    """Run the section's notebook with papermill into <results_dir>/notebooks/."""
    name = {**MODEL_NOTEBOOKS, **NOTEBOOKS}[section]
    out = results_dir / "notebooks" / name
    out.parent.mkdir(parents=True, exist_ok=True)
    run_papermill(NOTEBOOK_DIR / name, out, parameters, NOTEBOOK_DIR)
    _scrub_paths(out)
    return out


def run_papermill(src: Path, out: Path, parameters: dict[str, Any], cwd: Path) -> None:
    import papermill

    papermill.execute_notebook(
        str(src),
        str(out),
        parameters=parameters,
        kernel_name="python3",
        cwd=str(cwd),
        progress_bar=False,
        kernel_manager_class=QuietKernelManager,
    )


# What the notebook kernel writes to its stderr on every run and is no error: ipykernel warns
# that its loopback TCP sockets are unencrypted, and logs the SIGINT that jupyter_client sends
# before each shutdown request when it lands outside a cell.
KERNEL_NOISE = (
    "Kernel is running over TCP without encryption",
    "KeyboardInterrupt caught in kernel",
)


class QuietKernelManager(AsyncKernelManager):
    """A kernel whose stderr reaches ours through a pipe that drops the KERNEL_NOISE lines."""

    async def start_kernel(self, **kw: Any) -> None:
        read_fd, write_fd = os.pipe()
        try:
            await super().start_kernel(stderr=write_fd, **kw)
        except BaseException:
            os.close(read_fd)
            raise
        finally:
            os.close(write_fd)  # the kernel holds its own copy
        threading.Thread(
            target=_forward_kernel_stderr, args=(read_fd, sys.stderr), daemon=True
        ).start()


def _forward_kernel_stderr(read_fd: int, out: TextIO) -> None:
    with open(read_fd, encoding="utf-8", errors="replace") as pipe:
        for line in pipe:
            if not any(noise in line for noise in KERNEL_NOISE):
                out.write(line)
                out.flush()


def repo_relative(path: Path, start: Path = REPO_ROOT) -> str:
    """`path` relative to `start` when it lies in this checkout, so no machine path is kept."""
    path = Path(path).resolve()
    if path.is_relative_to(REPO_ROOT):
        return os.path.relpath(path, start)
    return str(path)


def _scrub_paths(notebook: Path) -> None:
    """papermill records absolute input/output paths; keep them repo-relative."""
    import nbformat

    nb = nbformat.read(notebook, as_version=4)
    meta = nb.metadata.get("papermill", {})
    for key in ("input_path", "output_path"):
        if meta.get(key):
            meta[key] = repo_relative(Path(meta[key]))
    nbformat.write(nb, notebook)


TICK_S = 60.0  # how often a training call records its time so far


class _TrainClock:
    """Progress callback of one section's training call that also records, every TICK_S, the
    section's training time so far (marked in_progress), so a killed call loses at most that.
    The rest of the entry is read again at each tick: a notebook-only call may have stored
    newer run counts meanwhile."""

    def __init__(self, path: Path, sec: str, base_train_s: float, t0: float, update) -> None:
        self.path, self.sec, self.base_train_s = path, sec, base_train_s
        self.t0, self.update, self.last = t0, update, t0

    def progress(self, episodes: int) -> None:
        self.update(episodes)
        now = time.perf_counter()
        if now - self.last >= TICK_S:
            self.last = now
            current = read_timings(self.path).get(self.sec, {})
            train_s = self.base_train_s + now - self.t0
            entry = {**current, "train_s": train_s, "in_progress": True}
            entry["total_s"] = train_s + current.get("notebook_s", 0.0)
            _record_timings(self.path, self.sec, entry)


def _record_timings(path: Path, sec: str, entry: dict[str, Any]) -> dict[str, Any]:
    """Set one section's entry of timings.json, read again first: another call may have
    written other sections since this one started."""
    timings = read_timings(path)
    timings[sec] = entry
    _write_json(path, timings)
    return timings


def read_timings(path: Path) -> dict[str, Any]:
    """timings.json as a dict ({} if absent); a corrupt file is one clear error naming it."""
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable timings file ({err}); fix or remove it") from err
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(
            f"{path}: not a timings file (a JSON object per section); fix or remove it"
        )
    return data


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    tmp.replace(path)


def main(args: argparse.Namespace) -> int:
    profile = get_profile(args.profile)
    sections = sections_of(args.section)
    results_dir = Path(args.results_dir or default_results_dir(args.profile)).resolve()
    store = RunStore(results_dir / "runs")
    address = scheduler_address(args.scheduler)
    paper_sections = [s for s in sections if s in SECTIONS]
    planned = of_algos(profile_specs(profile, paper_sections, args.seeds), args.algos)
    for sec, study in STUDIES.items():
        if sec in sections:
            more = sensitivity.planned_specs(profile, store, args.seeds, study)
            planned = unique_specs([*planned, *more])
    if BEYOND in sections:
        more = of_algos(beyond.planned_specs(profile, args.seeds), args.algos)
        planned = unique_specs([*planned, *more])
    missing = [s for s in planned if not store.has(s)]
    counted = {s.key for s in missing}
    total = sum(int(s.algo_config.get("episodes", 1)) for s in missing)
    timings_path = results_dir / "timings.json"
    timings = read_timings(timings_path)  # checked before any training
    print(
        f"profile {profile.name}: {len(missing)} runs to train into {store.root} "
        f"({'dask ' + address if address else f'{args.workers} local worker(s)'})"
    )
    bar = TrainingProgress(total, warm_up=address is None, desc="training")
    machine = f"{platform.machine()} {os.cpu_count()} cpus, {platform.platform()}"
    try:
        for sec in sections:
            if sec in MODEL_SECTIONS:
                bar.set_postfix_str(f"§{sec} notebook")
                t1 = time.perf_counter()
                nb_params = {"results_dir": repo_relative(results_dir, NOTEBOOK_DIR)}
                execute_notebook(sec, results_dir, nb_params)
                notebook_s = time.perf_counter() - t1
                entry = {"notebook_s": notebook_s, "total_s": notebook_s, "machine": machine}
                timings = _record_timings(timings_path, sec, entry)
                continue
            bar.set_postfix_str(f"§{sec} training")
            # This call's time adds to what earlier calls (resumed, or one algorithm at a time)
            # recorded; written while it trains too, so a killed call keeps its time.
            base = read_timings(timings_path).get(sec, {})
            t0 = time.perf_counter()
            clock = _TrainClock(timings_path, sec, base.get("train_s", 0.0), t0, bar.update)
            bar.begin()
            if sec in STUDIES:

                def grow(stage_b):
                    # Stage (b) is known only once stage (a) is stored: extend the bar then.
                    new = [s for s in stage_b if s.key not in counted and not store.has(s)]
                    counted.update(s.key for s in new)
                    bar.grow(sum(int(s.algo_config.get("episodes", 1)) for s in new))

                _, trained = sensitivity.train_sensitivity(
                    profile,
                    store,
                    args.workers,
                    args.scheduler,
                    args.device,
                    clock.progress,
                    args.seeds,
                    on_selected=grow,
                    study=STUDIES[sec],
                )
                specs = sensitivity.planned_specs(profile, store, args.seeds, STUDIES[sec])
            elif sec == BEYOND:
                trained = beyond.train_beyond(
                    profile,
                    store,
                    args.workers,
                    args.scheduler,
                    args.device,
                    clock.progress,
                    args.seeds,
                    algos=args.algos,
                )
                specs = beyond.planned_specs(profile, args.seeds)
            else:
                specs = unique_specs(
                    s for c in section_cells(sec, profile, args.seeds) for s in c.specs
                )
                trained = run_specs(
                    of_algos(specs, args.algos),
                    store,
                    args.workers,
                    args.scheduler,
                    args.device,
                    progress=clock.progress,
                )
            t1 = time.perf_counter()
            # A call that trains nothing adds no training time.
            train_s = base.get("train_s", 0.0) + (t1 - t0 if trained or not base else 0.0)
            stored = [s for s in specs if store.has(s)]
            # Recorded before the notebook runs, so a notebook that fails keeps this training.
            notebook_s = base.get("notebook_s", 0.0)
            entry = {
                "train_s": train_s,
                "notebook_s": notebook_s,
                "total_s": train_s + notebook_s,
                "runs": len(specs),
                "runs_trained": base.get("runs_trained", 0) + len(trained),
                "runs_stored": len(stored),
                # Per-run training time from the run files: compute, whichever call
                # trained it.
                "run_wall_s": sum(store.wall_time_s(s) for s in stored),
                "episodes": profile.episodes,
                "max_steps": profile.max_steps,
                "workers": args.workers,
                "scheduler": address,
                "machine": machine,
            }
            timings = _record_timings(timings_path, sec, entry)
            bar.set_postfix_str(f"§{sec} notebook")
            t2 = time.perf_counter()
            execute_notebook(
                sec,
                results_dir,
                {
                    "profile": profile.name,
                    "results_dir": repo_relative(results_dir, NOTEBOOK_DIR),
                    "seeds": args.seeds,
                    "workers": args.workers,
                    **({"algos": list(args.algos)} if args.algos and sec in TRAINS_ALGOS else {}),
                },
            )
            notebook_s = time.perf_counter() - t2
            entry.update(notebook_s=notebook_s, total_s=train_s + notebook_s)
            timings = _record_timings(timings_path, sec, entry)
    finally:
        bar.close()
    report = write_report(results_dir, profile.name, timings=timings)
    _print_summary(results_dir, profile.name)
    print(f"report: {report}")
    if profile.name == "paper":
        _update_readme(results_dir)
    return 0


def _update_readme(results_dir: Path) -> None:
    """The README table shows the committed results/ only, never another folder's."""
    if results_dir != (REPO_ROOT / "results").resolve():
        print(f"README.md not updated: {repo_relative(results_dir)} is not results/")
        return
    readme = write_readme_results(REPO_ROOT / "README.md", results_dir)
    print(f"results table: {repo_relative(readme)}")


def _print_summary(results_dir: Path, profile: str) -> None:
    rows = summary_rows(results_dir, profile)
    header = ["section", "check", "paper", "ours", "verdict"]
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, *rows]:
        print("  ".join(str(v).ljust(w) for v, w in zip(r, widths, strict=True)))
