"""Every baseline runs end to end on the search env on a tiny budget, through the protocols,
and populations change nothing about a run."""

from __future__ import annotations

import numpy as np
import pytest

from mtsearch.algos.registry import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec, RunStore

TINY = dict(episodes=4, batch_size=2, buffer_size=8, checkpoints=2, final_episodes=2)
ENV = EnvConfig(max_steps=30)


@pytest.mark.parametrize("algo", ["iql", "vdn", "qmix", "qtran", "maven", "random", "sweep"])
def test_baseline_runs_end_to_end_on_the_search_env(algo, tmp_path):
    heuristic = algo in ("random", "sweep")
    cfg = dict(checkpoints=2, final_episodes=2) if heuristic else TINY
    specs = [RunSpec(algo, ENV, cfg, seed=s) for s in (0, 1)]
    results = list(get_algorithm(algo).train(specs))
    assert [r.spec for r in results] == specs
    for r in results:
        assert r.metrics["paper"]["n_episodes"] == 2
        assert r.metrics["final"]["n_episodes"] == 2
        assert r.metrics["train"]["n_episodes"] == (2 if heuristic else 4)
        assert 0 <= r.metrics["final"]["avg_tgt"] <= ENV.n_targets
        assert r.trajectory["positions"].shape[1:] == (ENV.n_agents, 2)
        assert np.all(r.final_episodes["length"] <= 30)
        if not heuristic:
            for key in ("targets_found", "reward", "length", "discovery_step", "loss"):
                assert r.curves[key].shape == (4,), key
            found = r.curves["targets_found"] > 0
            assert np.all(np.isnan(r.curves["discovery_step"]) == ~found)
    store = RunStore(tmp_path)
    store.save(results[0])
    back = store.load(specs[0])
    for protocol in ("paper", "final", "train"):
        got, want = back.metrics[protocol], results[0].metrics[protocol]
        assert got == pytest.approx(want, nan_ok=True)
    assert set(back.weights) == set(results[0].weights)


def _two_step(seeds, episodes=48, **extra):
    cfg = dict(
        game="two-step",
        episodes=episodes,
        batch_size=8,
        buffer_size=64,
        checkpoints=2,
        final_episodes=1,
        envs_per_run=4,
        **extra,
    )
    specs = [RunSpec("qmix", ENV, cfg, seed=s) for s in seeds]
    return list(get_algorithm("qmix").train(specs))


def test_same_seed_same_numbers_and_population_does_not_change_a_run():
    alone = _two_step([1])[0]
    again = _two_step([1])[0]
    np.testing.assert_array_equal(alone.curves["loss"], again.curves["loss"])
    pair = _two_step([0, 1])
    np.testing.assert_allclose(pair[1].curves["loss"], alone.curves["loss"], rtol=1e-4)
    np.testing.assert_array_equal(pair[1].curves["reward"], alone.curves["reward"])
    assert not np.allclose(pair[0].curves["loss"], pair[1].curves["loss"], equal_nan=True)


def test_population_rejects_mixed_settings_and_foreign_specs():
    qmix = get_algorithm("qmix")
    a = RunSpec("qmix", ENV, TINY, seed=0)
    b = RunSpec("qmix", ENV, dict(TINY, lr=1e-3), seed=1)
    with pytest.raises(ValueError, match="population_key"):
        list(qmix.train([a, b]))
    with pytest.raises(ValueError, match="spec.algo"):
        list(qmix.train([RunSpec("vdn", ENV, TINY, seed=0)]))
