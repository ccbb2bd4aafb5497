"""RLlib callbacks shipped with rllib-roma: the progress line. (RoMA's own
`DynamicAgentsCallback` lives with the algorithm,
`algorithms/roma/roster/dynamic_agents_callback.py`; it is re-exported here for older
imports.)"""

from __future__ import annotations

import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roster.dynamic_agents_callback import (  # noqa: F401
    DynamicAgentsCallback,
)


def progress_line(result: dict, members=None) -> str:
    """One line per iteration: phase, roster, return, env steps/s, critic and actor loss;
    ``members`` (the roster's agent ids) at the end."""
    er = result.get("env_runners", {})
    per_agent = er.get("agent_episode_returns_mean") or {}
    # Agents that left have no recent episodes (NaN): average over those that have.
    vals = [v for v in per_agent.values() if v is not None and np.isfinite(v)]
    ret = f"{float(np.mean(vals)):8.2f}" if vals else f"{'—':>8}"   # no episode ended yet
    steps = er.get("num_env_steps_sampled", 0) or 0
    dt = result.get("time_this_iter_s") or float("nan")
    learner = result.get("learners", {}).get(SHARED_MODULE_ID, {})

    def num(key):
        """The loss, or a dash where this iteration had no such update: before the first
        (replay still filling) or none in the window (RLlib reports its empty mean as
        NaN: no policy step, a start search running)."""
        v = learner.get(key)
        return f"{'—':>8}" if v is None or np.isnan(float(v)) else f"{float(v):8.4f}"

    dyn = result.get("dynamic_agents") or {}
    phase = {"train": "train", "few_shot": "few-shot", "fine_tune": "fine-tune"}.get(
        dyn.get("phase"), "?")
    if dyn.get("phase") == "few_shot" and dyn.get("few_shot_episodes_left"):
        phase += f" ({dyn['few_shot_episodes_left']} ep left)"
    return (f"iter {result.get('training_iteration', 0):5d} | {phase:<22} | "
            f"{dyn.get('roster', '?'):<16} | "
            f"env steps {int(er.get('num_env_steps_sampled_lifetime', 0) or 0):8d} | "
            f"return/agent {ret} | env steps/s {steps / dt:7.1f} | "
            f"critic loss {num('critic_loss')} | actor loss {num('actor_loss')}"
            + (f" | {' '.join(members)}" if members else ""))


class ProgressLine(RLlibCallback):
    """Prints `progress_line` after every training iteration (also inside Tune trials)."""

    def on_train_result(self, *, algorithm, metrics_logger=None, result, **kwargs):
        dyn = getattr(algorithm, "dynamic_agents", None)
        print(progress_line(result, dyn.members if dyn is not None else None), flush=True)
