"""The numerics bench compares its two profiles from their own measurements."""

from mtsearch.bench import numerics


def test_gemm_rate_is_measured():
    assert numerics._gemm_rate() > 1e6


def test_rows_compare_the_two_profiles(monkeypatch):
    speeds = iter(
        [
            {
                "cpu_family": "a",
                "gemm_mac_per_s": 4e10,
                "reinforce_episodes_per_s": 100.0,
                "mappo_batch_s": 2.0,
            },
            {
                "cpu_family": "b",
                "gemm_mac_per_s": 1e10,
                "reinforce_episodes_per_s": 50.0,
                "mappo_batch_s": 3.0,
            },
        ]
    )
    envs = []

    def child(env):
        envs.append(env)
        return next(speeds)

    monkeypatch.setattr(numerics, "_child", child)
    out = numerics.run()
    assert envs[0] is None and envs[1]["NUMBA_CPU_NAME"] == "x86-64"
    assert out["rows"][-1][1] == "4.00 / 2.00 / 1.50"
    assert out["profiles"]["x86-64"]["cpu_family"] == "b"
