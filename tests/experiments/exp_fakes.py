"""Fake RunResults with the shapes the trainers produce, for pipeline tests without training."""

from __future__ import annotations

import numpy as np

from mtsearch.metrics import summarize
from mtsearch.runs import RunResult


def fake_episodes(n: int, n_targets: int, rate: float, rng) -> dict[str, np.ndarray]:
    found = rng.binomial(n_targets, rate, size=n).astype(np.int64)
    steps = np.full((n, n_targets), -1.0)
    for e, f in enumerate(found):
        steps[e, :f] = np.sort(rng.integers(1, 50, size=f))
    length = np.where(found == n_targets, steps.max(axis=1), 60).astype(np.int64)
    return {
        "targets_found": found,
        "reward": 10.0 * found - length,
        "length": length,
        "discovery_step": steps,
        "wall_ms": np.full(n, 2.0),
    }


def fake_result(spec, rate: float | None = None) -> RunResult:
    """A run whose episodes find each target with probability `rate` (default from omega2)."""
    env = spec.env
    rng = np.random.default_rng(1000 + spec.seed)
    if rate is None:
        rate = float(spec.algo_config.get("omega2", 0.5)) * 0.9
    episodes = int(spec.algo_config.get("episodes", 50))
    t = 12
    rate = rate * (1.0 + 0.05 * spec.seed)
    positions = np.cumsum(rng.normal(0, 1, size=(t + 1, env.n_agents, 2)), axis=0) + 50.0
    groups = {
        "curves": fake_episodes(episodes, env.n_targets, min(rate, 1.0), rng),
        "checkpoints": fake_episodes(51, env.n_targets, min(rate, 1.0), rng),
        "final_episodes": fake_episodes(20, env.n_targets, min(rate, 1.0), rng),
    }
    metrics = {
        p: summarize(groups[g], env.n_targets, env.omega1)
        for p, g in (("paper", "checkpoints"), ("final", "final_episodes"), ("train", "curves"))
    }
    return RunResult(
        spec=spec,
        metrics=metrics,
        **groups,
        trajectory={
            "positions": positions,
            "heading": np.zeros((t + 1, env.n_agents)),
            "actions": np.zeros((t, env.n_agents), dtype=np.int64),
            "reward": rng.normal(-3, 1, size=t),
            "targets": rng.uniform(0, 100, size=(env.n_targets, 2)),
            "found_step": np.where(np.arange(env.n_targets) % 2 == 0, 5, -1),
        },
        wall_time_s=0.01,
        episodes_per_s=episodes / 0.01,
        code_version={"commit": "fake", "dirty": False},
    )


def fake_trainer(specs, device="cpu", progress=None):
    """Trainer contract of the registry: one result per spec, progress in run-episodes."""
    episodes = int(specs[0].algo_config.get("episodes", 50))
    for _ in range(episodes):
        if progress is not None:
            progress(len(specs))
    for s in specs:
        yield fake_result(s)


def failing_trainer(specs, device="cpu", progress=None):
    if any(s.seed == 1 for s in specs):
        raise RuntimeError("boom")
    yield from fake_trainer(specs, device, progress)
