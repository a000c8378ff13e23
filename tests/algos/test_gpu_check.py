"""make gpu-check's comparison, exercised CPU against CPU at a tiny budget, and its refusal
where no cuda is present."""

from __future__ import annotations

import copy
import json

import pytest

from mtsearch.bench import gpu_check
from mtsearch.config import EnvConfig

ENV = EnvConfig(n_agents=2, n_targets=3, max_steps=20)
PROTOCOLS = {"checkpoints": 2, "final_episodes": 2}
TINY = {
    "qmix": {"episodes": 12, "buffer_size": 6, "batch_size": 3, **PROTOCOLS},
    "mappo": {"episodes": 16, "rollout_threads": 4, "matmul_precision": "float32", **PROTOCOLS},
    "reinforce-ap": {"episodes": 12, **PROTOCOLS},
}


@pytest.fixture(scope="module")
def sides():
    return [gpu_check.train("cpu", TINY, ENV, seeds=(0, 1, 2)) for _ in range(2)]


def test_every_trainer_of_the_check_is_in_the_tiny_run():
    assert sorted(TINY) == sorted(gpu_check.CASES) == sorted(gpu_check.STEP_CURVES)


def test_cpu_against_cpu_passes_with_every_quantity_present(sides):
    ref, other = sides
    assert gpu_check.compare(ref, other) == []
    for algo in TINY:
        for rows in ref[algo]["first_steps"].values():
            assert [len(r) for r in rows] == [gpu_check.FIRST_STEPS] * 3
        assert ref[algo]["episodes_per_s"] > 0


def test_a_loss_off_by_more_than_rtol_fails_naming_it(sides):
    ref, other = sides
    bad = copy.deepcopy(other)
    bad["qmix"]["first_steps"]["loss"][1][0] *= 1 + 3 * gpu_check.RTOL
    assert gpu_check.compare(ref, bad) == [
        f"qmix: first train steps' loss off by 0.003 (rtol {gpu_check.RTOL})"
    ]
    near = copy.deepcopy(other)
    near["qmix"]["first_steps"]["loss"][1][0] *= 1 + gpu_check.RTOL / 4
    assert gpu_check.compare(ref, near) == []


def test_other_first_episodes_and_a_shifted_summary_fail(sides):
    ref, other = sides
    bad = copy.deepcopy(other)
    bad["mappo"]["episode0"]["length"][0] += 1
    bad["reinforce-ap"]["mean_found"] = [v + 10.0 for v in bad["reinforce-ap"]["mean_found"]]
    bad["qmix"]["first_steps"]["q_taken_mean"] = [
        r[:1] for r in bad["qmix"]["first_steps"]["q_taken_mean"]
    ]
    lines = gpu_check.compare(ref, bad)
    assert len(lines) == 3
    assert lines[0].startswith("qmix: q_taken_mean has (3, 1) / (3, 3) values")
    assert lines[1].startswith("mappo: first episode's length")
    assert lines[2].startswith("reinforce-ap: mean targets found") and "standard errors" in lines[2]


def test_without_cuda_it_fails_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(gpu_check, "cuda_missing", lambda: "torch 9 is a CPU-only build")
    assert gpu_check.main([]) == 2
    err = capsys.readouterr().err
    assert err == "gpu-check: no cuda here (torch 9 is a CPU-only build); nothing to check\n"


def test_a_device_that_is_not_cuda_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        gpu_check.main(["--device", "cpu"])
    assert "argument --device: 'cpu' is invalid: allowed cuda or cuda:N" in capsys.readouterr().err


def test_cuda_missing_is_none_exactly_where_cuda_runs():
    import torch

    assert (gpu_check.cuda_missing() is None) == torch.cuda.is_available()


class _Done:
    def wait(self) -> int:
        return 0


def _as_if_cuda(monkeypatch, sides):
    """main() with cuda 'present' and each side's training replaced by one of `sides`."""
    monkeypatch.setattr(gpu_check, "cuda_missing", lambda: None)
    monkeypatch.setattr(gpu_check, "device", lambda text: text)
    by_device = dict(zip(("cpu", "cuda"), sides, strict=True))

    def side(device, algos, out):
        out.write_text(json.dumps({a: by_device[device][a] for a in algos}))
        return _Done()

    monkeypatch.setattr(gpu_check, "_side", side)


def test_main_prints_both_rates_and_passes_on_equal_sides(monkeypatch, capsys, sides, tmp_path):
    monkeypatch.setattr(gpu_check, "CASES", TINY)
    _as_if_cuda(monkeypatch, sides)
    out = tmp_path / "gpu-check.json"
    assert gpu_check.main(["--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cuda ep/s" in text and text.strip().endswith(f"passed; wrote {out}")
    assert json.loads(out.read_text())["failures"] == []


def test_main_fails_naming_what_missed(monkeypatch, capsys, sides, tmp_path):
    monkeypatch.setattr(gpu_check, "CASES", TINY)
    bad = copy.deepcopy(sides[1])
    bad["mappo"]["first_steps"]["entropy"][0][2] *= 1.5
    _as_if_cuda(monkeypatch, [sides[0], bad])
    assert gpu_check.main(["--out", str(tmp_path / "g.json")]) == 1
    assert "FAIL mappo: first train steps' entropy off by 0.5" in capsys.readouterr().out


def test_every_case_trains_once_on_each_device():
    children = gpu_check._children("cuda:0")
    for dev in ("cpu", "cuda:0"):
        assert sorted(a for d, algos in children if d == dev for a in algos) == sorted(TINY)


def test_a_side_child_writes_its_algorithms(monkeypatch, tmp_path):
    monkeypatch.setattr(gpu_check, "CASES", TINY)
    # Not this process's threads and heap: tests after this one run with the suite's.
    monkeypatch.setattr(gpu_check, "prepare_worker", lambda: None)
    out = tmp_path / "side.json"
    assert gpu_check.main(["--side", "cpu", "--algos", "reinforce-ap", "--out", str(out)]) == 0
    side = json.loads(out.read_text())
    assert list(side) == ["reinforce-ap"] and len(side["reinforce-ap"]["mean_found"]) == 5
