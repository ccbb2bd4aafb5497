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


def test_a_reproduction_run_records_the_code_it_started_on(tmp_path, monkeypatch):
    """The checkout may move on while a long run goes (another session's commit): the run
    records the commit its process loaded, not the one at its end."""
    import json
    from types import SimpleNamespace

    from benchmarks.reproduction import reproduce, reproduce_runs

    commits = iter([{"commit": "a" * 40, "dirty": False}, {"commit": "b" * 40, "dirty": False}])
    monkeypatch.setattr(reproduce, "git_info", lambda: next(commits))
    monkeypatch.setattr(reproduce, "init_worker", lambda: None)
    monkeypatch.setattr(reproduce_runs, "join_run", lambda *a: {"git_later": reproduce.git_info()})
    out = tmp_path / "run.json"
    reproduce.worker(SimpleNamespace(worker="join:few_shot", worker_size="3g3r", worker_seed=0,
                                     target=0.5, cap=100, out=str(out)))
    written = json.loads(out.read_text())
    assert written["git"]["commit"] == "a" * 40
    assert written["git_later"]["commit"] == "b" * 40


def test_a_models_parameter_hash_ignores_state_flags_and_sees_every_weight():
    """A model regenerated after the module state gained a flag has a new file hash; its
    parameters hash stays that of the same weights, and moves when any weight moves."""
    import numpy as np

    from benchmarks.lib.models import parameters_sha256

    weights = {"__shared__": {"w": np.arange(6, dtype=np.float32).reshape(2, 3),
                              "critic_update_count": 10},
               "green_0": {"policy_embedding": np.ones(4, dtype=np.float32)}}
    before = parameters_sha256(weights)
    flagged = {m: {**s, "policy_embedding_hidden": False} for m, s in weights.items()}
    flagged["__shared__"]["critic_update_count"] = 11
    assert parameters_sha256(flagged) == before
    moved = {m: {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in s.items()}
             for m, s in weights.items()}
    moved["green_0"]["policy_embedding"][3] = np.nextafter(np.float32(1), np.float32(2))
    assert parameters_sha256(moved) != before
    reshaped = {**weights, "__shared__": {**weights["__shared__"],
                                          "w": weights["__shared__"]["w"].reshape(3, 2)}}
    assert parameters_sha256(reshaped) != before
