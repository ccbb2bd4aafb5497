"""A benchmark run stopped by SIGTERM saves itself and the same command continues it
(benchmarks/reproduction/run_checkpoint.py): the continued run's curve, episode count and
seconds go on from the stopped run's, as if it had not stopped. Fakes stand in for the
algorithm (RLlib's own checkpoint exactness is tests/test_resume.py)."""

import json
import os
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from benchmarks.reproduction import reproduce_runs, run_checkpoint


class FakeAlgo:
    """Four episodes per train(); its "checkpoint" is its episode count."""

    def __init__(self, episodes=0):
        self.dynamic_agents = SimpleNamespace(episodes=episodes, phase="few_shot")
        self.trained = 0

    def train(self):
        self.dynamic_agents.episodes += 4
        self.trained += 1

    def save_to_path(self, path):
        Path(path).mkdir(parents=True)
        (Path(path) / "episodes.json").write_text(json.dumps(self.dynamic_agents.episodes))

    @classmethod
    def from_checkpoint(cls, path):
        return cls(json.loads((Path(path) / "episodes.json").read_text()))


def rising_measure(algo):
    """Score = episodes / 100: reaches 0.5 at episode 50."""
    def measure(episodes, seed):
        score = algo.dynamic_agents.episodes / 100
        return {"newcomer_score": score, "team_score": score}
    return measure


ARGS = SimpleNamespace(eval_every=10, eval_episodes=2, confirm_episodes=2)


@pytest.fixture
def inflight(tmp_path, monkeypatch):
    monkeypatch.setattr(run_checkpoint, "INFLIGHT", tmp_path / "inflight")
    before = signal.getsignal(signal.SIGTERM)       # Ray's, when the session started Ray
    yield tmp_path / "inflight"
    signal.signal(signal.SIGTERM, before)


def run(algo, checkpoint, loop=None, target=0.5, cap=200):
    return reproduce_runs.run_to_target(algo, rising_measure(algo), "newcomer_score", target,
                                        cap, ARGS, "test", checkpoint=checkpoint, loop=loop)


def test_sigterm_saves_the_run_and_the_next_worker_continues_it(inflight):
    key = run_checkpoint.run_key("join", "matd3_attention", "8g8r", 0, 0.5, 200)
    ckpt = run_checkpoint.RunCheckpoint(key, every_minutes=None)
    algo = FakeAlgo()
    real_train = algo.train

    def train_then_term():
        real_train()
        if algo.trained == 6:                  # 24 episodes in
            os.kill(os.getpid(), signal.SIGTERM)
    algo.train = train_then_term
    with pytest.raises(SystemExit) as stopped:
        run(algo, ckpt)
    assert stopped.value.code == run_checkpoint.STOPPED_RC
    assert ckpt.exists()

    again = run_checkpoint.RunCheckpoint(key, every_minutes=None)
    assert again.exists()
    algo2, loop = again.load(FakeAlgo)
    assert algo2.dynamic_agents.episodes == 24 and loop["done"] == 24
    out = run(algo2, again, loop)
    # The curve goes on: evaluations at 0, 12, 20 before the stop, then 32, 40, 52.
    assert [p["episodes"] for p in out["curve"]] == [0, 12, 20, 32, 40, 52]
    assert out["episodes_to_target"] == 52 and out["resumed_at_episodes"] == [24]
    # the code of each stretch: the start's and the resume's (here the same checkout)
    code = reproduce_runs.git_info()
    assert out["code_per_stretch"] == [code, code]

    uninterrupted = run(FakeAlgo(), None)
    assert [p["episodes"] for p in uninterrupted["curve"]] == [0, 12, 20, 32, 40, 52]
    assert "resumed_at_episodes" not in uninterrupted and "code_per_stretch" not in uninterrupted


def test_a_run_key_names_target_and_cap_so_another_run_never_takes_it(inflight):
    a = run_checkpoint.run_key("join", "few_shot", "5g5r", 1, 0.765, 3000)
    assert a != run_checkpoint.run_key("join", "few_shot", "5g5r", 1, 0.765, 2000)
    assert a != run_checkpoint.run_key("join", "few_shot", "5g5r", 1, 0.7, 3000)
    assert a != run_checkpoint.run_key("join", "few_shot", "5g5r", 2, 0.765, 3000)


def test_a_save_killed_half_way_leaves_the_previous_checkpoint(inflight):
    ckpt = run_checkpoint.RunCheckpoint("k", every_minutes=None)
    algo = FakeAlgo(8)
    ckpt.save(algo, {"done": 8, "train_seconds": 1.0})
    # Killed between moving the old folder aside and moving the new one in:
    ckpt.dir.rename(ckpt.dir.with_name("k.old"))
    assert not ckpt.dir.exists()
    restored, loop = run_checkpoint.RunCheckpoint("k", every_minutes=None).load(FakeAlgo)
    assert restored.dynamic_agents.episodes == 8 and loop["done"] == 8


def test_periodic_saves_when_due(inflight, monkeypatch):
    ckpt = run_checkpoint.RunCheckpoint("p", every_minutes=1)
    assert not ckpt.due()
    monkeypatch.setattr(ckpt, "last_save", ckpt.last_save - 61)
    assert ckpt.due()
    ckpt.save(FakeAlgo(4), {"done": 4, "train_seconds": 0.0})
    assert not ckpt.due() and ckpt.exists()
