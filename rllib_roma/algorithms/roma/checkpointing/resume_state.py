"""What a RoMA checkpoint keeps beyond RLlib's own state, so that a resumed run continues
where the stopped one was.

RLlib checkpoints modules, optimizers, connectors and metrics. It keeps no random state
and no env state (`EnvRunner.get_state`: connectors and module only,
`MultiAgentEnvRunner.get_state`, ray 2.60), so a resumed run draws other exploration noise,
other Gumbel samples, other replay batches and other episode starts. Kept here:

* the driver process's random states (torch, numpy, ``random``): with
  ``num_env_runners=0`` the local env runner and the local learner draw from them;
* every env runner's envs' state at their last reset (`TeamParticleEnv.resume_state`):
  a restored env replays that reset — the episode a checkpoint taken at an episode
  boundary was about to play — and each remote runner's torch state;
* the replay buffer's sampling state (its rows only with ``checkpoint_replay=True``,
  `JointReplayBuffer.to_bytes`).

What still differs after a restore: an episode that was half played at the checkpoint
(RLlib cannot checkpoint a running env; the restored env starts that reset again), and
with remote env runners the order in which their samples arrive.
"""

from __future__ import annotations

import random

import numpy as np
import torch

from rllib_roma.algorithms.roma.roster.roster_sync import live_envs


def capture(env_runner_group, replay) -> dict:
    """The random and env states of the driver process and the env runners, and the
    replay's sampling state."""
    return {"process": _process_state(),
            "runners": dict(env_runner_group.foreach_env_runner(_runner_state)),
            "replay_rng": replay.rng.bit_generator.state}


def restore(env_runner_group, replay, state: dict) -> None:
    """Applies `capture`'s state; env runners that did not exist then keep their own."""
    runners = state.get("runners", {})
    env_runner_group.foreach_env_runner(
        lambda runner, _s=runners: _set_runner_state(runner, _s.get(runner.worker_index)))
    replay.rng.bit_generator.state = state["replay_rng"]
    _set_process_state(state["process"])          # last: nothing above draws from it


def _process_state() -> dict:
    return {"torch": torch.get_rng_state().numpy().copy(), "numpy": np.random.get_state(),
            "random": random.getstate()}


def _set_process_state(state: dict) -> None:
    torch.set_rng_state(torch.from_numpy(np.asarray(state["torch"], np.uint8)))
    np.random.set_state(state["numpy"])
    random.setstate(state["random"])


def _runner_state(runner) -> tuple[int, dict]:
    """(worker index, its envs' last resets and, on a remote runner, its torch state);
    the local runner (index 0) draws from the driver's process state."""
    envs = [env.resume_state() if hasattr(env, "resume_state") else None
            for env in live_envs(runner)]
    remote = runner.worker_index > 0
    return runner.worker_index, {
        "envs": envs, "torch": torch.get_rng_state().numpy().copy() if remote else None}


def _set_runner_state(runner, state: dict | None) -> None:
    if state is None:
        return
    for env, env_state in zip(live_envs(runner), state["envs"], strict=False):
        if env_state is not None and hasattr(env, "resume_from"):
            env.resume_from(env_state)
    if state["torch"] is not None and runner.worker_index > 0:
        torch.set_rng_state(torch.from_numpy(np.asarray(state["torch"], np.uint8)))
