"""The population base: a run trained inside a population gives the numbers it gives alone
(bit for bit), and its protocols time episodes, not compilation."""

import time

import numpy as np

from mtsearch.algos import get_algorithm
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec

ENV = EnvConfig(n_agents=3, n_targets=2, max_steps=30)
SPECS = [
    RunSpec("reinforce-ap", ENV, {"omega2": 0.9, "selection": "preference"}, 11),
    RunSpec("reinforce-ap", ENV.replace(start="centralized"), {"omega2": 0.8}, 12),
    RunSpec("reinforce-ap", ENV.replace(target_mode=1), {"selection": "sample", "lr": 3e-3}, 13),
]
BUDGET = {"episodes": 30, "checkpoints": 4, "final_episodes": 5}


def _specs():
    return [s.replace(algo_config={**s.algo_config, **BUDGET}) for s in SPECS]


def test_population_equals_alone():
    algo = get_algorithm("reinforce-ap")
    specs = _specs()
    together = {r.spec: r for r in algo.train(specs)}
    lengths = np.stack([together[s].curves["length"] for s in specs])
    # The population must really mix episode ends, or padding would go untested.
    assert (lengths < ENV.max_steps).any() and (lengths != lengths[0]).any()
    for spec in specs:
        alone = next(algo.train([spec]))
        pop = together[spec]
        for group in ("curves", "checkpoints", "final_episodes", "trajectory", "weights"):
            for key, v in getattr(alone, group).items():
                if key != "wall_ms":
                    np.testing.assert_array_equal(
                        getattr(pop, group)[key], v, err_msg=f"{spec.seed} {group}/{key}"
                    )
        assert pop.metrics["paper"]["succ"] == alone.metrics["paper"]["succ"]


def test_protocol_timings_leave_out_the_first_call(monkeypatch):
    """The first act() of a process is slow (numba compiles): no protocol episode times it."""
    from mtsearch.algos import heuristics

    first_call_s = 0.4
    calls = []
    act = heuristics.RandomPolicy.act

    def compiling_act(self, obs, active):
        if not calls:
            time.sleep(first_call_s)
        calls.append(1)
        return act(self, obs, active)

    monkeypatch.setattr(heuristics.RandomPolicy, "act", compiling_act)
    env = EnvConfig(n_agents=2, n_targets=2, max_steps=10)
    budget = {"checkpoints": 3, "final_episodes": 2}
    specs = [RunSpec("random", env, budget, s) for s in (0, 1)]
    results = list(get_algorithm("random").train(specs))
    assert calls
    for r in results:
        # a 10-step episode takes well under a millisecond; timed, the sleep would add 200 ms
        # to each of the first checkpoint's two episodes
        for group in (r.checkpoints, r.final_episodes):
            assert group["wall_ms"].max() < 1000 * first_call_s / 4, group["wall_ms"]
