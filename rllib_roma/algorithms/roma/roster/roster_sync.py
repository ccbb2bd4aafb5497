"""Carries a `RosterChange` (`dynamic_agents.py`) to the learner(s) and the env runners.

A join is one learner call and then one call per env runner, in this order:

1. learner(s), `RoMALearner.change_agents`: build the new modules (and their optimizers),
   set their start, set the trainable (few-shot) set; it returns the multi-module spec and
   the inference-only weights of every module;
2. every env runner of the training and the evaluation group, `_change_on_runner`: add
   the new modules (built ``inference_only=True``), set those weights, and give its
   ``env_config`` and each of its live envs today's roster (`TeamParticleEnv.set_roster`).

Why not `Algorithm.add_module` (ray 2.60): per module it makes one
learner call, one call per runner, and a weight sync that the runners ignore for a module
they just built — a sync's state carries ``weights_seq_no`` and a runner takes only newer
ones (`MultiAgentEnvRunner.set_state`, ray 2.60, ray-project/ray#61960). The weights here carry
no sequence number, so every runner applies them. The driver's config is changed as
`Algorithm.add_module` changes it (`policies`, `rl_module_spec`).

A runner that is down when a change goes out is skipped (RLlib's fault tolerance ignores
its error); when Ray restarts it, `sync_restarted_runners` gives it today's roster.
"""

from __future__ import annotations

from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE
from ray.rllib.policy.policy import PolicySpec

from rllib_roma.algorithms.roma.roster.dynamic_agents import RosterChange


def set_env_config(config, env_config: dict) -> None:
    """Replaces a frozen config's ``env_config``, as `Algorithm.add_module` changes a
    frozen config (`Algorithm.add_module`, ray 2.60)."""
    config._is_frozen = False
    config.env_config = env_config
    config.freeze()


def apply_to_learners(learner_group, change: RosterChange, specs: dict, lr,
                      configs) -> dict:
    """The one learner call, `RoMALearner.change_agents`; each config in ``configs`` (the
    driver's and the learner group's) learns the new modules as `Algorithm.add_module`
    teaches it (``policies``, ``rl_module_spec``; RLlib 2.60). Returns the inference-only
    weights of every module."""
    results = learner_group.foreach_learner(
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
        for config in configs:
            was_frozen = config._is_frozen
            config._is_frozen = False
            for aid in specs:
                config.policies[aid] = PolicySpec()
            config.rl_module(rl_module_spec=spec)
            if was_frozen:
                config.freeze()
    return weights


def apply_to_runners(runner_groups, module_specs: dict, weights, members,
                     mid_episode: bool, explore: bool | None = None,
                     reset_seed: int | bool | None = None) -> None:
    """The one call per env runner of every group: new modules, weights, roster, whether
    exploration is on (a parallel start search may act greedily; None: unchanged) and the
    envs' fixed reset seeds (an int: env copy k of runner w resets from
    ``reset_seed + 1000 w + k``; False: back to their own streams; None: unchanged)."""
    if not (module_specs or weights is not None or members is not None
            or explore is not None or reset_seed is not None):
        return
    for group in runner_groups:
        group.foreach_env_runner(
            lambda runner, _m=module_specs, _w=weights, _r=members,
            _mid=mid_episode, _e=explore, _s=reset_seed:
            _change_on_runner(runner, _m, _w, _r, _mid, _e, _s))


def _change_on_runner(runner, module_specs, weights, members, mid_episode,
                      explore=None, reset_seed=None) -> None:
    """The one call per env runner (runs on the runner)."""
    if explore is not None:
        runner.module.search_acts_greedily = not explore
    if reset_seed is not None:
        for k, env in enumerate(live_envs(runner)):
            if callable(getattr(env, "fix_reset_seed", None)):
                env.fix_reset_seed(None if reset_seed is False else
                                   int(reset_seed) + 1000 * runner.worker_index + k)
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


def push_weights(learner_group, runner_groups) -> None:
    """The learner's weights of every module to every env runner, applied for sure (no
    ``weights_seq_no``, see the module docstring)."""
    state = learner_group.get_state(
        components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}",
        inference_only=True)[COMPONENT_LEARNER][COMPONENT_RL_MODULE]
    for group in runner_groups:
        group.foreach_env_runner(
            lambda runner, _s=state: runner.set_state({COMPONENT_RL_MODULE: _s}))


def sync_restarted_runners(group, runner_ids, env_config: dict, explore: bool | None = None,
                           reset_seed: int | None = None) -> None:
    """A restarted env runner: ``env_config`` (today's roster) into its config, and its
    envs rebuilt from it (Ray built them with the roster of its first start); inside a
    parallel start search also the search's greedy episodes and fixed reset seeds
    (``explore``, ``reset_seed`` as in `apply_to_runners`), which a fresh runner lacks."""
    env_config = dict(env_config)

    def rebuild(runner, _cfg=env_config, _e=explore, _s=reset_seed):
        set_env_config(runner.config, _cfg)
        runner.make_env()
        _change_on_runner(runner, {}, None, None, False, _e, _s)

    group.foreach_env_runner(rebuild, remote_worker_ids=list(runner_ids),
                             local_env_runner=False)
