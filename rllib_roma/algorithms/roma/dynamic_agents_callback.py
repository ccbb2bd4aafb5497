"""The callback that changes the agent set of a running RoMA (the project brief's
"callback that creates new policy IDs and freezes shared weights during few-shot
phases")."""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback


class DynamicAgentsCallback(RLlibCallback):
    """Drives `RoMA`'s roster after every iteration: schedule joins/leaves that came due
    (new module ids, few-shot freeze), a start-search step, the end of a few-shot phase,
    long absences (`RoMA.update_roster`); then puts ``result["dynamic_agents"]``.

    `on_train_result` runs synchronously in the driver (`Algorithm.log_result`), where
    modules can be added and removed safely. `RoMAConfig` always keeps this callback first.
    """

    def on_train_result(self, *, algorithm, metrics_logger=None, result, **kwargs):
        if getattr(algorithm, "dynamic_agents", None) is None:
            return
        algorithm.update_roster()
        result["dynamic_agents"] = algorithm.dynamic_agents.metrics()
