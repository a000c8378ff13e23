"""Paper §3.3 evaluation metrics (Eqs. 8-10) and bootstrap confidence intervals over seeds.

Every metric of `summarize` is the mean of one per-episode value (`episode_values`), so one
bootstrap serves all of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numba import njit

REQUIRED = ("targets_found", "reward", "length")
METRICS = (
    "succ",
    "avg_tgt",
    "avg_rew",
    "J_r",
    "J_star",
    "rate_tgt",
    "avg_time_discovery",
    "avg_time_steps",
    "avg_time_ms",
)
# SPEC §7's metrics, of the episodes that record them (moving targets or obstacles only, so a
# stored run of the paper's task keeps exactly its metrics): per-episode key -> metric.
BEYOND_METRICS = {"obstacle_contacts": "avg_contacts", "last_find_step": "avg_last_find"}
PROTOCOLS = {"paper": "checkpoints", "final": "final_episodes", "train": "curves"}
# Bootstrap replicates are drawn in chunks of about this many episode draws (~50 MB of
# int32 indices and float64 counts), so 10 000-episode training curves fit in memory.
_CHUNK_ELEMENTS = 1 << 22


def j_t(targets_found: Iterable[float] | np.ndarray) -> float:
    """Target discovery benefit: mean targets found per episode (Eq. 8)."""
    return float(np.mean(_nonempty("targets_found", targets_found)))


def j_r(rewards: Iterable[float] | np.ndarray) -> float:
    """Reward benefit: mean undiscounted episode reward over 100 (Eq. 9)."""
    arr = _nonempty("reward", rewards)
    return float(arr.sum() / (100.0 * arr.size))  # Eq. 9


def j_star(jt: float, jr: float, omega1: float = 0.75) -> float:
    """Total benefit ω₁·J_t + (1 − ω₁)·J_r (Eq. 10, whose second J_r SPEC §3 reads as J_t)."""
    _check_omega1(omega1)
    return float(omega1 * jt + (1.0 - omega1) * jr)  # Eq. 10


def episode_values(
    episodes: Mapping[str, Any], n_targets: int, omega1: float = 0.75
) -> dict[str, np.ndarray]:
    """Per-episode value whose nan-mean over episodes is each metric of `summarize`.

    avg_time_discovery is NaN for an episode that found nothing and avg_time_ms NaN when no
    wall_ms was recorded; both are left out of the mean.
    """
    arrays = _checked(episodes, n_targets, omega1)
    found = arrays["targets_found"]
    reward = arrays["reward"]
    e = len(found)
    success = (found == n_targets).astype(np.float64)
    discovery = arrays.get("discovery_step", np.full(e, np.nan))
    wall = arrays.get("wall_ms", np.full(e, np.nan))
    beyond = {metric: arrays[key] for key, metric in BEYOND_METRICS.items() if key in arrays}
    return {
        "succ": 100.0 * success,
        "avg_tgt": found,  # Eq. 8
        "avg_rew": reward,
        "J_r": reward / 100.0,  # Eq. 9
        "J_star": omega1 * found + (1.0 - omega1) * reward / 100.0,  # Eq. 10
        "rate_tgt": 100.0 * found / n_targets,
        "avg_time_discovery": discovery,
        "avg_time_steps": arrays["length"],
        "avg_time_ms": wall,
        **beyond,
    }


def summarize(
    episodes: Mapping[str, Any], n_targets: int, omega1: float = 0.75
) -> dict[str, float]:
    """SPEC §3 metrics over a set of episodes (keys: METRICS + "n_episodes")."""
    values = episode_values(episodes, n_targets, omega1)
    out = {name: _nanmean(v) for name, v in values.items()}
    out["n_episodes"] = len(values["avg_tgt"])
    return out


def bootstrap_ci(
    per_seed: Sequence[Any],
    statistic: Callable[[np.ndarray], float] = np.nanmean,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
    method: str = "stratified",
) -> tuple[float, float, float]:
    """(point, lo, hi): percentile bootstrap CI of `statistic` over runs (one stratum per seed).

    method "stratified": per_seed holds one array of episode values per seed; each replicate
    resamples episodes with replacement inside every seed and applies `statistic` to the pooled
    replicate, as the paper pools its runs' episodes. method "seeds": per_seed holds one value
    (or one array, reduced by `statistic`) per seed; each replicate resamples whole seeds and
    averages them. The point estimate is `statistic` of the pooled data (stratified) or the
    mean over seeds.
    """
    if method not in ("stratified", "seeds"):
        raise ValueError(
            f"bootstrap_ci.method = {method!r} is invalid: allowed 'stratified', 'seeds'"
        )
    _check_boot(n_boot, level)
    strata = [np.atleast_1d(np.asarray(s, dtype=np.float64)) for s in per_seed]
    if not strata or any(s.ndim != 1 or s.size == 0 for s in strata):
        raise ValueError("bootstrap_ci.per_seed: allowed a non-empty list of non-empty 1-D arrays")
    rng = np.random.default_rng(seed)
    if method == "seeds":
        values = np.array([_apply(statistic, s) for s in strata])
        idx = rng.integers(0, len(values), size=(n_boot, len(values)))
        return _nanmean(values), *_percentiles(_rows_nanmean(values[idx]), level)
    point = _apply(statistic, np.concatenate(strata))
    if statistic is np.nanmean or statistic is np.mean:
        replicates = _stratified_means([s[:, None] for s in strata], n_boot, rng)[:, 0]
    else:
        replicates = np.array(
            [
                _apply(
                    statistic, np.concatenate([s[rng.integers(0, s.size, s.size)] for s in strata])
                )
                for _ in range(n_boot)
            ]
        )
    return point, *_percentiles(replicates, level)


def _stratified_means(strata: Sequence[np.ndarray], n_boot: int, rng) -> np.ndarray:
    """[n_boot, M] nan-means of pooled replicates; strata are [n_k, M] episode values.

    A replicate draws n_k episodes with replacement from each stratum k (the same draw for all
    M columns); it is computed as counts @ values, in chunks that bound memory.
    """
    m = strata[0].shape[1]
    sums = np.zeros((n_boot, m))
    counts = np.zeros((n_boot, m))
    for s in strata:
        n = s.shape[0]
        keep = ~np.isnan(s)
        filled = np.where(keep, s, 0.0)
        chunk = max(1, _CHUNK_ELEMENTS // n)
        for b0 in range(0, n_boot, chunk):
            c = min(chunk, n_boot - b0)
            times = _draw_counts(rng.integers(0, n, size=(c, n), dtype=np.int32), n)
            sums[b0 : b0 + c] += times @ filled
            counts[b0 : b0 + c] += times @ keep
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1.0), np.nan)


@njit(cache=True)
def _draw_counts(idx, n):
    """counts[r, i] = how often episode i was drawn in replicate r."""
    c = idx.shape[0]
    counts = np.zeros((c, n))
    for r in range(c):
        for j in range(idx.shape[1]):
            counts[r, idx[r, j]] += 1.0
    return counts


def _percentiles(replicates: np.ndarray, level: float) -> tuple[float, float]:
    finite = replicates[np.isfinite(replicates)]
    if finite.size == 0:
        return math.nan, math.nan
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(finite, [tail, 100.0 - tail])
    return float(lo), float(hi)


def summarize_runs(
    results: Sequence[Any],
    protocol: str = "paper",
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Pool the runs' episodes of one protocol ("paper", "final", "train") into every metric.

    Each metric maps to {"mean": pooled value, "lo", "hi": stratified-bootstrap CI,
    "lo_seeds", "hi_seeds": percentile bootstrap over per-seed values, "per_seed": [...]}.
    The runs must share n_targets and omega1 (one config, several seeds).
    """
    if protocol not in PROTOCOLS:
        allowed = ", ".join(repr(p) for p in PROTOCOLS)
        raise ValueError(f"summarize_runs.protocol = {protocol!r} is invalid: allowed {allowed}")
    if len(results) == 0:
        raise ValueError("summarize_runs.results: allowed a non-empty list of runs")
    envs = {(r.spec.env.n_targets, r.spec.env.omega1) for r in results}
    if len(envs) != 1:
        raise ValueError(
            f"summarize_runs.results: runs disagree on (n_targets, omega1) {sorted(envs)}; "
            "allowed runs of one config"
        )
    ((n_targets, omega1),) = envs
    per_run = [episode_values(getattr(r, PROTOCOLS[protocol]), n_targets, omega1) for r in results]
    _check_boot(n_boot, level)
    # SPEC §7's metrics where every run records them, so the paper's task's summaries keep
    # exactly their keys.
    names = METRICS + tuple(m for m in BEYOND_METRICS.values() if all(m in v for v in per_run))
    strata = [np.column_stack([v[name] for name in names]) for v in per_run]
    replicates = _stratified_means(strata, n_boot, np.random.default_rng(seed))
    pooled = np.concatenate(strata)
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(names):
        per_seed = [_nanmean(s[:, j]) for s in strata]
        lo, hi = _percentiles(replicates[:, j], level)
        _, lo_s, hi_s = bootstrap_ci(
            per_seed, n_boot=n_boot, level=level, seed=seed, method="seeds"
        )
        out[name] = {
            "mean": _nanmean(pooled[:, j]),
            "lo": lo,
            "hi": hi,
            "lo_seeds": lo_s,
            "hi_seeds": hi_s,
            "per_seed": per_seed,
        }
    n = sum(len(v["avg_tgt"]) for v in per_run)
    out["n_episodes"] = {
        "mean": float(n),
        "lo": float(n),
        "hi": float(n),
        "lo_seeds": float(n),
        "hi_seeds": float(n),
        "per_seed": [float(len(v["avg_tgt"])) for v in per_run],
    }
    return out


def _checked(episodes: Mapping[str, Any], n_targets: int, omega1: float) -> dict[str, np.ndarray]:
    """Validated float arrays: the REQUIRED ones, plus discovery_step / wall_ms if given."""
    if isinstance(n_targets, bool) or not isinstance(n_targets, int | np.integer) or n_targets < 1:
        raise ValueError(f"summarize.n_targets = {n_targets!r} is invalid: allowed an integer >= 1")
    _check_omega1(omega1)
    if not isinstance(episodes, Mapping):
        raise ValueError(
            f"summarize.episodes: expected a mapping of arrays, got {type(episodes).__name__}"
        )
    missing = [k for k in REQUIRED if k not in episodes]
    if missing:
        raise ValueError(
            f"summarize.episodes: missing {', '.join(missing)}; required {', '.join(REQUIRED)}"
        )
    arrays = {k: _vector(k, episodes[k]) for k in REQUIRED}
    e = len(arrays["targets_found"])
    if e == 0:
        raise ValueError("summarize.episodes: allowed at least one episode, got 0")
    for k in REQUIRED[1:]:
        if len(arrays[k]) != e:
            raise ValueError(
                f"summarize.episodes[{k!r}] has {len(arrays[k])} episodes, targets_found has {e}"
            )
    found = arrays["targets_found"]
    if np.any(found < 0) or np.any(found > n_targets) or np.any(found != np.round(found)):
        raise ValueError(
            f"summarize.episodes['targets_found']: allowed integers in [0, {n_targets}]"
        )
    if np.any(arrays["length"] < 0):
        raise ValueError("summarize.episodes['length']: allowed integers >= 0")
    if episodes.get("wall_ms") is not None:
        wall = _vector("wall_ms", episodes["wall_ms"])
        if len(wall) != e or np.any(wall < 0):
            raise ValueError(f"summarize.episodes['wall_ms']: allowed {e} values >= 0")
        arrays["wall_ms"] = wall
    if episodes.get("discovery_step") is not None:
        arrays["discovery_step"] = _discovery(episodes["discovery_step"], found, n_targets)
    for key in BEYOND_METRICS:
        if episodes.get(key) is None:
            continue
        values = np.asarray(episodes[key], dtype=np.float64)
        # NaN exactly where nothing was found, for the last find; never for the contacts.
        unset = (found == 0) if key == "last_find_step" else np.zeros(e, dtype=bool)
        if values.shape != (e,) or np.any(np.isnan(values) != unset) or np.any(values < 0):
            nan = ", NaN where targets_found is 0" if key == "last_find_step" else ""
            raise ValueError(f"summarize.episodes[{key!r}]: allowed {e} values >= 0{nan}")
        arrays[key] = values
    if episodes.get("success") is not None:
        success = np.asarray(episodes["success"])
        if success.shape != (e,) or np.any(success.astype(bool) != (found == n_targets)):
            raise ValueError("summarize.episodes['success']: must equal targets_found == n_targets")
    return arrays


def _discovery(values: Any, found: np.ndarray, n_targets: int) -> np.ndarray:
    """Discovery steps as [E] per-episode means (NaN where nothing was found) or [E, N_T]
    steps per target (-1 where unfound); returned in the 2-D form's per-episode mean."""
    e = len(found)
    steps = np.asarray(values, dtype=np.float64)
    name = "summarize.episodes['discovery_step']"
    if steps.shape == (e,):
        if np.any(np.isnan(steps) != (found == 0)) or np.any(steps[~np.isnan(steps)] < 0):
            raise ValueError(
                f"{name}: allowed a mean step >= 0 per episode, NaN where targets_found is 0"
            )
        return steps
    if steps.shape != (e, n_targets):
        raise ValueError(
            f"{name} has shape {steps.shape}: allowed ({e},) per-episode means or "
            f"({e}, {n_targets}) steps per target with -1 where unfound"
        )
    if np.any((steps < 0) & (steps != -1)) or np.any(np.isnan(steps)):
        raise ValueError(f"{name}: allowed steps >= 0 or -1")
    hit = steps >= 0
    if np.any(hit.sum(axis=1) != found):
        raise ValueError(
            f"{name}: the found entries (>= 0) of each episode must number targets_found"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(hit, steps, 0.0).sum(axis=1) / hit.sum(axis=1)


def _vector(name: str, values: Any) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(
            f"summarize.episodes[{name!r}]: allowed a 1-D array, got shape {arr.shape}"
        )
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"summarize.episodes[{name!r}]: allowed finite numbers")
    return arr


def _nonempty(name: str, values: Any) -> np.ndarray:
    arr = _vector(name, values)
    if arr.size == 0:
        raise ValueError(f"{name}: allowed at least one episode, got 0")
    return arr


def _check_boot(n_boot: int, level: float) -> None:
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or n_boot < 1:
        raise ValueError(f"bootstrap n_boot = {n_boot!r} is invalid: allowed an integer >= 1")
    if isinstance(level, bool) or not isinstance(level, int | float) or not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap level = {level!r} is invalid: allowed a number in (0, 1)")


def _check_omega1(omega1: float) -> None:
    if isinstance(omega1, bool) or not isinstance(omega1, int | float) or not 0 <= omega1 <= 1:
        raise ValueError(f"omega1 = {omega1!r} is invalid: allowed a number in [0, 1]")


def _nanmean(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=np.float64)
    finite = values[~np.isnan(values)]
    return float(finite.mean()) if finite.size else math.nan


def _rows_nanmean(rows: np.ndarray) -> np.ndarray:
    keep = ~np.isnan(rows)
    count = keep.sum(axis=1)
    total = np.where(keep, rows, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _apply(statistic: Callable[[np.ndarray], float], values: np.ndarray) -> float:
    if statistic is np.nanmean:
        return _nanmean(values)
    return float(statistic(values))
