"""The pins that claim to hold on every CPU, run as other CPUs would compute them.

Each emulated CPU (mtsearch.numerics.EMULATED_CPUS) is a child pytest whose libraries pick
other kernels: torch's ATen dispatch level, MKL's branch, oneDNN's instruction set and the
target numba compiles for. The environment's rollouts and the trainers' episode outcomes must
match their pins there; the exact bits, pinned per CPU family, skip.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from mtsearch.numerics import EMULATED_CPUS, can_emulate, emulated_env

PINS = (
    "tests/env/test_env_pinned_rollout.py",
    "tests/algos/test_trainer_pins.py",
    "tests/algos/test_readings.py::test_default_reading_trains_as_before",
)


@pytest.mark.slow
@pytest.mark.parametrize("cpu", sorted(EMULATED_CPUS))
def test_cpu_independent_pins_hold_on_an_emulated_cpu(cpu, tmp_path):
    if not can_emulate(cpu):
        pytest.skip(f"this machine cannot run code built for {cpu}")
    child = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-rs",
            "-p",
            "no:randomly",
            *PINS,
            "-k",
            "not same_seed",
        ],
        env=emulated_env(cpu, tmp_path / "numba-cache"),
        capture_output=True,
        text=True,
    )
    report = child.stdout + child.stderr
    assert child.returncode == 0, report[-3000:]
    # The exact pins skip there, naming the family the child computed as.
    assert f"NUMBA_CPU_NAME={EMULATED_CPUS[cpu]['NUMBA_CPU_NAME']}" in report, report[-3000:]
    assert " passed" in report and "failed" not in report
