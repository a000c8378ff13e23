"""What bit-identical training across CPUs would cost: the trainers' speed under the libraries'
one cross-vendor setting, side by side with this machine's own kernels.

MKL promises the same results on Intel and non-Intel CPUs only on its COMPATIBLE (SSE2)
branch, so CPU-independent bits would need that branch, ATen's baseline kernels and numba's
baseline target at once: `mtsearch.numerics.EMULATED_CPUS["x86-64"]`. Each profile runs in
its own process (the libraries read those settings when they start), on one thread.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time

from mtsearch.numerics import cpu_family, emulated_env

GEMM_SHAPE = (12800, 64, 192)  # QMIX's input projection over one train step's rows
GEMM_REPEATS = 50


def _gemm_rate() -> float:
    """Multiply-adds per second of one fp32 matmul of GEMM_SHAPE."""
    import torch

    m, k, n = GEMM_SHAPE
    a, b = torch.randn(m, k), torch.randn(k, n)
    a @ b
    start = time.perf_counter()
    for _ in range(GEMM_REPEATS):
        a @ b
    return GEMM_REPEATS * m * k * n / (time.perf_counter() - start)


def measure() -> dict:
    """This process's speeds (the child's side of `run`)."""
    import torch

    from mtsearch.bench.mappo import _batch_time
    from mtsearch.bench.train import _engine_rate

    torch.set_num_threads(1)
    return {
        "cpu_family": cpu_family(),
        "gemm_mac_per_s": _gemm_rate(),
        "reinforce_episodes_per_s": _engine_rate(12, 3)[0],
        # float32 named: "auto" would pick bf16 in one profile and float32 in the other.
        "mappo_batch_s": _batch_time(matmul_precision="float32")[0],
    }


def _child(env: dict | None) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", __name__], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def run() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        profiles = {"native": _child(None), "x86-64": _child(emulated_env("x86-64", cache))}
    native, same = profiles["native"], profiles["x86-64"]
    rows = [
        [
            f"fp32 GEMM {'x'.join(map(str, GEMM_SHAPE))}, native",
            native["gemm_mac_per_s"] / 1e9,
            "G MAC/s",
        ],
        ["same, portable kernels (x86-64 profile)", same["gemm_mac_per_s"] / 1e9, "G MAC/s"],
        ["REINFORCE train episodes/s K=12, native", native["reinforce_episodes_per_s"], "1/s"],
        ["same, portable kernels (x86-64 profile)", same["reinforce_episodes_per_s"], "1/s"],
        ["MAPPO 5-seed PPO batch (float32), native", native["mappo_batch_s"], "s"],
        ["same, portable kernels (x86-64 profile)", same["mappo_batch_s"], "s"],
        [
            "slowdown GEMM / REINFORCE / MAPPO",
            " / ".join(
                f"{r:.2f}"
                for r in (
                    native["gemm_mac_per_s"] / same["gemm_mac_per_s"],
                    native["reinforce_episodes_per_s"] / same["reinforce_episodes_per_s"],
                    same["mappo_batch_s"] / native["mappo_batch_s"],
                )
            ),
            "x",
        ],
    ]
    return {"profiles": profiles, "rows": rows}


if __name__ == "__main__":
    json.dump(measure(), sys.stdout)
