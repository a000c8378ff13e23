import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.stats

from mtsearch.metrics import (
    METRICS,
    bootstrap_ci,
    episode_values,
    j_r,
    j_star,
    j_t,
    summarize,
    summarize_runs,
)


def four_episodes():
    return {
        "targets_found": np.array([3, 1, 0, 3]),
        "reward": np.array([120.0, -40.0, -400.0, 80.0]),
        "length": np.array([50, 400, 400, 100]),
        "discovery_step": np.array([[5, 10, 20], [7, -1, -1], [-1, -1, -1], [30, 40, 50]]),
        "wall_ms": np.array([2.0, 4.0, 6.0, 8.0]),
    }


def test_summarize_matches_hand_computation():
    m = summarize(four_episodes(), n_targets=3)
    assert m["n_episodes"] == 4
    assert m["succ"] == pytest.approx(50.0)  # episodes 0 and 3 found all 3
    assert m["avg_tgt"] == pytest.approx(7 / 4)
    assert m["avg_rew"] == pytest.approx(-240 / 4)
    assert m["J_r"] == pytest.approx(-0.6)
    assert m["J_star"] == pytest.approx(0.75 * 1.75 + 0.25 * -0.6)
    assert m["rate_tgt"] == pytest.approx(100 * 1.75 / 3)
    # per-episode means 35/3, 7, 40 over the three episodes that found something
    assert m["avg_time_discovery"] == pytest.approx((35 / 3 + 7 + 40) / 3)
    assert m["avg_time_steps"] == pytest.approx(237.5)
    assert m["avg_time_ms"] == pytest.approx(5.0)


def test_summarize_omega1_and_optional_arrays():
    ep = four_episodes()
    del ep["wall_ms"], ep["discovery_step"]
    m = summarize(ep, n_targets=3, omega1=0.5)
    assert m["J_star"] == pytest.approx(0.5 * 1.75 + 0.5 * -0.6)
    assert math.isnan(m["avg_time_ms"]) and math.isnan(m["avg_time_discovery"])


def test_per_episode_discovery_means_and_success_flags_are_accepted():
    ep = four_episodes()
    ep["discovery_step"] = np.array([35 / 3, 7.0, np.nan, 40.0])
    ep["success"] = np.array([True, False, False, True])
    assert summarize(ep, 3) == summarize(four_episodes(), 3)
    ep["discovery_step"] = np.array([35 / 3, np.nan, np.nan, 40.0])
    with pytest.raises(ValueError, match="NaN where targets_found is 0"):
        summarize(ep, 3)
    ep = dict(four_episodes(), success=np.array([True, True, False, True]))
    with pytest.raises(ValueError, match="success"):
        summarize(ep, 3)


def test_no_target_found_gives_nan_discovery_time():
    ep = {"targets_found": [0, 0], "reward": [-1.0, -2.0], "length": [4, 4]}
    ep["discovery_step"] = -np.ones((2, 5))
    m = summarize(ep, n_targets=5)
    assert m["succ"] == 0.0 and math.isnan(m["avg_time_discovery"])


def test_every_metric_is_the_mean_of_its_episode_values():
    values = episode_values(four_episodes(), 3)
    m = summarize(four_episodes(), 3)
    assert set(values) == set(METRICS)
    for name in METRICS:
        assert np.nanmean(values[name]) == pytest.approx(m[name])


def test_j_functions_on_paper_table2_row():
    # Table 2, ω₂ = 0.90: avg_tgt 13.01, avg_rew -598.65, J* 8.26
    jr = j_r([-598.65])
    assert jr == pytest.approx(-5.9865)
    assert j_star(j_t([13.01]), jr) == pytest.approx(8.26, abs=0.005)
    assert j_t([1, 2, 6]) == 3.0
    assert j_r([100.0, 300.0]) == 2.0


@pytest.mark.parametrize(
    "change, match",
    [
        ({"reward": np.zeros(3)}, "reward.*3 episodes"),
        ({"targets_found": np.array([3, -1, 0, 3])}, r"targets_found.*\[0, 3\]"),
        ({"targets_found": np.array([3, 4, 0, 3])}, r"targets_found.*\[0, 3\]"),
        ({"length": np.array([1, -1, 1, 1])}, "length"),
        ({"wall_ms": np.array([1.0, -1.0, 1.0, 1.0])}, "wall_ms"),
        ({"discovery_step": -np.ones((4, 2))}, r"discovery_step.*\(4, 3\)"),
        ({"discovery_step": np.array([[5, 10, -2], [7, -1, -1], [-1] * 3, [1, 2, 3]])}, "or -1"),
        ({"discovery_step": -np.ones((4, 3))}, "must number targets_found"),
        ({"reward": np.array([1.0, np.nan, 0.0, 0.0])}, "finite"),
        ({"reward": np.zeros((4, 1))}, "1-D"),
    ],
)
def test_bad_episode_arrays_raise_value_error(change, match):
    ep = dict(four_episodes(), **change)
    with pytest.raises(ValueError, match=match):
        summarize(ep, 3)


def test_bad_scalars_raise_value_error():
    with pytest.raises(ValueError, match="n_targets"):
        summarize(four_episodes(), 0)
    with pytest.raises(ValueError, match="omega1"):
        summarize(four_episodes(), 3, omega1=1.5)
    with pytest.raises(ValueError, match="missing length"):
        summarize({"targets_found": [1], "reward": [1.0]}, 3)
    with pytest.raises(ValueError, match="at least one episode"):
        summarize({"targets_found": [], "reward": [], "length": []}, 3)
    with pytest.raises(ValueError, match="mapping"):
        summarize([1, 2], 3)


def test_stratified_bootstrap_matches_the_analytic_standard_error():
    rng = np.random.default_rng(1)
    strata = [rng.normal(mu, sd, size=n) for mu, sd, n in [(0, 1, 300), (10, 2, 200), (5, 3, 250)]]
    pooled = np.concatenate(strata)
    # Resampling inside strata keeps each stratum's size: Var = Σ n_k σ_k² / N² (no between term).
    se = math.sqrt(sum(s.size * s.var() for s in strata)) / pooled.size
    point, lo, hi = bootstrap_ci(strata, n_boot=8000, seed=3)
    assert point == pytest.approx(pooled.mean())
    assert lo == pytest.approx(point - 1.96 * se, abs=0.12 * se)
    assert hi == pytest.approx(point + 1.96 * se, abs=0.12 * se)
    # An unstratified bootstrap would include the between-seed spread, about 4 times wider here.
    assert hi - lo < 0.5 * 2 * 1.96 * pooled.std() / math.sqrt(pooled.size)


def test_seed_bootstrap_agrees_with_scipy_percentile_bootstrap():
    values = [1.0, 2.0, 3.0, 4.0, 7.0]
    point, lo, hi = bootstrap_ci(values, method="seeds", n_boot=20000, seed=0)
    ref = scipy.stats.bootstrap(
        (np.array(values),), np.mean, n_resamples=20000, method="percentile", random_state=5
    ).confidence_interval
    assert point == pytest.approx(3.4)
    assert lo == pytest.approx(ref.low, abs=0.1)
    assert hi == pytest.approx(ref.high, abs=0.1)


def test_seed_bootstrap_reduces_arrays_per_seed():
    point, lo, hi = bootstrap_ci([[0.0, 2.0], [4.0, 4.0]], method="seeds", n_boot=500)
    assert point == pytest.approx(2.5)  # mean of per-seed means 1 and 4
    assert 1.0 <= lo <= hi <= 4.0


def test_bootstrap_degenerate_determinism_and_statistic():
    assert bootstrap_ci([np.full(10, 2.0), np.full(5, 2.0)]) == (2.0, 2.0, 2.0)
    data = [np.arange(10.0), np.arange(20.0) ** 2]
    assert bootstrap_ci(data, seed=4) == bootstrap_ci(data, seed=4)
    assert bootstrap_ci(data, seed=4) != bootstrap_ci(data, seed=5)
    point, lo, hi = bootstrap_ci(data, statistic=np.median, n_boot=300)
    assert point == np.median(np.concatenate(data))
    assert lo <= point <= hi


def test_bootstrap_ignores_nan_episodes_and_all_nan_gives_nan():
    point, lo, hi = bootstrap_ci([np.array([1.0, np.nan, 3.0]), np.array([np.nan, 5.0])])
    assert point == pytest.approx(3.0)
    assert 1.0 <= lo <= hi <= 5.0
    point, lo, hi = bootstrap_ci([np.array([np.nan, np.nan])])
    assert all(math.isnan(x) for x in (point, lo, hi))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "bca"}, "method"),
        ({"level": 1.0}, "level"),
        ({"n_boot": 0}, "n_boot"),
    ],
)
def test_bootstrap_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_ci([[1.0, 2.0]], **kwargs)
    with pytest.raises(ValueError, match="per_seed"):
        bootstrap_ci([])


def fake_run(seed_shift, n_targets=3, omega1=0.75):
    ep = four_episodes()
    ep["reward"] = ep["reward"] + seed_shift
    spec = SimpleNamespace(env=SimpleNamespace(n_targets=n_targets, omega1=omega1))
    curves = {k: v for k, v in ep.items() if k != "wall_ms"}
    return SimpleNamespace(spec=spec, checkpoints=ep, final_episodes=ep, curves=curves)


def test_summarize_runs_pools_episodes_and_keeps_per_seed_values():
    runs = [fake_run(0.0), fake_run(40.0)]
    out = summarize_runs(runs, "paper", n_boot=400)
    # pooled: 8 episodes, rewards shifted by 0 and 40 -> mean -60 + 20
    assert out["avg_rew"]["mean"] == pytest.approx(-40.0)
    assert out["avg_rew"]["per_seed"] == pytest.approx([-60.0, -20.0])
    assert out["succ"]["mean"] == pytest.approx(50.0)
    assert out["n_episodes"]["mean"] == 8
    for name in METRICS[:-1]:
        o = out[name]
        assert o["lo"] <= o["mean"] <= o["hi"]
        assert o["lo_seeds"] <= o["hi_seeds"]
    assert math.isnan(summarize_runs(runs, "train", n_boot=50)["avg_time_ms"]["mean"])


def test_summarize_runs_carries_spec7_metrics_only_where_every_run_records_them():
    runs = [fake_run(0.0), fake_run(40.0)]
    assert "avg_contacts" not in summarize_runs(runs, "paper", n_boot=50)
    for k, r in enumerate(runs):
        r.checkpoints = {**r.checkpoints, "obstacle_contacts": np.array([0.0, 1.0, 2.0, 3.0]) + k}
    out = summarize_runs(runs, "paper", n_boot=50)
    assert out["avg_contacts"]["per_seed"] == pytest.approx([1.5, 2.5])
    assert out["avg_contacts"]["mean"] == pytest.approx(2.0)
    runs[1].checkpoints.pop("obstacle_contacts")
    assert "avg_contacts" not in summarize_runs(runs, "paper", n_boot=50)


def test_summarize_runs_rejects_mixed_configs_and_bad_protocol():
    with pytest.raises(ValueError, match="disagree"):
        summarize_runs([fake_run(0.0), fake_run(0.0, n_targets=4)])
    with pytest.raises(ValueError, match="protocol"):
        summarize_runs([fake_run(0.0)], "greedy")
    with pytest.raises(ValueError, match="non-empty"):
        summarize_runs([])


def test_summarize_runs_ci_is_the_stratified_bootstrap_of_each_metric():
    runs = [fake_run(0.0), fake_run(40.0), fake_run(-10.0)]
    out = summarize_runs(runs, "final", n_boot=300, seed=2)
    strata = [episode_values(r.final_episodes, 3)["avg_rew"] for r in runs]
    ci = bootstrap_ci(strata, n_boot=300, seed=2)[1:]
    assert (out["avg_rew"]["lo"], out["avg_rew"]["hi"]) == ci
    per_seed = out["avg_rew"]["per_seed"]
    seeds_ci = bootstrap_ci(per_seed, n_boot=300, seed=2, method="seeds")[1:]
    assert (out["avg_rew"]["lo_seeds"], out["avg_rew"]["hi_seeds"]) == seeds_ci
