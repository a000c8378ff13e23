import shutil
import subprocess

import pytest

from mtsearch.version import UNKNOWN, code_version

git = shutil.which("git")


def run_git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


@pytest.mark.skipif(git is None, reason="git is not installed")
def test_commit_and_dirty_flag_of_a_checkout(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    run_git(repo, "init", "-q")
    (repo / "a.txt").write_text("one\n")
    run_git(repo, "add", "a.txt")
    run_git(
        repo, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "-m", "one"
    )
    head = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert code_version(repo) == {"commit": head, "dirty": False}
    sub = repo / "sub"
    sub.mkdir()
    (repo / "a.txt").write_text("two\n")
    assert code_version(sub) == {"commit": head, "dirty": True}


@pytest.mark.skipif(git is None, reason="git is not installed")
def test_changed_results_leave_the_code_clean(tmp_path):
    repo = tmp_path / "repo"
    (repo / "results").mkdir(parents=True)
    (repo / "a.txt").write_text("one\n")
    (repo / "results" / "timings.json").write_text("{}\n")
    run_git(repo, "init", "-q")
    run_git(repo, "add", ".")
    run_git(
        repo, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "-m", "one"
    )
    (repo / "results" / "timings.json").write_text('{"5.4": 1}\n')
    assert code_version(repo)["dirty"] is False
    assert code_version(repo / "results")["dirty"] is False
    (repo / "a.txt").write_text("two\n")
    (repo / "results" / "sub").mkdir()  # a root not asked before: code_version caches per root
    assert code_version(repo / "results" / "sub")["dirty"] is True


def test_unknown_outside_a_checkout(tmp_path):
    assert code_version(tmp_path) == {"commit": UNKNOWN, "dirty": None}


def test_default_is_this_package_checkout():
    v = code_version()
    assert set(v) == {"commit", "dirty"}
    assert v["commit"] == UNKNOWN or len(v["commit"]) == 40
