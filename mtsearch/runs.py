"""A run = (algorithm, env config, algorithm config, seed), and the store of finished runs.

A stored run is two files in the store folder: `<name>.npz` (arrays: curves, checkpoint
episodes, final episodes, one trajectory, final weights) and `<name>.json` (spec, code
version, metrics, timings, sha256 of the npz). The npz is written first and the json last, so
a json marks a complete run; both are written atomically (temp file + fsync + os.replace).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
import types
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtsearch.algos.configs import config_class
from mtsearch.config import EnvConfig
from mtsearch.locks import LockSet, LockTaken
from mtsearch.readings import without_defaults
from mtsearch.validation import check_int
from mtsearch.version import code_version

RUN_FORMAT = 1
SCHEMA = "mtsearch.run"
KEY_HEX = 16
# npz key prefix of each array group of a RunResult; weights keep their own dotted names.
ARRAY_GROUPS = ("curves", "checkpoints", "final_episodes", "trajectory", "weights")


# What differs between two trainings of one spec on one code version: times, not results.
TIMING_FIELDS = ("wall_time_s", "episodes_per_s")  # of the header
TIMING_METRIC = "avg_time_ms"  # of every protocol's metrics
TIMING_ARRAY = "wall_ms"  # of every array group


class RunStoreError(ValueError):
    """A store file that is corrupt, foreign or does not match its run."""


class RunTaken(RunStoreError):
    """Another process holds the lock of a run: it is training it."""


class WriteError(RunStoreError):
    """A file of the store (a run, a task's partial state or training log) could not be
    written, e.g. on a full disk; the message names it."""


def cannot_write(path: str | os.PathLike[str], err: OSError, kept: str) -> WriteError:
    """The one-line error of a failed write: the path, the system's reason, what is kept."""
    return WriteError(f"{path}: cannot write ({err.strerror or err}); {kept}")


@dataclass(frozen=True, eq=False)
class RunSpec:
    """One run. `algo_config` is normalised through the algorithm's config class
    (`mtsearch.algos.configs`, which imports no trainer: defaults filled, validated), and
    integer values of float fields become floats, so equal runs hash equal."""

    algo: str
    env: EnvConfig
    algo_config: dict[str, Any] = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.algo, str) or not self.algo:
            raise ValueError(f"RunSpec.algo = {self.algo!r} is invalid: allowed an algorithm name")
        if not isinstance(self.env, EnvConfig):
            raise ValueError(
                f"RunSpec.env = {type(self.env).__name__} is invalid: allowed an EnvConfig"
            )
        if isinstance(self.seed, np.integer):
            object.__setattr__(self, "seed", int(self.seed))
        check_int("RunSpec", "seed", self.seed, 0, 2**63 - 1)
        if not isinstance(self.algo_config, Mapping):
            raise ValueError(
                f"RunSpec.algo_config = {self.algo_config!r} is invalid: allowed a mapping"
            )
        env = EnvConfig.from_dict(_floats_of(EnvConfig, self.env.to_dict()))
        cls = config_class(self.algo)
        algo_config = _floats_of(cls, cls.from_dict(dict(self.algo_config)).to_dict())
        object.__setattr__(self, "env", env)
        object.__setattr__(self, "algo_config", algo_config)

    def canonical(self) -> str:
        """The JSON text the key hashes: sorted keys, no whitespace, run format included."""
        body = {"format": RUN_FORMAT, **self.to_dict()}
        return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)

    @property
    def key(self) -> str:
        return hashlib.sha256(self.canonical().encode()).hexdigest()[:KEY_HEX]

    @property
    def name(self) -> str:
        return f"{self.algo}-{self.key}"

    def to_dict(self) -> dict[str, Any]:
        stored_before = getattr(config_class(self.algo), "STORED_BEFORE", {})
        return {
            "algo": self.algo,
            "env": self.env.to_dict(),
            "algo_config": _jsonable(without_defaults(self.algo_config, stored_before)),
            "seed": self.seed,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        if not isinstance(data, Mapping) or set(data) != {"algo", "env", "algo_config", "seed"}:
            keys = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(
                f"RunSpec.from_dict: got {keys}; allowed exactly algo, env, algo_config, seed"
            )
        stored_before = getattr(config_class(data["algo"]), "STORED_BEFORE", {})
        return cls(
            algo=data["algo"],
            env=EnvConfig.from_dict(dict(data["env"])),
            algo_config={**stored_before, **dict(data["algo_config"])},
            seed=data["seed"],
        )

    def replace(self, **changes: Any) -> RunSpec:
        return dataclasses.replace(self, **changes)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunSpec) and self.canonical() == other.canonical()

    def __hash__(self) -> int:
        return hash(self.canonical())


@dataclass
class RunResult:
    """Everything a finished run keeps. metrics: protocol ("paper", "final", "train") ->
    `metrics.summarize` output; the array groups map names to numpy arrays."""

    spec: RunSpec
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    checkpoints: dict[str, np.ndarray] = field(default_factory=dict)
    final_episodes: dict[str, np.ndarray] = field(default_factory=dict)
    trajectory: dict[str, np.ndarray] = field(default_factory=dict)
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    wall_time_s: float = 0.0
    episodes_per_s: float = 0.0
    code_version: dict[str, Any] = field(default_factory=code_version)


def typed_episodes(episodes: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Episode arrays in their stored dtypes: counts int64, success bool, the rest float64."""
    out = {}
    for key, values in episodes.items():
        if key in ("targets_found", "length", "episode"):
            out[key] = np.asarray(values).astype(np.int64)
        elif key == "success":
            out[key] = np.asarray(values).astype(bool)
        else:
            out[key] = np.asarray(values).astype(np.float64)
    return out


def build_result(
    spec: RunSpec,
    *,
    curves: Mapping[str, np.ndarray],
    checkpoints: Mapping[str, np.ndarray],
    final_episodes: Mapping[str, np.ndarray],
    trajectory: Mapping[str, np.ndarray],
    weights: Mapping[str, np.ndarray],
    wall_time_s: float,
    episodes: int,
    n_targets: int | None = None,
) -> RunResult:
    """A RunResult whose paper / final / train metrics come from its own episode arrays."""
    from mtsearch.metrics import summarize

    n = spec.env.n_targets if n_targets is None else n_targets
    curves, checkpoints = typed_episodes(curves), typed_episodes(checkpoints)
    final_episodes = typed_episodes(final_episodes)
    omega1 = spec.env.omega1
    return RunResult(
        spec=spec,
        metrics={
            "paper": summarize(checkpoints, n, omega1),
            "final": summarize(final_episodes, n, omega1),
            "train": summarize(curves, n, omega1),
        },
        curves=curves,
        checkpoints=checkpoints,
        final_episodes=final_episodes,
        trajectory=dict(trajectory),
        weights=dict(weights),
        wall_time_s=wall_time_s,
        episodes_per_s=episodes / wall_time_s if wall_time_s > 0 else 0.0,
    )


class RunStore:
    """Folder of finished runs, one json + npz pair per run, named by `RunSpec.name`."""

    def __init__(self, root: str | os.PathLike[str] = "results/runs") -> None:
        self.root = Path(root)

    def json_path(self, spec: RunSpec) -> Path:
        return self.root / f"{spec.name}.json"

    def npz_path(self, spec: RunSpec) -> Path:
        return self.root / f"{spec.name}.npz"

    def has(self, spec: RunSpec) -> bool:
        """True when the run is stored and intact; raises RunStoreError when its file is not.

        An npz without its json is a run killed while saving: not stored, `save` replaces it.
        """
        path = self.json_path(spec)
        if not path.exists():
            return False
        self._read_header(path, expect=spec)
        return True

    def wall_time_s(self, spec: RunSpec) -> float:
        """Training wall time of a stored run, read from its header alone."""
        header = self._read_header(self.json_path(spec), expect=spec)
        return float(_from_json(header.get("wall_time_s")))

    def load(self, spec: RunSpec) -> RunResult:
        path = self.json_path(spec)
        if not path.exists():
            raise RunStoreError(f"{path}: run {spec.name} is not stored")
        return self._load(path, expect=spec)

    def load_path(self, path: str | os.PathLike[str]) -> RunResult:
        """Load a run by its json or npz file (or the path without suffix)."""
        p = Path(path)
        if p.suffix in (".json", ".npz"):
            p = p.with_suffix("")
        p = p.with_name(p.name + ".json")
        if not p.exists():
            raise RunStoreError(f"{p}: no such run file")
        return self._load(p, expect=None)

    def iter_results(
        self, algo: str | None = None, where: Callable[[RunSpec], bool] | None = None
    ) -> Iterator[RunResult]:
        """Stored runs sorted by file name, optionally of one algorithm / matching `where`."""
        for path in self.paths():
            header = self._read_header(path, expect=None)
            spec = header["_spec"]
            if (algo is None or spec.algo == algo) and (where is None or where(spec)):
                yield self._load(path, expect=spec, header=header)

    def paths(self) -> list[Path]:
        """The json files of the stored runs."""
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.glob("*.json") if not p.name.startswith("."))

    def lock_path(self, spec: RunSpec) -> Path:
        """The file a process holds while it trains the run; hidden, and gone once let go."""
        return self.root / f".{spec.name}.lock"

    def claim(self, specs: Iterable[RunSpec]) -> LockSet:
        """Lock these runs for this process while it trains and stores them (release the
        returned LockSet, or use it as a with block); raises RunTaken naming the process
        that holds one of them. A holder that died holds nothing (mtsearch.locks)."""
        try:
            return LockSet(self.lock_path(spec) for spec in specs)
        except LockTaken as taken:
            name = taken.path.name[1 : -len(".lock")]
            raise RunTaken(f"run {name} is being trained by {taken.holder}") from None

    def save(self, result: RunResult, overwrite: bool = False) -> Path:
        """Store a run; returns its json path.

        A run already stored is left alone when equal but for its timings (two trainings of
        one spec); anything else under its name (a different result, a corrupt or foreign
        file) raises RunStoreError unless overwrite.
        """
        spec = result.spec
        if not isinstance(spec, RunSpec):
            raise ValueError(f"RunResult.spec = {spec!r} is invalid: allowed a RunSpec")
        arrays = _flatten_arrays(result)
        npz_bytes = _npz_bytes(arrays)
        digest = hashlib.sha256(npz_bytes).hexdigest()
        header = self._header(result, digest)
        text = json.dumps(header, indent=1, sort_keys=True) + "\n"
        path = self.json_path(spec)
        if path.exists() and not overwrite:
            try:
                stored = self._read_header(path, expect=spec)
                same = path.read_text() == text or (
                    _untimed_header(stored) == _untimed_header(header)
                    and _same_untimed_arrays(self._arrays(path.with_suffix(".npz")), arrays)
                )
            except (OSError, RunStoreError) as err:
                raise RunStoreError(
                    f"{path}: a corrupt or foreign file is in the way of run {spec.name} "
                    f"({err}); remove it (its .json and .npz) to store this run"
                ) from err
            if same:
                return path
            raise RunStoreError(
                f"{path}: run {spec.name} is already stored with other results (not only "
                "other timings); remove its .json and .npz to store this one instead"
            )
        self.root.mkdir(parents=True, exist_ok=True)
        _atomic_write(self.npz_path(spec), npz_bytes)
        _atomic_write(path, text.encode())
        return path

    def _header(self, result: RunResult, digest: str) -> dict[str, Any]:
        spec = result.spec
        return {
            "schema": SCHEMA,
            "format": RUN_FORMAT,
            "name": spec.name,
            "key": spec.key,
            "spec": spec.to_dict(),
            "code_version": _jsonable(result.code_version),
            "metrics": _jsonable(result.metrics),
            "wall_time_s": _jsonable(float(result.wall_time_s)),
            "episodes_per_s": _jsonable(float(result.episodes_per_s)),
            "npz": {"file": f"{spec.name}.npz", "sha256": digest},
        }

    def _read_header(self, path: Path, expect: RunSpec | None) -> dict[str, Any]:
        try:
            header = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise RunStoreError(f"{path}: not a readable JSON run file ({err})") from err
        if not isinstance(header, dict) or header.get("schema") != SCHEMA:
            got = header.get("schema") if isinstance(header, dict) else type(header).__name__
            raise RunStoreError(f"{path}: foreign file (schema {got!r}, expected {SCHEMA!r})")
        if header.get("format") != RUN_FORMAT:
            raise RunStoreError(
                f"{path}: run format {header.get('format')!r}; this code reads format {RUN_FORMAT}"
            )
        for k in ("name", "key", "spec", "metrics", "npz"):
            if k not in header:
                raise RunStoreError(f"{path}: run file lacks {k!r}")
        try:
            spec = RunSpec.from_dict(header["spec"])
        except (ValueError, TypeError) as err:
            raise RunStoreError(f"{path}: invalid run spec ({err})") from err
        if path.stem != header["name"] or header["name"] != spec.name:
            raise RunStoreError(
                f"{path}: key mismatch: file name {path.stem!r}, recorded name "
                f"{header['name']!r}, its spec hashes to {spec.name!r} (edited file, or the "
                "algorithm's config defaults changed since it was written)"
            )
        if expect is not None and spec != expect:
            raise RunStoreError(f"{path}: holds a different run than {expect.name}")
        npz = path.with_suffix(".npz")
        if not npz.exists():
            raise RunStoreError(f"{path}: its array file {npz.name} is missing")
        digest = hashlib.sha256(npz.read_bytes()).hexdigest()
        if digest != header["npz"].get("sha256"):
            raise RunStoreError(
                f"{npz}: sha256 {digest[:12]}... does not match the {header['npz'].get('sha256')!r}"
                f" recorded in {path.name} (truncated or replaced file)"
            )
        header["_spec"] = spec
        return header

    def _load(
        self, path: Path, expect: RunSpec | None, header: dict[str, Any] | None = None
    ) -> RunResult:
        if header is None:
            header = self._read_header(path, expect=expect)
        npz = path.with_suffix(".npz")
        arrays = self._arrays(npz)
        groups: dict[str, dict[str, np.ndarray]] = {g: {} for g in ARRAY_GROUPS}
        for k, v in arrays.items():
            group, _, name = k.partition("/")
            if group not in groups or not name:
                raise RunStoreError(f"{npz}: unexpected array {k!r}")
            groups[group][name] = v
        return RunResult(
            spec=header["_spec"],
            metrics=_from_json(header["metrics"]),
            wall_time_s=_from_json(header.get("wall_time_s")),
            episodes_per_s=_from_json(header.get("episodes_per_s")),
            code_version=header.get("code_version", {}),
            **groups,
        )

    @staticmethod
    def _arrays(npz: Path) -> dict[str, np.ndarray]:
        try:
            with np.load(npz, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError) as err:
            raise RunStoreError(f"{npz}: unreadable array file ({err})") from err


def _untimed_header(header: Mapping[str, Any]) -> dict[str, Any]:
    """A run file's header without its timings and its npz digest (which covers them)."""
    out = {k: v for k, v in header.items() if k not in (*TIMING_FIELDS, "npz", "_spec")}
    out["metrics"] = {
        protocol: {k: v for k, v in values.items() if k != TIMING_METRIC}
        for protocol, values in header["metrics"].items()
    }
    return out


def _same_untimed_arrays(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> bool:
    """Same names, dtypes and values (NaN equal to NaN), the wall_ms arrays aside."""
    keys = {k for k in a if k.partition("/")[2] != TIMING_ARRAY}
    if keys != {k for k in b if k.partition("/")[2] != TIMING_ARRAY}:
        return False
    return all(
        a[k].dtype == b[k].dtype
        and a[k].shape == b[k].shape
        and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc")
        for k in keys
    )


def _flatten_arrays(result: RunResult) -> dict[str, np.ndarray]:
    out = {}
    for group in ARRAY_GROUPS:
        for name, value in getattr(result, group).items():
            arr = np.asarray(value)
            if not isinstance(name, str) or not name:
                raise ValueError(f"RunResult.{group}: key {name!r} is invalid: allowed a name")
            if arr.dtype.kind not in "biufc":
                raise ValueError(
                    f"RunResult.{group}[{name!r}] has dtype {arr.dtype}: allowed numeric or bool"
                )
            out[f"{group}/{name}"] = arr
    return out


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _atomic_write(path: Path, data: bytes) -> None:
    """Replace `path` with `data` whole or not at all; a failed write (a full disk) is one
    WriteError naming it, with the file there before left as it was."""
    try:
        _replace(path, data)
    except OSError as err:
        raise cannot_write(path, err, "the file there before, if any, is unchanged") from None
    _fsync_dir(path.parent)


def _replace(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            # mkstemp creates 0600; a stored run gets the permissions of any file the user writes.
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(f.fileno(), 0o666 & ~umask)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays to Python; NaN/inf to None (strict JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _from_json(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _from_json(v) for k, v in value.items()}
    if value is None:
        return math.nan
    return value


def _floats_of(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """`data` with ints in float-typed fields of dataclass `cls` made floats (1 and 1.0 agree)."""
    hints = typing.get_type_hints(cls)
    return {k: _as_float_type(hints.get(k, Any), v) for k, v in data.items()}


def _as_float_type(tp: Any, value: Any) -> Any:
    if tp is float:
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None or any(a in (int, str, bool) for a in args):
            return value
        arms = [a for a in args if a is not type(None)]
        return _as_float_type(arms[0], value) if len(arms) == 1 else value
    if origin is tuple and isinstance(value, list | tuple):
        if len(args) == 2 and args[1] is Ellipsis:
            return [_as_float_type(args[0], v) for v in value]
        if len(args) == len(value):
            return [_as_float_type(a, v) for a, v in zip(args, value, strict=True)]
    return value
