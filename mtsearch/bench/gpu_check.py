"""make gpu-check: QMIX, MAPPO and REINFORCE trained on cuda and on the CPU, timed side by
side, and the cuda results checked against the CPU's.

Budgets (Table 5's task, 3 agents x 15 targets, distributed start, T_max 400; 5 seeds, one
population per algorithm and device): QMIX 200 episodes, MAPPO 100, REINFORCE 200. Every
CPU population trains in a process of its own beside one process training all three on the
GPU, so the check takes about as long as the slower of CPU QMIX and the GPU's three. QMIX's
CPU side took 5.4 min (3.1 episodes/s) on one thread of a loaded 2-core AVX2 EPYC, so the
5-minute goal rests on the GPU host's CPU; the GPU side is unmeasured until a GPU is lent.

What is compared, and to what tolerance. Both sides draw every random number on the CPU
(numba env streams, numpy and CPU torch generators), so they play the same episodes until a
float difference flips one action; float32 on other hardware is not bit-equal (other GEMM
kernels, other summation orders), so only the first steps can be held tight:
- the first episode of every run (targets found, length, reward): equal. It is played before
  any update from the same initial weights; only an exact near-tie of two actions could
  differ.
- the first FIRST_STEPS train steps' network quantities of every run (QMIX: loss and mean
  Q-taken; MAPPO: value loss and entropy; REINFORCE: entropy and gradient norm): within
  rtol 1e-3 (atol 1e-6 for values near zero). Same data and weights give these to about
  1e-6 relative; 1e-3 leaves room for reordered sums, and a wrong kernel misses it by far.
- the curves' summary, each run's mean targets found over its training episodes: the two
  sides' means over seeds within BAND_SE standard errors of their seed-to-seed spread. The
  paired runs drift apart from the first flipped action on, at most as far as other seeds.
TF32 is switched off and MAPPO runs in float32 on both sides, so both compute in float32.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mtsearch.cli.checks import device
from mtsearch.config import EnvConfig
from mtsearch.experiments.executor import prepare_worker
from mtsearch.runs import RunSpec

ENV = EnvConfig()  # Table 5's task
SEEDS = tuple(range(5))
PROTOCOLS = {"checkpoints": 2, "final_episodes": 5}
CASES: dict[str, dict] = {
    "qmix": {"episodes": 200, **PROTOCOLS},
    "mappo": {"episodes": 100, "matmul_precision": "float32", **PROTOCOLS},
    "reinforce-ap": {"episodes": 200, **PROTOCOLS},
}
# The network quantities each trainer stores per train step.
STEP_CURVES = {
    "qmix": ("loss", "q_taken_mean"),
    "mappo": ("value_loss", "entropy"),
    "reinforce-ap": ("entropy", "grad_norm"),
}
OUTCOMES = ("targets_found", "length", "reward")
FIRST_STEPS = 3
RTOL, ATOL = 1e-3, 1e-6
BAND_SE = 3.0


def train(
    device: str,
    cases: Mapping[str, dict] = CASES,
    env: EnvConfig = ENV,
    seeds: Sequence[int] = SEEDS,
) -> dict:
    """Train each case as one population on `device`; what `compare` needs, as JSON values."""
    import torch

    from mtsearch.algos.registry import get_algorithm

    # Plain float32 on a GPU too (TF32 would round matmul inputs to 10 mantissa bits).
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    out = {}
    for algo, config in cases.items():
        specs = [RunSpec(algo, env, config, s) for s in seeds]
        start = time.perf_counter()
        results = list(get_algorithm(algo).train(specs, device=device))
        wall = time.perf_counter() - start
        # MAPPO stores a batch's diagnostics on each of its episodes: one value per step.
        stride = specs[0].algo_config["rollout_threads"] if algo == "mappo" else 1
        first = {}
        for key in STEP_CURVES[algo]:
            rows = []
            for r in results:
                values = r.curves[key][::stride]
                rows.append(values[~np.isnan(values)][:FIRST_STEPS].tolist())
            first[key] = rows
        out[algo] = {
            "episodes_per_s": len(seeds) * config["episodes"] / wall,
            "first_steps": first,
            "episode0": {k: [float(r.curves[k][0]) for r in results] for k in OUTCOMES},
            "mean_found": [float(np.mean(r.curves["targets_found"])) for r in results],
        }
    return out


def compare(ref: Mapping[str, dict], other: Mapping[str, dict]) -> list[str]:
    """One line per quantity where `other` misses `ref` by more than the stated tolerance."""
    failures = []
    for algo, want in ref.items():
        got = other[algo]
        for key in OUTCOMES:
            g, w = got["episode0"][key], want["episode0"][key]
            if g != w:
                failures.append(f"{algo}: first episode's {key} {g} != {w}")
        for key, rows in want["first_steps"].items():
            a, b = np.asarray(got["first_steps"][key]), np.asarray(rows)
            if a.shape != b.shape or b.shape[-1] < FIRST_STEPS:
                failures.append(f"{algo}: {key} has {a.shape} / {b.shape} values of train steps")
            elif not np.allclose(a, b, rtol=RTOL, atol=ATOL):
                worst = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), ATOL)))
                failures.append(
                    f"{algo}: first train steps' {key} off by {worst:.2g} (rtol {RTOL})"
                )
        a, b = np.asarray(got["mean_found"]), np.asarray(want["mean_found"])
        se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))
        if abs(a.mean() - b.mean()) > BAND_SE * se:
            failures.append(
                f"{algo}: mean targets found {a.mean():.3f} vs {b.mean():.3f}, "
                f"outside {BAND_SE:g} standard errors ({BAND_SE * se:.3f})"
            )
    return failures


def _side(device: str, algos: Sequence[str], out: Path) -> subprocess.Popen:
    """A child process training `algos` on `device` into the JSON file `out`."""
    cmd = [sys.executable, "-m", __name__, "--side", device, "--algos", ",".join(algos)]
    return subprocess.Popen([*cmd, "--out", str(out)])


def _children(cuda: str) -> list[tuple[str, tuple[str, ...]]]:
    """(device, algorithms) of each child: one CPU child per algorithm, each on its own core,
    so the CPU side takes as long as QMIX's; one for the GPU, whose runs share it in turn."""
    return [*(("cpu", (a,)) for a in CASES), (cuda, tuple(CASES))]


def cuda_missing() -> str | None:
    """Why cuda cannot run here, in one line; None where it can."""
    import torch

    if torch.cuda.is_available():
        return None
    if torch.version.cuda is None:
        return f"torch {torch.__version__} is a CPU-only build: install torch's CUDA wheel"
    return "no CUDA device is visible to torch"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtsearch.bench.gpu_check", description=__doc__)
    parser.add_argument("--device", default="cuda", help="the device checked against cpu")
    parser.add_argument("--out", default="results/bench/gpu-check.json")
    parser.add_argument("--side", help=argparse.SUPPRESS)  # a child: train one device into --out
    parser.add_argument("--algos", help=argparse.SUPPRESS)  # ... these of CASES
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.side:
        prepare_worker()  # one compute thread, freed memory reused: as reproduce's workers
        out.write_text(json.dumps(train(args.side, {a: CASES[a] for a in args.algos.split(",")})))
        return 0
    if not args.device.startswith("cuda"):
        parser.error(f"argument --device: {args.device!r} is invalid: allowed cuda or cuda:N")
    why = cuda_missing()
    if why:
        print(f"gpu-check: no cuda here ({why}); nothing to check", file=sys.stderr)
        return 2
    try:
        device(args.device)
    except argparse.ArgumentTypeError as err:
        parser.error(f"argument --device: {err}")
    runs: dict[str, dict] = {"cpu": {}, args.device: {}}
    with tempfile.TemporaryDirectory() as tmp:
        children = [
            (d, a, Path(tmp) / f"{k}.json") for k, (d, a) in enumerate(_children(args.device))
        ]
        procs = [_side(d, a, f) for d, a, f in children]
        codes = [p.wait() for p in procs]
        for (d, algos, f), code in zip(children, codes, strict=True):
            if code:
                print(f"gpu-check: {','.join(algos)} on {d} failed (exit {code})", file=sys.stderr)
                return 1
            runs[d].update(json.loads(f.read_text()))
    failures = compare(runs["cpu"], runs[args.device])
    print(f"{'algo':<14}{'cpu ep/s':>10}{args.device + ' ep/s':>14}")
    for algo in CASES:
        rates = [runs[d][algo]["episodes_per_s"] for d in ("cpu", args.device)]
        print(f"{algo:<14}{rates[0]:>10.1f}{rates[1]:>14.1f}")
    out.parent.mkdir(parents=True, exist_ok=True)
    body = {"device": args.device, "cases": CASES, "runs": runs, "failures": failures}
    out.write_text(json.dumps(body, indent=2, sort_keys=True) + "\n")
    for line in failures:
        print(f"FAIL {line}")
    print(f"gpu-check: {'failed' if failures else 'passed'}; wrote {out}")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
