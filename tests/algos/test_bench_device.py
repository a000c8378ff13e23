"""make bench DEVICE=...: the device reaches the modules that train, the others are skipped,
and a device this machine lacks is one error naming it."""

from __future__ import annotations

import json

import pytest

from mtsearch.bench import __main__ as bench_main
from mtsearch.bench import env as bench_env
from mtsearch.bench import mappo as bench_mappo


def test_a_device_goes_to_modules_that_take_one(tmp_path, monkeypatch, capsys):
    seen = []

    def mappo_run(device="cpu"):
        seen.append(device)
        return {"rows": [["episodes/s", 2.0, "1/s"]]}

    monkeypatch.setattr(bench_main, "device", lambda text: text)  # as if cuda were here
    monkeypatch.setattr(bench_mappo, "run", mappo_run)
    monkeypatch.setattr(bench_env, "run", lambda baseline=None: pytest.fail("env ran on cuda"))
    argv = ["--out", str(tmp_path), "--only", "env", "mappo", "--device", "cuda:1"]
    assert bench_main.main(argv) == 0
    assert seen == ["cuda:1"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mappo-cuda.json"]
    assert json.loads((tmp_path / "mappo-cuda.json").read_text())["rows"][0][1] == 2.0
    assert "skipped env: it runs on the CPU only" in capsys.readouterr().err


def test_cpu_keeps_the_plain_file_names(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_mappo, "run", lambda device="cpu": {"rows": [], "device": device})
    assert bench_main.main(["--out", str(tmp_path), "--only", "mappo"]) == 0
    assert json.loads((tmp_path / "mappo.json").read_text())["device"] == "cpu"


def test_a_missing_device_is_one_error_naming_it(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("cuda is present here")
    with pytest.raises(SystemExit) as exit_:
        bench_main.main(["--out", str(tmp_path), "--device", "cuda"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith("argument --device: 'cuda' is invalid: no CUDA device here; allowed cpu")
    assert not list(tmp_path.iterdir())
