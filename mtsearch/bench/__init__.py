"""make bench: each module mtsearch.bench.<name> (env, train, baselines, mappo, numerics) has
run() -> dict.

Contract: `run()` returns a JSON-serializable dict with a key "rows": a list of
[label, value, unit] triples shown in the table; the whole dict is written to
results/bench/<name>.json. `run(device=...)` where a module can train on another device.
gpu_check is not one of them: it is `make gpu-check`, a pass/fail comparison of cuda with cpu.
"""

BENCH_MODULES = ("env", "train", "baselines", "floor", "mappo", "numerics")
