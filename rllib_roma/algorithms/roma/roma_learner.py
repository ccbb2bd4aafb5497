"""Framework-agnostic part of RoMA's learner: what RLlib's Learner must not do to us."""

from __future__ import annotations

from ray.rllib.core.learner.learner import Learner
from ray.rllib.utils.annotations import override

CRITIC_LOSS_KEY = "critic_loss"
ACTOR_LOSS_KEY = "actor_loss"
Q_MEAN_KEY = "q_mean"
TARGET_MEAN_KEY = "td_target_mean"


class RoMALearner(Learner):
    @override(Learner)
    def should_module_be_updated(self, module_id, multi_agent_batch=None):
        # RLlib drops the batches of modules not in `policies_to_train`
        # (`core/learner/learner.py:922`, used at `:1209`). Our one joint batch is keyed
        # `__shared__` and every agent's loss needs it; which parameters train is decided
        # by the optimizers and `requires_grad` (see the torch learner), not here.
        return True

    @override(Learner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # RoMA's loss couples all agents (one centralized critic pass); the torch learner
        # overrides `compute_losses` as a whole, so this per-module hook is never used.
        raise NotImplementedError("RoMA computes one joint loss in compute_losses")
