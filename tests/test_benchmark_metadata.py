"""Benchmark results record the code they ran on (`benchmarks.lib.metadata.git_info`)."""

import subprocess

from benchmarks.lib.metadata import git_info


def git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


def test_dirty_means_the_code_changed_not_the_results_a_benchmark_writes(tmp_path):
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "benchmarks" / "results" / "run.json").write_text("{}\n")
    git(tmp_path, "init", "-q")
    git(tmp_path, "add", ".")
    git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    assert git_info(tmp_path)["dirty"] is False
    (tmp_path / "benchmarks" / "results" / "run.json").write_text('{"runs": 1}\n')
    assert git_info(tmp_path)["dirty"] is False                  # a running benchmark's file
    (tmp_path / "code.py").write_text("x = 2\n")
    info = git_info(tmp_path)
    assert info["dirty"] is True and len(info["commit"]) == 40
