import csv
import dataclasses
import io
import json
import os
import re
import socket
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest
from core_fakes import FakeAlgorithm, FakeConfig, install, run_main

import mtsearch.cli as cli
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec, RunStore
from mtsearch.validation import check_int

ROOT = Path(__file__).resolve().parents[2]


def train(tmp_path, capsys, *flags):
    argv = ["train", "--algo", "fake", "--runs-dir", str(tmp_path), *flags]
    return run_main(argv, capsys)


@pytest.mark.parametrize(
    "text, seeds",
    [("3", [3]), ("0-4", [0, 1, 2, 3, 4]), ("0,2,5", [0, 2, 5]), ("0-2, 7", [0, 1, 2, 7])],
)
def test_parse_seeds(text, seeds):
    assert cli.train.parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "1,1", "-1", "0-2,2", "1.5"])
def test_parse_seeds_rejects(text):
    with pytest.raises(ValueError, match="invalid"):
        cli.train.parse_seeds(text)


def test_train_stores_one_run_per_seed_and_prints_the_table(tmp_path, capsys, fake):
    code, out, err = train(
        tmp_path, capsys, "--seeds", "0-2", "--episodes", "5", "--n-targets", "4"
    )
    assert code == 0, err
    assert len(list(tmp_path.glob("fake-*.json"))) == 3
    assert fake.trained and len(fake.trained) == 1 and len(fake.trained[0]) == 3  # one population
    assert "saved fake-" in out + err and "15/15" in err  # the bar counts all episodes
    assert "\nfake (3x4, distributed): 3 runs, 1 config\n" in out
    paper = next(ln for ln in out.splitlines() if ln.startswith("- "))
    # fake seed s finds (s + e) % 5 targets in episode e: one success in five episodes per seed
    assert paper.split()[:4] == ["-", "0-2", "paper", "20.00"]
    # avg_tgt: every seed's 5 episodes find 0..4 targets once each -> 2.00
    assert paper.split()[4] == "2.00"


def test_train_skips_stored_runs(tmp_path, capsys, fake):
    train(tmp_path, capsys, "--seeds", "0,1", "--episodes", "3")
    fake.trained.clear()
    code, out, _ = train(tmp_path, capsys, "--seeds", "0-2", "--episodes", "3")
    assert code == 0
    assert out.count("skip fake-") == 2 and "already in" in out
    spec = RunSpec("fake", EnvConfig(), {"episodes": 3}, 2)
    assert fake.trained == [[spec.name]]


def test_every_flag_is_typed_and_reaches_the_spec(tmp_path, capsys, fake):
    flags = [
        "--yaw-actions-deg", "0,10,-10",
        "--deter", "true",
        "--target-mode", "0",
        "--fixed-targets", "none",
        "--start", "centralized",
        "--max-steps", "50",
        "--omega2", "0.8",
        "--layers", "8,4",
        "--episodes", "2",
    ]  # fmt: skip
    code, _, err = train(tmp_path, capsys, *flags)
    assert code == 0, err
    (result,) = RunStore(tmp_path).iter_results()
    env = result.spec.env
    assert env.yaw_actions_deg == (0.0, 10.0, -10.0)
    assert env.deter is True and env.target_mode == 0 and env.start == "centralized"
    assert env.max_steps == 50 and env.fixed_targets is None
    assert result.spec.algo_config == {
        "episodes": 2,
        "omega2": 0.8,
        "selection": "preference",
        "layers": [8, 4],
    }


def test_fixed_target_pairs(tmp_path, capsys, fake):
    code, _, err = train(tmp_path, capsys, "--n-targets", "2", "--fixed-targets", "1:2,30:40")
    assert code == 0, err
    (result,) = RunStore(tmp_path).iter_results()
    assert result.spec.env.fixed_targets == ((1.0, 2.0), (30.0, 40.0))


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--omega2", "1.5"], r"argument --omega2: 1.5 is invalid: allowed .*\[0.0, 1.0\]"),
        (["--omega2", "x"], "argument --omega2: expected a number"),
        (["--seeds", "1-x"], "argument --seeds: '1-x' is invalid"),
        (["--n-agents", "0"], r"argument --n-agents: 0 is invalid: allowed .*\[1, 64\]"),
        (["--target-mode", "3"], "argument --target-mode: expected one of 0, 1, 2, mix"),
        (["--start", "corner"], "argument --start: expected one of distributed, centralized"),
        (["--deter", "maybe"], "argument --deter: expected true or false"),
        (["--yaw-actions-deg", "0,50,-20"], r"argument --yaw-actions-deg\[1\]: 50.0"),
        (["--selection", "argmax"], "argument --selection: 'argmax' is invalid"),
        (["--fixed-targets", "1:2"], "argument --fixed-targets"),
        (["--workers", "0"], "argument --workers"),
        (["--no-such-flag", "1"], "unrecognized arguments: --no-such-flag"),
    ],
)
def test_bad_flags_exit_2_with_an_argparse_error(tmp_path, capsys, fake, flags, message):
    code, _, err = train(tmp_path, capsys, *flags)
    assert code == 2
    assert "mtsearch train: error:" in err
    assert re.search(message, err), err
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_unknown_algorithm_lists_the_allowed_ones(capsys, fake):
    code, _, err = run_main(["train", "--algo", "nope"], capsys)
    assert code == 2 and "argument --algo: invalid choice: 'nope'" in err and "'fake'" in err


def test_corrupt_store_file_stops_train_and_is_not_overwritten(tmp_path, capsys, fake):
    train(tmp_path, capsys, "--episodes", "2")
    (path,) = tmp_path.glob("*.json")
    path.write_text("{broken")
    fake.trained.clear()
    code, _, err = train(tmp_path, capsys, "--episodes", "2")
    assert code == 1
    assert path.name in err and "not a readable JSON" in err and "Traceback" not in err
    assert path.read_text() == "{broken" and fake.trained == []


def test_show_prints_a_folder_grouped_by_config_and_a_single_file(tmp_path, capsys, fake):
    train(tmp_path, capsys, "--seeds", "0-1", "--episodes", "5", "--n-targets", "4")
    train(
        tmp_path, capsys, "--seeds", "0", "--episodes", "5", "--n-targets", "4", "--omega2", "0.8"
    )
    code, out, _ = run_main(["show", str(tmp_path)], capsys)
    assert code == 0
    lines = out.split("\n\n")[0].splitlines()
    assert lines[1].split()[:3] == ["config", "seeds", "protocol"] and "J*" in lines[1]
    assert len(lines) == 2 + 2 * 2  # title, header, two configs x (paper, final)
    assert any("omega2=0.8" in line and " 0 " in line for line in lines)
    assert any("omega2=0.95" in line and "0-1" in line for line in lines)
    path = next(tmp_path.glob("*.json"))
    code, out, _ = run_main(["show", str(path.with_suffix(""))], capsys)
    assert code == 0 and len(out.split("\n\n")[0].splitlines()) == 4


def test_show_errors(tmp_path, capsys, fake):
    code, _, err = run_main(["show", str(tmp_path / "missing")], capsys)
    assert code == 2 and "does not exist" in err
    code, _, err = run_main(["show", str(tmp_path)], capsys)
    assert code == 2 and "holds no run files" in err
    (tmp_path / "x.json").write_text(json.dumps({"schema": "other"}))
    code, _, err = run_main(["show", str(tmp_path)], capsys)
    assert code == 1 and "x.json" in err and "foreign" in err


def test_runs_train_grouped_by_population_key(tmp_path, capsys, fake):
    train(tmp_path, capsys, "--seeds", "0-1", "--episodes", "2")
    train(tmp_path, capsys, "--seeds", "0-2", "--episodes", "2", "--n-targets", "3")
    # population key = (n_agents, n_targets): one train call per command, stored runs left out
    assert [len(p) for p in fake.trained] == [2, 3]


def test_interrupt_keeps_finished_runs(tmp_path, capsys, fake, monkeypatch):
    real = fake.train

    def interrupted(specs, device="cpu", progress=None):
        yield next(real(specs[:1], device, progress))
        raise KeyboardInterrupt

    monkeypatch.setattr(fake, "train", interrupted)
    code, _, err = train(tmp_path, capsys, "--seeds", "0-2", "--episodes", "2")
    assert code == 130 and "1 of 3 new runs are stored" in err
    assert len(list(tmp_path.glob("*.json"))) == 1


def fake_pipeline(monkeypatch, flag: str, default, record=lambda args: args) -> list:
    """Stand in for mtsearch.experiments.reproduce with one flag; returns the list of what
    its main() was called with."""
    import mtsearch.experiments

    calls = []
    module = types.ModuleType("mtsearch.experiments.reproduce")
    module.add_arguments = lambda p: p.add_argument(flag, default=default)
    module.main = lambda args: calls.append(record(args)) or 0
    monkeypatch.setitem(sys.modules, "mtsearch.experiments.reproduce", module)
    monkeypatch.setattr(mtsearch.experiments, "reproduce", module, raising=False)
    return calls


def test_reproduce_delegates_to_the_pipeline(monkeypatch, capsys):
    calls = fake_pipeline(monkeypatch, "--profile", "paper", record=lambda args: args.profile)
    code, _, _ = run_main(["reproduce", "--profile", "quick"], capsys)
    assert code == 0 and calls == ["quick"]


def test_no_command_prints_help(capsys):
    code, out, _ = run_main([], capsys)
    assert code == 2 and "train" in out and "show" in out


def test_module_entry_point_reports_bad_flags_without_traceback(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "mtsearch", "train", "--omega2", "2", "--runs-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    assert "argument --omega2: 2.0 is invalid" in out.stderr and "Traceback" not in out.stderr


def test_train_help_imports_no_trainer():
    """The flags of an algorithm come from its config module alone (mtsearch.algos.configs)."""
    script = (
        "import sys\n"
        "from mtsearch.cli import main\n"
        "try:\n"
        "    main(['train', '--algo', 'qmix', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "loaded = {'torch', 'mtsearch.algos.population', 'mtsearch.algos.marl.qmix'}\n"
        "print(sorted(loaded & set(sys.modules)), file=sys.stderr)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and "--mixing-embed-dim" in out.stdout, out.stderr
    assert out.stderr.strip() == "[]"


@pytest.mark.slow
def test_real_training_end_to_end_then_skip(tmp_path):
    argv = [sys.executable, "-m", "mtsearch", "train", "--algo", "reinforce-ap"]
    argv += ["--episodes", "4", "--max-steps", "20", "--checkpoints", "2", "--final-episodes", "2"]
    argv += ["--n-targets", "3", "--seeds", "0-1", "--runs-dir", str(tmp_path)]
    first = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    results = list(RunStore(tmp_path).iter_results())
    assert sorted(r.spec.seed for r in results) == [0, 1]
    for r in results:
        assert r.metrics["paper"]["n_episodes"] == 2 and r.metrics["final"]["n_episodes"] == 2
        assert len(r.curves["reward"]) == 4 and r.weights
    second = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0 and second.stdout.count("skip reinforce-ap-") == 2
    assert "reinforce-ap (3x3, distributed): 2 runs, 1 config" in second.stdout
    assert re.search(r"^-\s+0-1\s+paper\s", second.stdout, re.M)
    # two worker processes (the pipeline's executor) give the same runs, names and numbers
    argv[argv.index("--runs-dir") + 1] = str(tmp_path / "pool")
    pool = subprocess.run(argv + ["--workers", "2"], cwd=ROOT, capture_output=True, text=True)
    assert pool.returncode == 0, pool.stderr
    by_name = {r.spec.name: r for r in results}
    for r in RunStore(tmp_path / "pool").iter_results():
        for key in ("targets_found", "reward", "length"):
            np.testing.assert_array_equal(r.curves[key], by_name[r.spec.name].curves[key])
    assert len(by_name) == 2 and len(list((tmp_path / "pool").glob("*.json"))) == 2


def test_env_flag_rejects_games_for_search_only_algorithms(tmp_path, capsys, fake):
    code, _, err = train(tmp_path, capsys, "--env", "two-step")
    assert code == 2 and "argument --env: fake runs only on 'search'" in err
    code, _, err = train(tmp_path, capsys, "--env", "chess")
    assert code == 2 and "argument --env: invalid choice: 'chess'" in err


@pytest.mark.slow
def test_env_flag_trains_qmix_on_the_two_step_game(tmp_path):
    argv = [sys.executable, "-m", "mtsearch", "train", "--algo", "qmix", "--env", "two-step"]
    argv += ["--episodes", "8", "--checkpoints", "2", "--final-episodes", "2"]
    argv += ["--runs-dir", str(tmp_path)]
    out = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    (result,) = RunStore(tmp_path).iter_results()
    assert result.spec.algo_config["game"] == "two-step"
    bad = subprocess.run(
        argv + ["--game", "matrix-qtran"], cwd=ROOT, capture_output=True, text=True
    )
    assert bad.returncode == 2 and "contradicts --game 'matrix-qtran'" in bad.stderr


@pytest.mark.parametrize(
    "cuda, count, device, message",
    [
        (True, 2, "cuda:7", r"'cuda:7' is invalid: allowed cpu, cuda, cuda:0, cuda:1"),
        (False, 0, "cuda:7", r"'cuda:7' is invalid: no CUDA device here; allowed cpu"),
        (False, 0, "cuda", r"'cuda' is invalid: no CUDA device here; allowed cpu"),
        (True, 1, "gpu", r"'gpu' is invalid: allowed cpu, cuda, cuda:0"),
        (True, 1, "mps", r"'mps' is invalid: allowed cpu, cuda, cuda:0"),
    ],
)
def test_unusable_device_is_one_line_before_any_work(
    tmp_path, capsys, fake, monkeypatch, cuda, count, device, message
):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: count)
    code, _, err = train(tmp_path, capsys, "--device", device)
    assert code == 2 and "Traceback" not in err
    assert re.search("mtsearch train: error: argument --device: " + message, err), err
    assert fake.trained == [] and not list(tmp_path.iterdir())


def test_usable_devices_pass(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert [cli.checks.device(d) for d in ("cpu", "cuda", "cuda:1")] == ["cpu", "cuda", "cuda:1"]


def closed_loopback_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_one_line_within_seconds(tmp_path, capsys, fake):
    address = f"tcp://127.0.0.1:{closed_loopback_port()}"
    t0 = time.perf_counter()
    code, _, err = train(tmp_path, capsys, "--scheduler", address, "--episodes", "2")
    assert time.perf_counter() - t0 < 10
    assert code == 2 and "Traceback" not in err and fake.trained == []
    assert f"argument --scheduler: {address} is unreachable (tried 127.0.0.1:" in err, err


def test_scheduler_from_the_environment_is_named_as_such(tmp_path, capsys, fake, monkeypatch):
    monkeypatch.setenv("MTSEARCH_SCHEDULER", f"tcp://127.0.0.1:{closed_loopback_port()}")
    code, _, err = train(tmp_path, capsys, "--episodes", "2")
    assert code == 2 and "argument $MTSEARCH_SCHEDULER: tcp://127.0.0.1:" in err
    monkeypatch.setenv("MTSEARCH_SCHEDULER", "localhost:8786")
    code, _, err = train(tmp_path, capsys, "--episodes", "2")
    assert code == 2 and "argument $MTSEARCH_SCHEDULER: 'localhost:8786' is invalid" in err
    assert "Traceback" not in err and fake.trained == []


def test_malformed_scheduler_is_an_argparse_error(tmp_path, capsys, fake):
    code, _, err = train(tmp_path, capsys, "--scheduler", "localhost:8786")
    assert code == 2 and "argument --scheduler: 'localhost:8786' is invalid: allowed" in err
    code, _, err = train(tmp_path, capsys, "--scheduler", "tcp://127.0.0.1:port")
    assert code == 2 and "argument --scheduler: tcp://127.0.0.1:port is unreachable" in err


def test_listening_scheduler_passes_the_check(capsys):
    parser = cli.build_parser()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        cli.checks.check_scheduler(parser, f"tcp://127.0.0.1:{s.getsockname()[1]}")


def test_reproduce_checks_its_scheduler_before_the_pipeline(monkeypatch, capsys):
    calls = fake_pipeline(monkeypatch, "--scheduler", None)
    address = f"tcp://127.0.0.1:{closed_loopback_port()}"
    code, _, err = run_main(["reproduce", "--scheduler", address], capsys)
    assert code == 2 and f"argument --scheduler: {address} is unreachable" in err
    assert calls == []


@pytest.mark.parametrize("where", ["under-a-file", "a-file"])
def test_runs_dir_that_is_no_folder_stops_before_training(tmp_path, capsys, fake, where):
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file")
    runs = blocker / "runs" if where == "under-a-file" else blocker
    code, _, err = run_main(["train", "--algo", "fake", "--runs-dir", str(runs)], capsys)
    assert code == 2 and "Traceback" not in err and fake.trained == []
    assert f"argument --runs-dir: {runs} is not a writable folder" in err, err


def test_read_only_runs_dir_stops_before_training(tmp_path, capsys, fake):
    runs = tmp_path / "runs"
    runs.mkdir()
    runs.chmod(0o555)
    try:
        if os.access(runs, os.W_OK):
            pytest.skip("this user (root) writes to read-only folders")
        code, _, err = run_main(["train", "--algo", "fake", "--runs-dir", str(runs)], capsys)
    finally:
        runs.chmod(0o755)
    assert code == 2 and f"argument --runs-dir: {runs} is not a writable folder" in err
    assert fake.trained == []


def test_runs_dir_is_created_and_left_without_probe_files(tmp_path, capsys, fake):
    runs = tmp_path / "new" / "runs"
    code, _, err = train(tmp_path, capsys, "--runs-dir", str(runs), "--episodes", "2")
    assert code == 0, err
    assert [p.suffix for p in sorted(runs.iterdir())] == [".json", ".npz"]


def test_reproduce_checks_its_results_dir_before_the_pipeline(tmp_path, monkeypatch, capsys):
    calls = fake_pipeline(monkeypatch, "--results-dir", None)
    (tmp_path / "blocker").write_text("a regular file")
    results = tmp_path / "blocker" / "results"
    code, _, err = run_main(["reproduce", "--results-dir", str(results)], capsys)
    assert code == 2 and f"argument --results-dir: {results} is not a writable folder" in err
    assert calls == []


@dataclasses.dataclass(frozen=True)
class CoupledConfig(FakeConfig):
    """Like reinforce-ap: checkpoints must fit in episodes + 1."""

    checkpoints: int = 11

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("CoupledConfig", "checkpoints", self.checkpoints, 2, self.episodes + 1)


@pytest.fixture
def coupled(monkeypatch):
    algo = FakeAlgorithm("coupled")
    algo.config_cls = CoupledConfig
    return install(monkeypatch, {"coupled": algo})["coupled"]


def test_default_made_invalid_by_a_set_flag_names_what_to_change(tmp_path, capsys, coupled):
    argv = ["train", "--algo", "coupled", "--runs-dir", str(tmp_path), "--episodes", "5"]
    code, _, err = run_main(argv, capsys)
    assert code == 2 and coupled.trained == []
    assert "error: --episodes 5 needs --checkpoints at most 6 (default 11)" in err, err
    code, _, err = run_main([*argv, "--checkpoints", "9"], capsys)
    assert code == 2 and "argument --checkpoints: 9 is invalid: allowed an integer in [2, 6]" in err


def test_reinforce_episodes_flag_alone_says_to_lower_checkpoints(tmp_path, capsys):
    argv = ["train", "--episodes", "5", "--runs-dir", str(tmp_path)]
    code, _, err = run_main(argv, capsys)
    assert code == 2 and "--episodes 5 needs --checkpoints at most 6 (default 51)" in err, err


def test_needs_phrases_the_bound_the_default_missed():
    assert cli.flags._needs("an integer in [2, 6]", "51") == "at most 6"
    assert cli.flags._needs("an integer in [2, 6]", "1") == "at least 2"
    assert cli.flags._needs("an integer >= 50", "3") == "at least 50"
    assert cli.flags._needs("one of 'a', 'b'", "'c'") == "to be one of 'a', 'b'"


def help_blocks(argv, capsys, monkeypatch) -> dict[str, str]:
    """--help text as {first flag of an option: its whole entry, wrapped lines joined}."""
    monkeypatch.setenv("COLUMNS", "100")
    code, out, _ = run_main([*argv, "--help"], capsys)
    assert code == 0
    blocks: dict[str, str] = {}
    flag = None
    for line in out.splitlines():
        m = re.match(r"^  (-[-\w]+)", line)
        if m:
            flag = m.group(1)
            blocks[flag] = line
        elif flag and line.startswith("   "):
            blocks[flag] += " " + line.strip()
        else:
            flag = None
    return blocks


@pytest.mark.parametrize("argv", [["train"], ["train", "--algo", "qmix"], ["reproduce"], ["show"]])
def test_help_shows_every_default_and_every_choice(argv, capsys, monkeypatch):
    blocks = help_blocks(argv, capsys, monkeypatch)
    parser = cli.build_parser(cli.train.algo_in(argv), with_reproduce=argv[0] == "reproduce")
    sub = parser._subparsers._group_actions[0].choices[argv[0]]
    assert len(blocks) == len([a for a in sub._actions if a.option_strings]) > 1
    for flag, text in blocks.items():
        if flag != "-h":
            assert "default" in text, text
    for action in sub._actions:
        for choice in action.choices or ():
            assert str(choice) in blocks[action.option_strings[0]]


def test_help_lists_choices_the_configs_check(capsys, monkeypatch):
    blocks = help_blocks(["train"], capsys, monkeypatch)
    assert "default results/runs" in blocks["--runs-dir"]
    assert "default 0" in blocks["--seeds"] and "default cpu" in blocks["--device"]
    assert re.search(
        r"one of preference, sample, greedy; default preference", blocks["--selection"]
    )
    qmix = help_blocks(["train", "--algo", "qmix"], capsys, monkeypatch)
    assert "one of search, two-step, matrix-qtran; default search" in qmix["--game"]
    assert "{search,two-step,matrix-qtran}" in qmix["--game"]


@pytest.fixture
def two_algos(monkeypatch):
    return install(monkeypatch, {"fake": FakeAlgorithm("fake"), "other": FakeAlgorithm("other")})


def store_two_algos(tmp_path, capsys) -> int:
    """fake: two configs (omega2 0.8 and 0.95), 3 runs; other: one config, 2 runs."""
    base = ["--runs-dir", str(tmp_path), "--episodes", "5", "--n-targets", "4"]
    run_main(["train", "--algo", "fake", "--seeds", "0-1", *base], capsys)
    run_main(["train", "--algo", "fake", "--seeds", "0", "--omega2", "0.8", *base], capsys)
    run_main(["train", "--algo", "other", "--seeds", "3,5", *base, "--layers", "1,2,3"], capsys)
    return 5


def test_show_groups_by_algorithm_with_only_the_differing_fields(tmp_path, capsys, two_algos):
    store_two_algos(tmp_path, capsys)
    code, out, err = run_main(["show", str(tmp_path)], capsys)
    assert code == 0, err
    assert max(len(line) for line in out.splitlines()) <= 100
    fake, other = out.split("\n\n")[:2]
    assert fake.startswith("fake ") and "3 runs, 2 configs" in fake.splitlines()[0]
    assert other.startswith("other ") and "2 runs, 1 config" in other.splitlines()[0]
    rows = [line.split() for line in fake.splitlines() if " paper " in line]
    assert [r[:3] for r in rows] == [["omega2=0.8", "0", "paper"], ["omega2=0.95", "0-1", "paper"]]
    assert rows[0][3] == "20.00"  # succ%: one success in five episodes per seed
    assert "omega2" not in other and "layers" not in other and "None" not in out
    assert "3,5" in other and "episodes" not in fake + other


def test_show_explains_every_metric_column(tmp_path, capsys, two_algos):
    store_two_algos(tmp_path, capsys)
    _, out, _ = run_main(["show", str(tmp_path)], capsys)
    legend = out.split("\n\n")[-1]
    for column in ("succ%", "avg_tgt", "avg_rew", "t_disc", "t_steps", "t_ms", "rate%", "J*"):
        assert re.search(rf"^{re.escape(column)}\s+\w", legend, re.M), column
    assert "paper" in legend and "final" in legend


@pytest.mark.parametrize("width", [40, 60, 80, 100, 140])
def test_show_table_fits_the_width(tmp_path, capsys, two_algos, width):
    store_two_algos(tmp_path, capsys)
    results = list(RunStore(tmp_path).iter_results())
    text = cli.table.format_table(results, width=width)
    assert max(len(line) for line in text.splitlines()) <= width
    for column in ("succ%", "J*", "t_ms"):
        assert column in text.split("\n\n")[0]


def test_show_uses_the_terminal_width_on_a_tty(monkeypatch):
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True, raising=False)
    monkeypatch.setenv("COLUMNS", "72")
    assert cli.table.terminal_width() == 72
    monkeypatch.setattr(sys.stdout, "isatty", lambda: False, raising=False)
    assert cli.table.terminal_width() == 100


def test_show_csv_and_json_give_one_full_record_per_run(tmp_path, capsys, two_algos):
    n = store_two_algos(tmp_path, capsys)
    code, out, _ = run_main(["show", "--format", "json", str(tmp_path)], capsys)
    records = json.loads(out)
    assert code == 0 and len(records) == n
    first = records[0]
    assert {"name", "algo", "seed", "env", "algo_config", "metrics"} <= set(first)
    assert first["env"]["n_targets"] == 4 and "omega2" in first["algo_config"]
    assert isinstance(first["metrics"]["paper"]["succ"], float)
    code, out, _ = run_main(["show", "--format", "csv", str(tmp_path)], capsys)
    rows = list(csv.DictReader(io.StringIO(out)))
    assert code == 0 and len(rows) == n
    by_name = {r["name"]: r for r in rows}
    for rec in records:
        row = by_name[rec["name"]]
        assert row["seed"] == str(rec["seed"]) and row["env.n_targets"] == "4"
        assert float(row["metrics.paper.succ"]) == rec["metrics"]["paper"]["succ"]
        assert json.loads(row["algo_config.layers"]) == rec["algo_config"]["layers"]


def test_show_rejects_an_unknown_format(tmp_path, capsys):
    code, _, err = run_main(["show", "--format", "xml", str(tmp_path)], capsys)
    assert code == 2 and "argument --format: invalid choice: 'xml'" in err


def test_show_labels_agent_and_target_counts_together(tmp_path, capsys, fake):
    train(tmp_path, capsys, "--episodes", "2", "--n-targets", "4")
    train(tmp_path, capsys, "--episodes", "2", "--n-targets", "4", "--n-agents", "2")
    _, out, _ = run_main(["show", str(tmp_path)], capsys)
    assert out.startswith("fake (distributed): 2 runs, 2 configs; differing: n_agents\n")
    assert re.search(r"^2x4 +0 +paper ", out, re.M) and re.search(r"^3x4 +0 +paper ", out, re.M)


# ---- reproduce: the notebook kernel's own stderr -------------------------------------------


def test_kernel_stderr_filter_drops_only_the_known_noise():
    from mtsearch.experiments import reproduce

    read_fd, write_fd = os.pipe()
    lines = [
        "[IPKernelApp] WARNING | Kernel is running over TCP without encryption. All ...\n",
        "[IPKernelApp] ERROR | KeyboardInterrupt caught in kernel\n",
        "[IPKernelApp] ERROR | Exception in message handler:\n",
        "Traceback (most recent call last): ...\n",
    ]
    with open(write_fd, "w") as pipe:
        pipe.writelines(lines)
    out = io.StringIO()
    reproduce._forward_kernel_stderr(read_fd, out)
    assert out.getvalue() == "".join(lines[2:])


def test_notebook_run_keeps_the_kernel_quiet_but_its_errors(tmp_path, capfd):
    import nbformat

    from mtsearch.experiments import reproduce

    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("x = 1", metadata={"tags": ["parameters"]}),
        nbformat.v4.new_code_cell("import os\nos.write(2, b'kernel says %d\\n' % x)"),
    ]
    nb.metadata["kernelspec"] = {"name": "python3", "language": "python", "display_name": "py"}
    src = tmp_path / "in.ipynb"
    nbformat.write(nb, src)
    reproduce.run_papermill(src, tmp_path / "out.ipynb", {"x": 7}, tmp_path)
    err = capfd.readouterr().err
    assert "without encryption" not in err and "KeyboardInterrupt" not in err
    assert "kernel says 7" in err or "kernel says 7" in (tmp_path / "out.ipynb").read_text()


def test_train_reports_the_warm_up_before_the_training_bar(tmp_path, capsys, fake, monkeypatch):
    real = fake.train

    def slow_first_call(specs, device="cpu", progress=None):
        time.sleep(0.2)  # numba compiling on the first call
        yield from real(specs, device, progress)

    monkeypatch.setattr(fake, "train", slow_first_call)
    code, _, err = train(tmp_path, capsys, "--seeds", "0-1", "--episodes", "5")
    assert code == 0, err
    start = err.index("warm-up: compiling kernels")
    done = re.search(r"warm-up: done in (\d+\.\d) s", err)
    assert done and float(done.group(1)) >= 0.2
    assert start < done.start() < err.index("10/10")


def test_progress_without_warm_up_starts_the_bar_at_once(capsys):
    from mtsearch.experiments.executor import TrainingProgress

    progress = TrainingProgress(4, warm_up=False)
    progress.begin()
    progress(1)
    progress.grow(2)
    progress(5)
    progress.close()
    err = capsys.readouterr().err
    assert "warm-up" not in err and "6/6" in err


def test_reproduce_device_needs_a_gpu_this_machine_has(monkeypatch, capsys):
    import torch

    calls = fake_pipeline(monkeypatch, "--device", "cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    code, _, err = run_main(["reproduce", "--device", "cuda:7"], capsys)
    assert code == 2 and "argument --device: 'cuda:7' is invalid: allowed cpu, cuda, cuda:0" in err
    assert calls == []
    assert run_main(["reproduce", "--device", "cuda:0"], capsys)[0] == 0 and len(calls) == 1


def test_diverging_run_is_one_error_line_and_keeps_its_state(tmp_path, capsys, monkeypatch):
    from mtsearch.algos import reinforce

    original, calls = reinforce.discounted_returns, []

    def poisoned(rewards, lengths, gamma, out):
        original(rewards, lengths, gamma, out)
        calls.append(1)
        if len(calls) == 4:
            out[:] = np.inf  # the returns of an overflowing run

    monkeypatch.setattr(reinforce, "discounted_returns", poisoned)
    argv = ["train", "--algo", "reinforce-ap", "--runs-dir", str(tmp_path), "--episodes", "6"]
    argv += ["--max-steps", "30"]
    code, _, err = run_main([*argv, "--checkpoints", "2", "--final-episodes", "1"], capsys)
    assert code == 1
    (line,) = [ln for ln in err.splitlines() if "error" in ln]
    assert "diverged at training episode 3" in line and "last finite norm" in line
    assert "Traceback" not in err and not list(tmp_path.glob("*.json"))
