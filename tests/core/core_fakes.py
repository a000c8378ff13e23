"""A tiny fake algorithm for store and CLI tests that must not depend on a real trainer."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from mtsearch import metrics
from mtsearch.runs import RunResult, RunSpec
from mtsearch.validation import check_choice, check_int, check_real, reject_unknown


@dataclass(frozen=True)
class FakeConfig:
    episodes: int = 10
    omega2: float = 0.95
    selection: str = "preference"
    layers: tuple[int, ...] = (64,)

    def __post_init__(self) -> None:
        check_int("FakeConfig", "episodes", self.episodes, 1)
        check_real("FakeConfig", "omega2", self.omega2, 0.0, 1.0)
        check_choice("FakeConfig", "selection", self.selection, ("preference", "sample"))
        if isinstance(self.layers, list):
            object.__setattr__(self, "layers", tuple(self.layers))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FakeConfig:
        reject_unknown("FakeConfig", data, (f.name for f in dataclasses.fields(cls)))
        return cls(**data)


class FakeAlgorithm:
    """Deterministic 'training': episode e of seed s finds (s + e) % (N_T + 1) targets."""

    config_cls = FakeConfig

    def __init__(self, name: str = "fake") -> None:
        self.name = name
        self.trained: list[list[str]] = []

    def population_key(self, spec: RunSpec) -> tuple:
        return (spec.env.n_agents, spec.env.n_targets)

    def train(self, specs, device="cpu", progress=None):
        self.trained.append([s.name for s in specs])
        for spec in specs:
            n = spec.algo_config["episodes"]
            episodes = fake_episodes(spec.seed, n, spec.env.n_targets)
            if progress is not None:
                progress(n)
            checkpoints = dict(episodes, episode=np.arange(n))
            yield RunResult(
                spec=spec,
                metrics={
                    p: metrics.summarize(episodes, spec.env.n_targets, spec.env.omega1)
                    for p in ("paper", "final", "train")
                },
                curves={k: v for k, v in episodes.items() if k != "wall_ms"},
                checkpoints=checkpoints,
                final_episodes=episodes,
                trajectory={"agent_pos": np.zeros((3, spec.env.n_agents, 2))},
                weights={"fc.weight": np.full((2, 2), float(spec.seed))},
                wall_time_s=0.5,
                episodes_per_s=2.0 * n,
            )


def fake_episodes(seed: int, n: int, n_targets: int) -> dict[str, np.ndarray]:
    found = (seed + np.arange(n)) % (n_targets + 1)
    steps = np.full((n, n_targets), -1)
    for e, k in enumerate(found):
        steps[e, :k] = 10 * (np.arange(k) + 1)
    return {
        "targets_found": found,
        "reward": 10.0 * found - 50.0,
        "length": np.where(found == n_targets, 100, 400),
        "discovery_step": steps,
        "wall_ms": np.full(n, 3.0),
    }


def install(monkeypatch, algorithms: dict[str, Any] | None = None) -> dict[str, Any]:
    """Make `mtsearch.runs` (and the CLI's train command) see only the fake algorithms."""
    import mtsearch.runs

    algos = algorithms or {"fake": FakeAlgorithm("fake")}

    def lookup(name):
        if name not in algos:
            raise ValueError(f"algo = {name!r} is invalid: allowed one of {', '.join(algos)}")
        return algos[name]

    monkeypatch.setattr(mtsearch.runs, "config_class", lambda n: lookup(n).config_cls)
    try:
        import mtsearch.cli.train as train
    except ImportError:
        return algos
    monkeypatch.setattr(train, "get_algorithm", lookup)
    monkeypatch.setattr(train, "config_class", lambda n: lookup(n).config_cls)
    monkeypatch.setattr(train, "algorithm_names", lambda: tuple(algos))
    return algos


def run_main(argv, capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of `mtsearch.cli.main(argv)`."""
    import mtsearch.cli

    try:
        code = mtsearch.cli.main(argv)
    except SystemExit as stop:
        code = stop.code
    out, err = capsys.readouterr()
    return code, out, err
