"""The package as a user installs it: a wheel, used from outside a checkout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import mtsearch.cli as cli

ROOT = Path(__file__).resolve().parents[2]


def test_reproduce_outside_a_checkout_is_one_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr("mtsearch.checkout.REPO_ROOT", tmp_path)
    code = cli.main(["reproduce", "--profile", "quick", "--not-a-flag"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "needs a clone of the mtsearch repository" in err
    assert not any(tmp_path.iterdir())  # no results/ begun where there is no checkout


def build_wheel(tmp_path: Path) -> Path:
    """The wheel of a copy of the sources: an in-tree build leaves build/ behind it."""
    src = tmp_path / "src"
    shutil.copytree(
        ROOT / "mtsearch", src / "mtsearch", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copy(ROOT / "pyproject.toml", src)
    wheels = tmp_path / "wheels"
    pip(sys.executable, "wheel", "--no-deps", "--no-build-isolation", "-w", wheels, src)
    (wheel,) = wheels.glob("mtsearch-*.whl")
    return wheel


def venv_over_this_environment(tmp_path: Path) -> Path:
    """A venv whose own site-packages comes first, then this one's installed dependencies.

    The .pth names this environment's site-packages as plain path lines: a folder added so
    has its own .pth files (the editable install's finder) left unread.
    """
    venv = tmp_path / "venv"
    run(sys.executable, "-m", "venv", "--without-pip", venv)
    python = venv / "bin" / "python"
    inner = run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    ours = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(inner.stdout.strip()) / "project_environment.pth").write_text("\n".join(ours) + "\n")
    return venv


def pip(python, *args) -> None:
    run(python, "-m", "pip", "--disable-pip-version-check", *args)


def run(*cmd, cwd: Path | None = None, check: bool = True) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # no checkout on the path
    out = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )
    if check:
        assert out.returncode == 0, f"{cmd}: exit {out.returncode}\n{out.stdout}\n{out.stderr}"
    return out


@pytest.mark.slow
def test_wheel_trains_and_loads_the_paper_outside_a_checkout(tmp_path):
    """What the CLI reads at run time must be in the wheel: the checkout is nowhere on the path."""
    wheel = build_wheel(tmp_path)
    venv = venv_over_this_environment(tmp_path)
    python = venv / "bin" / "python"
    pip(sys.executable, "--python", python, "install", "--no-deps", "--no-index", wheel)
    work = tmp_path / "work"
    work.mkdir()

    where = run(python, "-c", "import mtsearch; print(mtsearch.__file__)", cwd=work)
    assert Path(where.stdout.strip()).resolve().is_relative_to(venv.resolve())
    run(python, "-c", "from mtsearch.paper import load_paper; load_paper()", cwd=work)

    run(
        venv / "bin" / "mtsearch", "train", "--algo", "random", "--checkpoints", "2",
        "--final-episodes", "1", "--max-steps", "20", "--runs-dir", "runs", cwd=work,
    )  # fmt: skip
    assert list((work / "runs").glob("random-*.json"))

    repro = run(python, "-m", "mtsearch", "reproduce", "--profile", "quick", cwd=work, check=False)
    assert repro.returncode == 2 and "needs a clone" in repro.stderr
    assert not (work / "results").exists()
