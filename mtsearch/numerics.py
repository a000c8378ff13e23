"""Which CPU's numerics this process computes with, and how to emulate another's.

Trained bits depend on the kernels the libraries pick for the CPU: torch's ATen dispatch
level (AVX-512, AVX2 or the baseline build), MKL's branch for its vendor and instruction set,
oneDNN's bfloat16 matmuls where the CPU has AVX-512, and numba's vector width where a kernel
allows reassociation (REINFORCE's `fastmath` rollout). Episode outcomes (every action, reward,
target found and metric of a short run) survive those differences; weights and float
diagnostics move in their last bits. `cpu_family()` names the kernels in force, so exact pins
can say where they were computed; `EMULATED_CPUS` are environment settings that make this
process compute as another CPU would, which is how the suite proves on one machine what holds
on others. `matmul_precision("auto")` picks bfloat16 only where the CPU multiplies it natively.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from mtsearch.validation import check_choice

# Settings read once, when torch, MKL and numba start: they must be in the environment of a
# fresh process. "x86-64" is a CPU of the baseline instruction set (SSE2, no FMA), unlike
# either machine this project runs on; "avx2" is an AVX2-only CPU (e.g. AMD EPYC), emulated
# on an AVX-512 machine.
EMULATED_CPUS: dict[str, dict[str, str]] = {
    "x86-64": {
        "ATEN_CPU_CAPABILITY": "default",
        "MKL_CBWR": "COMPATIBLE",
        "ONEDNN_MAX_CPU_ISA": "SSE41",
        "NUMBA_CPU_NAME": "x86-64",
    },
    "avx2": {
        "ATEN_CPU_CAPABILITY": "avx2",
        "MKL_CBWR": "AVX2",
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "NUMBA_CPU_NAME": "haswell",
    },
}
NUMERICS_ENV = tuple(sorted({k for env in EMULATED_CPUS.values() for k in env}))


def cpu_flags() -> tuple[str, set[str]]:
    """(vendor, instruction-set flags) of this machine's first CPU; ("unknown", set()) off Linux."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown", set()
    vendor, flags = "unknown", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "vendor_id" and vendor == "unknown":
            vendor = value.strip()
        elif key == "flags":
            flags = set(value.split())
            break
    return vendor, flags


def cpu_family() -> str:
    """The kernels in force, e.g. "GenuineIntel AVX512" or "AuthenticAMD AVX2", plus any
    setting of NUMERICS_ENV that overrides the libraries' own choice."""
    import torch

    vendor, _ = cpu_flags()
    overrides = [f"{k}={os.environ[k]}" for k in NUMERICS_ENV if os.environ.get(k)]
    return " ".join([vendor, torch.backends.cpu.get_cpu_capability(), *overrides])


def can_emulate(name: str) -> bool:
    """Whether this machine can run code built for EMULATED_CPUS[name]."""
    if name == "avx2":
        return {"avx2", "fma"} <= cpu_flags()[1]
    return name in EMULATED_CPUS


def emulated_env(name: str, cache_dir: str | os.PathLike[str]) -> dict[str, str]:
    """os.environ for a child process computing as CPU `name` would; numba compiles its own
    cache there, so the host's cached machine code is neither used nor overwritten."""
    env = {k: v for k, v in os.environ.items() if k not in NUMERICS_ENV}
    env.update(EMULATED_CPUS[name])
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    return env


# CPU flags of native bfloat16 dot products, which oneDNN's bf16 matmuls use. Without them
# torch falls back to its own bf16 kernels: about 1 GFLOP/s on an AVX2 EPYC, whose fp32 GEMM
# runs at about 85.
NATIVE_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})
# ONEDNN_MAX_CPU_ISA values that keep oneDNN off those instructions (an emulated CPU).
BF16_LESS_ISAS = frozenset(
    {"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI"}
)
PRECISIONS = ("auto", "float32", "bfloat16")


@functools.cache
def native_bf16() -> bool:
    """Whether this process's oneDNN multiplies bfloat16 in hardware (cached: the CPU and the
    oneDNN setting, read when torch starts, do not change in a process)."""
    isa = os.environ.get("ONEDNN_MAX_CPU_ISA", "").upper()
    return isa not in BF16_LESS_ISAS and bool(NATIVE_BF16_FLAGS & cpu_flags()[1])


def matmul_precision(requested: str) -> str:
    """`requested`, with "auto" resolved to "bfloat16" on a CPU with native bf16, else
    "float32"; a config stores the resolved value, so its run key names what it computed."""
    check_choice("numerics", "matmul_precision", requested, PRECISIONS)
    if requested != "auto":
        return requested
    return "bfloat16" if native_bf16() else "float32"
