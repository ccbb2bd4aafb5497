"""The baselines' transfer on a join (paper VI.C.1), for MATD3Attention and MAAC learners.

    "when new agents join, for both MATD3 and MAAC, we create new feature encoders for all
    agents, while reusing and fixing the shared attention layers and the heads of the
    existing agents. Thus, we only train the new feature encoders and new agents' heads."

On the learner this is: every agent module's ``ENCODERS`` sub-networks are initialised
anew (online and target copies equal, their Adam state dropped); during the few-shot phase
those encoders and the joining agents' own modules train, and nothing else does
(``requires_grad`` off: the shared attention layers and the existing agents' heads). After
the phase the usual full fine-tuning follows (`RoMAConfig.dynamic_agents`).
"""

from __future__ import annotations

import torch
from torch import nn

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID


class TransferOnJoinLearner:
    """Mixin for a `RoMATorchLearner` subclass; the agent modules name their encoders in
    ``ENCODERS``."""

    def trains_in_phase(self, module_id: str, parameter_name: str, learning: set) -> bool:
        if module_id == SHARED_MODULE_ID:
            return False
        module = self.module[module_id]
        return module_id in learning or parameter_name.split(".")[0] in module.ENCODERS

    @torch.no_grad()
    def start_join(self, agent_ids, reference_ids) -> None:
        """The joining agents' modules are fresh (as built); every agent's encoders are
        built anew. ``reference_ids`` is unused: a baseline's new agent starts from scratch."""
        for module_id in self.module.keys():
            if module_id == SHARED_MODULE_ID:
                continue
            module = self.module[module_id]
            for name in module.ENCODERS:
                if hasattr(module, name):
                    self._rebuild(module_id, name)

    def _rebuild(self, module_id: str, name: str) -> None:
        module = self.module[module_id]
        encoder = getattr(module, name)
        for layer in encoder.modules():
            if isinstance(layer, nn.Linear):
                layer.reset_parameters()
        target = getattr(module, f"target_{name}", None)
        if target is not None:
            target.load_state_dict(encoder.state_dict())
        fresh = {id(p) for p in encoder.parameters()}
        for _, optimizer in self.get_optimizers_for_module(module_id):
            for p in list(optimizer.state):
                if id(p) in fresh:
                    del optimizer.state[p]          # a new encoder has no Adam history
