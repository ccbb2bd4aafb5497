"""Framework-agnostic part of RoMA's learner: what RLlib's Learner must not do to us, and
the one call per roster change (`change_agents`)."""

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
        # (`Learner.should_module_be_updated`, used by `Learner.update`, ray 2.60). Our one
        # joint batch is keyed `__shared__` and every agent's loss needs it; which parameters train
        # is decided
        # by the optimizers and `requires_grad` (see the torch learner), not here.
        return True

    @override(Learner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # RoMA's loss couples all agents (one centralized critic pass); the torch learner
        # overrides `compute_losses` as a whole, so this per-module hook is never used.
        raise NotImplementedError("RoMA computes one joint loss in compute_losses")

    def share_first_learners_weights(self) -> None:
        """With several learners: every module's weights := the first learner's (the torch
        learner; a no-op with one)."""

    def change_agents(self, *, new_specs=None, start_from=(), restart=None, freeze=False,
                      trainable=None, lr=None):
        """Everything a roster change does on a learner, in one call (`roster_sync.py`).

        ``new_specs``: {agent id: module spec} to build (`Learner.add_module`: module,
        optimizers, config), started from the mean of ``start_from`` (`start_join`);
        ``restart``: {agent id: agents whose mean it starts from now} (a start search's
        option); ``freeze``: apply ``trainable`` (`set_trainable_agents`, ``lr`` for
        them). Returns (the multi-module spec if modules were added, the inference-only
        weights of every module if any weight changed), for the driver and env runners.
        """
        new_specs, restart = dict(new_specs or {}), dict(restart or {})
        for module_id, spec in new_specs.items():
            self.add_module(module_id=module_id, module_spec=spec)
        if new_specs:
            self.start_join(list(new_specs), list(start_from))
            self.share_first_learners_weights()       # random starts: one for all learners
        for module_id, source in restart.items():
            self.init_agent_modules([module_id], list(source))
        # True where a hidden embedding was shown or revealed: the runners act on it
        shown_changed = self.set_trainable_agents(trainable, lr=lr) if freeze else False
        spec = self.config.rl_module_spec if new_specs else None
        weights = self.module.get_state(inference_only=True) \
            if new_specs or restart or shown_changed else None
        return spec, weights
