"""python -m mtsearch.bench: run every benchmark module present, print one table, write JSON.

With --device other than cpu, only the modules whose run() takes a device run (the env's
kernels are CPU code), and each writes <name>-<device type>.json beside the CPU figures.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import json
import sys
from pathlib import Path

from mtsearch.bench import BENCH_MODULES
from mtsearch.cli.checks import device

# The commit before the environment state became records (mtsearch/env/types.py).
BASELINE = "fac2b09"


def _format(value) -> str:
    if isinstance(value, float):
        return f"{value:,.4g}" if abs(value) < 1e4 else f"{value:,.0f}"
    return str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtsearch.bench", description=__doc__)
    parser.add_argument("--out", default="results/bench", help="folder for <name>.json")
    parser.add_argument("--only", nargs="*", choices=BENCH_MODULES, help="run only these")
    parser.add_argument(
        "--baseline",
        default=BASELINE,
        metavar="COMMIT",
        help="modules that can (env) also time this commit's code side by side; '' skips "
        f"(default {BASELINE})",
    )
    parser.add_argument(
        "--device",
        type=device,
        default="cpu",
        help="torch device for the modules that train (cpu, cuda, cuda:N; default cpu)",
    )
    args = parser.parse_args(argv)
    on_cpu = args.device == "cpu"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table: list[tuple[str, str, str, str]] = []
    for name in args.only or BENCH_MODULES:
        module_name = f"mtsearch.bench.{name}"
        if importlib.util.find_spec(module_name) is None:
            continue
        run = importlib.import_module(module_name).run
        params = inspect.signature(run).parameters
        kwargs = {}
        if "baseline" in params:
            kwargs["baseline"] = args.baseline or None
        if "device" in params:
            kwargs["device"] = args.device
        elif not on_cpu:
            print(f"skipped {name}: it runs on the CPU only", file=sys.stderr)
            continue
        result = run(**kwargs)
        stem = name if on_cpu else f"{name}-{args.device.partition(':')[0]}"
        path = out / f"{stem}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
        tmp.replace(path)
        for label, value, unit in result.get("rows", []):
            table.append((name, str(label), _format(value), str(unit)))
        print(f"wrote {path}", file=sys.stderr)
    header = ("bench", "metric", "value", "unit")
    widths = [max(len(r[k]) for r in (header, *table)) for k in range(4)]
    for row in (header, tuple("-" * w for w in widths), *table):
        cells = [
            c.rjust(w) if k == 2 else c.ljust(w)
            for k, (c, w) in enumerate(zip(row, widths, strict=False))
        ]
        print("  ".join(cells).rstrip())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
