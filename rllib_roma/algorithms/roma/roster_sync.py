"""Carries a `RosterChange` (`dynamic_agents.py`) to the learner(s) and the env runners.

A join is one learner call and then one call per env runner, in this order:

1. learner(s), `RoMALearner.change_agents`: build the new modules (and their optimizers),
   set their start, set the trainable (few-shot) set; it returns the multi-module spec and
   the inference-only weights of every module;
2. every env runner of the training and the evaluation group, `_change_on_runner`: add
   the new modules (built ``inference_only=True``), set those weights, and give its
   ``env_config`` and each of its live envs today's roster (`TeamParticleEnv.set_roster`).

Why not `Algorithm.add_module` (`algorithms/algorithm.py:2530`): per module it makes one
learner call, one call per runner, and a weight sync that the runners ignore for a module
they just built — a sync's state carries ``weights_seq_no`` and a runner takes only newer
ones (`env/multi_agent_env_runner.py:771`, ray-project/ray#61960). The weights here carry
no sequence number, so every runner applies them. The driver's config is changed as
`Algorithm.add_module` changes it (`policies`, `rl_module_spec`).

A runner that is down when a change goes out is skipped (RLlib's fault tolerance ignores
its error); when Ray restarts it, `sync_restarted_runners` gives it today's roster.
"""

from __future__ import annotations

from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE
from ray.rllib.policy.policy import PolicySpec

from rllib_roma.algorithms.roma.default_roma_rl_module import agent_module_spec
from rllib_roma.algorithms.roma.dynamic_agents import RosterChange


def set_env_config(config, env_config: dict) -> None:
    """Replaces a frozen config's ``env_config``, as `Algorithm.add_module` changes a
    frozen config (`algorithm.py:2605`)."""
    config._is_frozen = False
    config.env_config = env_config
    config.freeze()


def runner_groups(algo) -> list:
    """The training env runners and, if configured, the evaluation ones."""
    return [g for g in (algo.env_runner_group, getattr(algo, "eval_env_runner_group", None))
            if g is not None]


def apply_roster_change(algo, change: RosterChange) -> None:
    """``change`` on the learner(s), the driver's config and every env runner."""
    dyn = algo.dynamic_agents
    if change.members is not None or change.new_agents or change.remove_modules:
        algo.finish_in_flight_sampling()         # those episodes belong to the old roster
    weights = None
    if change.new_agents or change.restart or change.freeze:
        weights = _change_on_learners(algo, change)
    if change.members is not None:
        set_env_config(algo.config, {**algo.config.env_config, "members": change.members})
    runner_specs = {aid: _agent_spec(algo, inference_only=True) for aid in change.new_agents}
    if runner_specs or weights is not None or change.members is not None:
        for group in runner_groups(algo):
            group.foreach_env_runner(
                lambda runner, _m=runner_specs, _w=weights, _r=change.members,
                _mid=change.mid_episode: _change_on_runner(runner, _m, _w, _r, _mid))
    for module_id in change.remove_modules:
        algo.remove_module(module_id)
        # RLlib resets the runners' ongoing episodes on `remove_module`
        # (`algorithm.py:2716`): their open chunks never finish.
        algo.drop_open_episodes()
    for event in change.events:
        dyn.log(event, algo.training_iteration)


def _agent_spec(algo, inference_only: bool):
    return agent_module_spec(algo.roma_model_config, algo.dynamic_agents.probe_env,
                             inference_only=inference_only,
                             module_class=algo.config.module_classes()[1])


def _change_on_learners(algo, change: RosterChange):
    """The one learner call; the driver's config learns the new modules as
    `Algorithm.add_module` teaches it (`algorithm.py:2598-2610`). Returns the weights."""
    specs = {aid: _agent_spec(algo, inference_only=False) for aid in change.new_agents}
    lr = algo.config.few_shot_lr
    results = algo.learner_group.foreach_learner(
        lambda lrn, _s=specs, _c=change, _lr=lr: lrn.change_agents(
            new_specs=_s, start_from=_c.start_from, restart=_c.restart, freeze=_c.freeze,
            trainable=_c.trainable, lr=_lr))
    outs = []
    for result in results:                         # RemoteCallResults, local or remote
        if not result.ok:
            raise result.get()
        outs.append(result.get())
    spec, weights = outs[0]
    if specs:
        for config in (algo.config, algo.learner_group.config):
            was_frozen = config._is_frozen
            config._is_frozen = False
            for aid in specs:
                config.policies[aid] = PolicySpec()
            config.rl_module(rl_module_spec=spec)
            if was_frozen:
                config.freeze()
    return weights


def _change_on_runner(runner, module_specs, weights, members, mid_episode) -> None:
    """The one call per env runner (runs on the runner)."""
    for module_id, spec in module_specs.items():
        runner.module.add_module(module_id, spec.build())
    if weights is not None:           # no weights_seq_no: applied for sure
        runner.set_state({COMPONENT_RL_MODULE: weights})
    if members is not None:
        set_env_config(runner.config, {**runner.config.env_config, "members": members})
        for env in live_envs(runner):
            env.set_roster(members, mid_episode=mid_episode)


def live_envs(runner) -> list:
    """Every live env of an env runner (the local runner has none when remote ones
    exist)."""
    env = getattr(runner, "env", None)
    return [sub.unwrapped for sub in getattr(env, "envs", [])] if env is not None else []


def push_weights(algo) -> None:
    """The learner's weights of every module to every env runner, applied for sure (no
    ``weights_seq_no``, see the module docstring)."""
    state = algo.learner_group.get_state(
        components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}",
        inference_only=True)[COMPONENT_LEARNER][COMPONENT_RL_MODULE]
    for group in runner_groups(algo):
        group.foreach_env_runner(
            lambda runner, _s=state: runner.set_state({COMPONENT_RL_MODULE: _s}))


def sync_restarted_runners(algo, group, runner_ids) -> None:
    """A restarted env runner: the current ``env_config`` (roster) into its config, and
    its envs rebuilt from it (Ray built them with the roster of its first start)."""
    env_config = dict(algo.config.env_config)

    def rebuild(runner, _cfg=env_config):
        set_env_config(runner.config, _cfg)
        runner.make_env()

    group.foreach_env_runner(rebuild, remote_worker_ids=list(runner_ids),
                             local_env_runner=False)
    dyn = algo.dynamic_agents
    dyn.log(dyn.event("env_runners_restored", [], "fault_tolerance",
                      runners=list(runner_ids)), algo.training_iteration)
