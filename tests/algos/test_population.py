"""A run trained inside a population gives the numbers it gives alone (bit for bit)."""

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
