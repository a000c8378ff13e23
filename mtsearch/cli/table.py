"""The metrics table of stored runs that `train` and `show` print: one block per algorithm,
one entry per config (mean over its seeds), fitted to the terminal's width, then a legend."""

from __future__ import annotations

import math
import shutil
import sys
import textwrap
from collections.abc import Sequence
from typing import Any

from mtsearch.cli.flags import show_value
from mtsearch.runs import RunResult, RunSpec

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
PIPE_WIDTH = 100  # table width when stdout is no terminal
MIN_WIDTH = 40  # narrower terminals get lines of this width
NO_LABEL = "-"  # the config label of an algorithm's only config
GAP = "  "


def terminal_width() -> int:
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
    parts += [f"{k}={show_value(fields[k])}" for k in varying if k in fields and k not in skip]
    return " ".join(parts) or NO_LABEL


def _fields(spec: RunSpec) -> dict[str, Any]:
    return {**spec.env.to_dict(), **spec.algo_config}


def _differs(flat: Sequence[dict[str, Any]], key: str) -> bool:
    return len({show_value(f.get(key)) for f in flat}) > 1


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
