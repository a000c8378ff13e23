"""The training benchmark runs and its projection follows from its own rates."""

import pytest

from mtsearch.bench.train import CHECKPOINTS, FINAL_EPISODES, PAPER_EPISODES, PAPER_RUNS, run


@pytest.mark.slow
def test_bench_train_smoke():
    r = run(k_big=2, k_mid=1, episodes_small=1, episodes_big=1, episodes_naive=1, episodes_eval=4)
    rates = r["episodes_per_s"]
    assert {"K=1", "K=2", "naive", "K=1, S1 sampled"} <= set(rates)
    assert all(v > 0 for v in rates.values())
    assert r["ratio"]["K=2"] == pytest.approx(rates["K=2"] / rates["naive"])
    p = r["projection"]
    k = p["population_size"]
    per_run = (
        PAPER_EPISODES / rates[f"K={k}"] + (CHECKPOINTS + FINAL_EPISODES) / r["eval_episodes_per_s"]
    )
    assert p["per_run_s"] == pytest.approx(per_run)
    assert p["wall_min_2_cores"] == pytest.approx(PAPER_RUNS * per_run / 120)
    assert all(len(row) == 3 for row in r["rows"])
