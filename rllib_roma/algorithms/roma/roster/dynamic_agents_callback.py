"""The callback that changes the agent set of a running RoMA (the project brief's
"callback that creates new policy IDs and freezes shared weights during few-shot
phases")."""

from __future__ import annotations

from ray.rllib.callbacks.callbacks import RLlibCallback

from rllib_roma.algorithms.roma.default_roma_rl_module import (
    NEWCOMER_MODULE_ID,
    newcomer_mapping,
)

#: Env runner metric: {agent id: steps it acted through the newcomer placeholder}.
PLACEHOLDER_STEPS_KEY = "newcomer_placeholder_steps"


class DynamicAgentsCallback(RLlibCallback):
    """Drives `RoMA`'s roster after every iteration: schedule joins/leaves that came due
    (new module ids, few-shot freeze), a start-search step, the end of a few-shot phase,
    long absences (`RoMA.update_roster`); then puts ``result["dynamic_agents"]``.

    `on_train_result` runs synchronously in the driver (`Algorithm.log_result`), where
    modules can be added and removed safely. `RoMAConfig` always keeps this callback first.
    """

    # ---- on the env runners: env-started joins
    def on_episode_created(self, *, episode, rl_module=None, **kwargs):
        """Each episode maps an agent without a module on this runner to the placeholder
        (`newcomer_mapping`), so an agent the env started on its own acts at once."""
        if rl_module is not None and NEWCOMER_MODULE_ID in rl_module:
            episode.agent_to_module_mapping_fn = newcomer_mapping(rl_module)

    def on_episode_step(self, *, episode, rl_module=None, metrics_logger=None, **kwargs):
        """Reports each agent that acts through the placeholder (and has no module here)
        to the driver, as a metric: {agent id: placeholder steps}. The driver's
        `RoMA.update_roster` gives it its module (`DynamicAgents.adopt`)."""
        if rl_module is None or metrics_logger is None or NEWCOMER_MODULE_ID not in rl_module:
            return
        for aid in episode.get_agents_that_stepped():
            if aid not in rl_module and episode.module_for(aid) == NEWCOMER_MODULE_ID:
                metrics_logger.log_value((PLACEHOLDER_STEPS_KEY, aid), 1, reduce="sum",
                                         clear_on_reduce=True)

    # ---- on the driver
    def on_train_result(self, *, algorithm, metrics_logger=None, result, **kwargs):
        if getattr(algorithm, "dynamic_agents", None) is None:
            return
        algorithm.update_roster()
        result["dynamic_agents"] = algorithm.dynamic_agents.metrics()
