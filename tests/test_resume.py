"""A killed driver (issue 13, part 3): checkpoints with the replay buffer, a SIGKILLed
training process resumed in the same few-shot phase, and a resumed run that goes on
exactly as the uninterrupted one. The runs are `tests/resume_driver.py` in subprocesses:
a fresh process per run, as after a real crash."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rllib_roma.envs.registry import make_env

from rllib_roma.algorithms.roma.data.joint_replay_buffer import JointReplayBuffer

DRIVER = Path(__file__).resolve().parent / "resume_driver.py"


def run_driver(out, *args, timeout=300):
    done = subprocess.run([sys.executable, str(DRIVER), str(out), *map(str, args)],
                          timeout=timeout, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    assert done.returncode == 0, f"driver {args} exited {done.returncode}:\n" \
                                 f"{done.stderr[-4000:]}"
    return read_log(out)


def read_log(out) -> list[dict]:
    path = Path(out) / "log.jsonl"
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    return [json.loads(line) for line in lines if line.endswith("}")]


def test_sigkilled_driver_resumes_in_the_same_phase_and_learns_at_once(tmp_path):
    """SIGKILL during a few-shot phase; the last checkpoint restores phase, budget, frozen
    set, roster and replay, and the first iteration after it updates the learner. Without
    ``checkpoint_replay`` the same restore has an empty replay and cannot learn yet."""
    proc = subprocess.Popen([sys.executable, str(DRIVER), str(tmp_path / "run"),
                             "--iterations", "200", "--checkpoint-every"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 240
        while time.time() < deadline:
            log = read_log(tmp_path / "run")
            if sum(line["phase"] == "few_shot" for line in log) >= 3:
                break
            assert proc.poll() is None, "the training process ended before the test killed it"
            time.sleep(0.5)
        else:
            pytest.fail("no few-shot phase within 240 s")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    saved = [line for line in read_log(tmp_path / "run") if line["checkpoint"]][-1]
    assert saved["phase"] == "few_shot" and saved["few_shot_episodes_left"] > 0
    assert saved["checkpoint_replay_mb"] > 0

    resumed = run_driver(tmp_path / "resumed", "--restore", saved["checkpoint"],
                         "--iterations", "1")
    restored, first = resumed
    for key in ("phase", "few_shot_episodes_left", "frozen", "members", "episodes",
                "replay_rows"):
        assert restored[key] == saved[key], key
    assert restored["frozen"] == ["__shared__", "green_0", "red_0"]
    assert first["critic_updates"] == restored["critic_updates"] + 1
    # 4 training episodes and the check's 4 (`few_shot_check_episodes`): both count
    assert first["few_shot_episodes_left"] == saved["few_shot_episodes_left"] - 4 - 4


def test_without_checkpoint_replay_a_restored_run_starts_from_an_empty_replay(tmp_path):
    run = run_driver(tmp_path / "run", "--iterations", "6", "--checkpoint-at", "6",
                     "--no-checkpoint-replay")
    assert run[-1]["phase"] == "few_shot" and run[-1]["checkpoint_replay_mb"] is None
    restored, first = run_driver(tmp_path / "resumed", "--restore", run[-1]["checkpoint"],
                                 "--iterations", "1")
    assert restored["replay_rows"] == 0 and restored["phase"] == "few_shot"
    assert first["critic_updates"] == restored["critic_updates"]   # 100 rows < 300


def test_a_resumed_run_goes_on_exactly_as_the_uninterrupted_one(tmp_path):
    """Seeded, ``num_env_runners=0``: checkpoint at iteration 8 (few-shot phase), resume
    in a fresh process; the next 4 iterations (4 critic + 2 policy updates) give the same
    losses and bitwise the same weights as iterations 9-12 of the uninterrupted run."""
    full = run_driver(tmp_path / "full", "--iterations", "12", "--checkpoint-at", "8")
    assert full[7]["phase"] == "few_shot" and full[7]["checkpoint"]
    resumed = run_driver(tmp_path / "resumed", "--restore", full[7]["checkpoint"],
                         "--iterations", "4")
    for a, b in zip(full[8:], resumed[1:], strict=True):
        assert a["iteration"] == b["iteration"]
        assert a["critic_loss"] == b["critic_loss"]
    wa, wb = np.load(tmp_path / "full" / "weights.npz"), np.load(
        tmp_path / "resumed" / "weights.npz")
    assert sorted(wa.files) == sorted(wb.files)
    assert [k for k in wa.files if not np.array_equal(wa[k], wb[k])] == []     # bitwise
    # And the check can fail: the run moved its weights in those 4 iterations.
    at_8 = run_driver(tmp_path / "at8", "--restore", full[7]["checkpoint"], "--iterations", "0")
    assert at_8[0]["iteration"] == "restored"
    w8 = np.load(tmp_path / "at8" / "weights.npz")
    assert max(float(np.abs(wa[k].astype(float) - w8[k].astype(float)).max())
               for k in wa.files) > 1e-4


def _rows(rng, n):
    return [{"slots": np.array([0, 2]), "obs_tokens": rng.normal(size=(2, 8, 5)).astype(
                 np.float32), "obs_mask": np.ones((2, 8), bool),
             "next_tokens": rng.normal(size=(2, 8, 5)).astype(np.float32),
             "next_mask": np.ones((2, 8), bool), "actions": np.array([1, 2]),
             "rewards": rng.normal(size=2).astype(np.float32),
             "terminated": np.zeros(2, bool), "next_present": np.ones(2, bool)}
            for _ in range(n)]


@pytest.mark.parametrize("rows", [0, 700, 2500])          # empty, growing, wrapped ring
def test_replay_bytes_restore_rows_and_sampling_state(rows):
    rng = np.random.default_rng(0)
    buf = JointReplayBuffer(2000, 4, 8, 5, seed=1)
    buf.add_rows(_rows(rng, rows))
    copy = JointReplayBuffer(2000, 4, 8, 5, seed=99)
    copy.load_bytes(buf.to_bytes())
    assert len(copy) == len(buf) == min(rows, 2000)
    more = _rows(rng, 30)
    buf.add_rows(more)
    copy.add_rows(more)
    a, b = buf.sample(64), copy.sample(64)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_replay_bytes_of_another_shape_are_refused():
    buf = JointReplayBuffer(2000, 4, 8, 5)
    with pytest.raises(ValueError, match=r"capacity, agent slots, tokens, token dim "
                                         r"\(2000, 4, 8, 5\); this algorithm's replay has "
                                         r"\(1000, 4, 8, 5\)"):
        JointReplayBuffer(1000, 4, 8, 5).load_bytes(buf.to_bytes())


@pytest.mark.parametrize("finished", [True, False])
def test_env_resume_state_gives_a_copy_the_next_episode_or_the_running_ones_start(finished):
    def make():
        return make_env("finding_home", num_green=2, num_red=1)

    env = make()
    env.reset(seed=5)
    steps = env.max_cycles if finished else 3
    for _ in range(steps):
        env.step({a: 1 for a in env.agents})
    state = env.resume_state()
    start_of_running = env.state().copy()
    copy = make()
    copy.resume_from(state)
    copy.reset(seed=123)                       # the seed is overridden by the state
    if finished:
        env.reset()
        assert np.array_equal(copy.state(), env.state())
        assert copy._episode == env._episode == 1
    else:
        assert copy._episode == env._episode == 0
        assert not np.array_equal(copy.state(), start_of_running)   # it was 3 steps in
        fresh = make()
        fresh.reset(seed=5)
        assert np.array_equal(copy.state(), fresh.state())          # the episode's start


def test_a_resume_in_the_middle_of_a_start_search_gives_the_same_decision(tmp_path):
    """Checkpoint while the newcomer's start search is between options (one block played,
    two to go), resume in a fresh process: the same returns per option, the same choice, and
    bitwise the same weights as the uninterrupted run."""
    full = run_driver(tmp_path / "full", "--search", "--iterations", "10",
                      "--checkpoint-at", "5")
    mid = full[4]
    assert mid["checkpoint"] and mid["search"] is not None
    assert mid["search"]["design"] == "parallel" and len(mid["search"]["blocks"]) == 1
    assert mid["search"]["agents"] == ["green_1"]                # still undecided
    resumed = run_driver(tmp_path / "resumed", "--restore", mid["checkpoint"],
                         "--iterations", "5")
    assert resumed[0]["search"] == mid["search"]                 # the books came back
    decided = full[-1]["init_search"]
    assert decided and decided[0]["chosen"] == {"green_1": decided[0]["chosen"]["green_1"]}
    assert resumed[-1]["init_search"] == decided                 # same returns, same choice
    wa, wb = np.load(tmp_path / "full" / "weights.npz"), np.load(
        tmp_path / "resumed" / "weights.npz")
    assert [k for k in wa.files if not np.array_equal(wa[k], wb[k])] == []
