"""One record per stored run, for scripts: `show --format json` and `--format csv`."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from typing import Any

from mtsearch.runs import RunResult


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
