"""MAPPO's matmul precision follows the CPU ("auto"), and the stored runs keep their keys.

The CPU query is mocked: this suite must say what happens on CPUs it does not run on.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mtsearch import numerics
from mtsearch.algos.mappo_config import MappoConfig
from mtsearch.experiments.grids import PAPER, section_cells

RUNS = Path(__file__).resolve().parents[2] / "results" / "runs"
STORED_MAPPO = sorted(RUNS.glob("mappo-*.json"))


@pytest.fixture
def cpu(monkeypatch):
    """Call with a set of /proc/cpuinfo flags: this process then resolves as that CPU would."""

    def as_cpu(flags: set[str], onednn_isa: str | None = None) -> None:
        monkeypatch.setattr(numerics, "cpu_flags", lambda: ("GenuineIntel", flags))
        if onednn_isa is None:
            monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
        else:
            monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", onednn_isa)
        numerics.native_bf16.cache_clear()

    yield as_cpu
    monkeypatch.undo()
    numerics.native_bf16.cache_clear()


AVX2 = {"sse2", "avx", "avx2", "fma"}
AVX512 = AVX2 | {"avx512f", "avx512bw", "avx512vl", "avx512dq"}


def _cell() -> tuple:
    """The paper profile's Table 5 MAPPO specs (the profile holds them at bfloat16)."""
    (cell,) = [c for c in section_cells("5.4", PAPER) if c.where["algo"] == "mappo"]
    return cell.specs


def _mappo_cell_keys() -> list[str]:
    return [s.name for s in _cell()]


def test_the_stored_mappo_runs_are_the_paper_grid_on_every_cpu(cpu):
    stored = {p.stem for p in STORED_MAPPO}
    assert len(stored) == PAPER.n_seeds("5.4")
    assert all(
        json.loads(p.read_text())["spec"]["algo_config"]["matmul_precision"] == "bfloat16"
        for p in STORED_MAPPO
    )
    for flags in (AVX2, AVX512, AVX512 | {"avx512_bf16"}, AVX512 | {"amx_bf16", "amx_tile"}):
        cpu(flags)
        assert set(_mappo_cell_keys()) == stored


def test_auto_is_bfloat16_on_a_bf16_cpu_and_the_stored_keys_there(cpu):
    stored = {p.stem for p in STORED_MAPPO}
    for flags in (AVX512 | {"avx512_bf16"}, AVX512 | {"amx_bf16", "amx_tile"}):
        cpu(flags)
        assert MappoConfig().matmul_precision == "bfloat16"
        auto = [
            s.replace(algo_config={**s.algo_config, "matmul_precision": "auto"}) for s in _cell()
        ]
        assert {s.name for s in auto} == stored


def test_a_cpu_without_native_bf16_trains_other_runs_in_float32(cpu):
    stored = {p.stem for p in STORED_MAPPO}
    for flags, isa in ((AVX2, None), (AVX512, None), (AVX512 | {"avx512_bf16"}, "AVX2")):
        cpu(flags, isa)
        assert MappoConfig().matmul_precision == "float32"
        auto = [
            s.replace(algo_config={**s.algo_config, "matmul_precision": "auto"}) for s in _cell()
        ]
        assert not {s.name for s in auto} & stored


def test_an_explicit_precision_is_kept_on_every_cpu(cpu):
    for flags in (AVX2, AVX512 | {"avx512_bf16"}):
        cpu(flags)
        for p in ("float32", "bfloat16"):
            assert MappoConfig(matmul_precision=p).matmul_precision == p
            assert MappoConfig.from_dict({"matmul_precision": p}).to_dict()["matmul_precision"] == p


def test_auto_never_reaches_a_run_key(cpu):
    cpu(AVX2)
    assert MappoConfig(matmul_precision="auto").to_dict()["matmul_precision"] == "float32"


def test_a_bad_precision_is_one_error_naming_the_choices():
    with pytest.raises(
        ValueError,
        match=r"matmul_precision = 'fp16' is invalid: allowed one of "
        r"'auto', 'float32', 'bfloat16'",
    ):
        MappoConfig(matmul_precision="fp16")
    with pytest.raises(ValueError, match=r"numerics.matmul_precision = 'half' is invalid"):
        numerics.matmul_precision("half")
