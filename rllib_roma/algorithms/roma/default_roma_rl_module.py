"""Framework-agnostic part of RoMA's module setup: ids, env introspection, the spec.

`roma_module_spec` builds the `MultiRLModuleSpec`: a ``__shared__`` module plus one module
per agent id (module id == agent id == env slot). The model config every module gets is
derived from the env's declared entity tokens (`rllib_roma.entity_tokens`: token layout,
slots, agent types) and the `RoMAConfig` sizes.
"""

from __future__ import annotations

import gymnasium as gym
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from rllib_roma.entity_tokens import read_spec

#: Module id of the module that owns every shared layer; never mapped to an agent.
SHARED_MODULE_ID = "__shared__"


def map_agent_to_own_module(agent_id, episode=None, **kwargs):
    """RoMA's policy mapping: every agent acts with its own module (id == agent id)."""
    return agent_id


def check_entity_token_space(space, agent_id) -> tuple[int, int]:
    """(T, F) of an entity-token observation space, or one clear error."""
    ok = (isinstance(space, gym.spaces.Dict) and set(space.spaces) == {"tokens", "mask"}
          and len(space["tokens"].shape) == 2 and space["mask"].shape == space["tokens"].shape[:1])
    if not ok:
        raise ValueError(
            f"observation space of agent {agent_id!r} is {space}; RoMA needs entity tokens: "
            "Dict(tokens=Box(T, F), mask=Box(T,)) with one token per agent slot (in "
            "possible_agents order) followed by the landmarks, as the rllib_roma envs give"
        )
    return space["tokens"].shape


def env_model_config(env) -> dict:
    """What the networks must know of the env: token layout, slots, types, actions."""
    possible = list(env.possible_agents)
    shapes = {check_entity_token_space(env.observation_spaces[a], a) for a in possible}
    if len(shapes) != 1:
        raise ValueError(f"all agent slots need the same token shape, got {sorted(shapes)}")
    (T, Fdim), = shapes
    act_spaces = {a: env.action_spaces[a] for a in possible}
    bad = [a for a, s in act_spaces.items() if not isinstance(s, gym.spaces.Discrete)]
    if bad:
        raise ValueError(
            f"action space of {bad[0]!r} is {act_spaces[bad[0]]}; RoMA's MATD3 learner here "
            "supports Discrete actions (create the env with continuous_actions=False)")
    n_actions = {s.n for s in act_spaces.values()}
    if len(n_actions) != 1:
        raise ValueError(f"all agent slots need the same number of actions, got {n_actions}")
    if len(possible) > T:
        raise ValueError(f"{len(possible)} agent slots but only {T} tokens per observation")
    spec = read_spec(env)                     # the env's declared entity-token contract
    types = spec.types()
    return {
        "token_dim": int(Fdim),
        "num_tokens": int(T),
        "num_agent_slots": len(possible),
        "num_actions": int(n_actions.pop()),
        "slot_index": {a: i for i, a in enumerate(possible)},
        "agent_types": types,
        "slot_types": [types.index(spec.agent_types[a]) for a in possible],
        # Token feature that flags the observer's own token.
        "is_self_feature": spec.self_feature,
    }


def roma_module_classes():
    """RoMA's (shared, agent, multi) module classes; a baseline's config names its own."""
    from rllib_roma.algorithms.roma.torch.default_roma_torch_rl_module import (
        RoMAAgentModule,
        RoMAMultiRLModule,
        RoMASharedModule,
    )

    return RoMASharedModule, RoMAAgentModule, RoMAMultiRLModule


def roma_module_spec(model_config: dict, agent_ids, observation_space, action_space,
                     inference_only: bool, classes=None) -> MultiRLModuleSpec:
    """``classes``: (shared, agent, multi) module classes (default: RoMA's)."""
    shared_cls, agent_cls, multi_cls = classes or roma_module_classes()

    def spec(cls):
        return RLModuleSpec(module_class=cls, observation_space=observation_space,
                            action_space=action_space, model_config=dict(model_config),
                            inference_only=inference_only)

    specs = {SHARED_MODULE_ID: spec(shared_cls)}
    for aid in agent_ids:
        if aid not in model_config["slot_index"]:
            raise ValueError(f"agent id {aid!r} is not a slot of the env; allowed: "
                             f"{list(model_config['slot_index'])}")
        specs[aid] = spec(agent_cls)
    return MultiRLModuleSpec(multi_rl_module_class=multi_cls, rl_module_specs=specs,
                             inference_only=inference_only)



def agent_module_spec(model_config: dict, env, inference_only: bool,
                      module_class=None) -> RLModuleSpec:
    """The spec of one agent's module, for `Algorithm.add_module` at runtime.

    ``inference_only=True``: the env runners build it from this spec as is (RLlib sets it
    False on the learners' copy, `core/learner/learner.py:836`); the full model config is
    given here because runtime specs do not get ``config.model_config`` merged in.
    ``module_class``: the algorithm's agent module class (default: RoMA's).
    """
    first = env.possible_agents[0]
    return RLModuleSpec(module_class=module_class or roma_module_classes()[1],
                        observation_space=env.observation_spaces[first],
                        action_space=env.action_spaces[first],
                        model_config=dict(model_config), inference_only=inference_only)
