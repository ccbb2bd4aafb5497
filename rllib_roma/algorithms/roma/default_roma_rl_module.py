"""Framework-agnostic part of RoMA's module setup: ids, env introspection, the spec.

`roma_module_spec` builds the `MultiRLModuleSpec`: a ``__shared__`` module plus one module
per agent id (module id == agent id == env slot). The model config every module gets is
derived from the env's declared entity tokens (`rllib_roma.core.entity_tokens`: token layout,
slots, agent types) and the `RoMAConfig` sizes.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from rllib_roma.core.entity_tokens import read_spec

#: Module id of the module that owns every shared layer; never mapped to an agent.
SHARED_MODULE_ID = "__shared__"
#: Module id, on env runners only, of the type-agnostic placeholder through which an agent
#: acts that the env started on its own before its module exists there (env-started
#: joins: the shared layers, a zero ID embedding, uniform selectors).
NEWCOMER_MODULE_ID = "__newcomer__"
#: Module ids that are no agent's own module.
NOT_AN_AGENT = (SHARED_MODULE_ID, NEWCOMER_MODULE_ID)


def map_agent_to_own_module(agent_id, episode=None, **kwargs):
    """RoMA's policy mapping: every agent acts with its own module (id == agent id). On
    env runners `newcomer_mapping` takes its place in each episode."""
    return agent_id


def newcomer_mapping(rl_module):
    """The policy mapping of an env runner's episodes: an agent whose module exists on
    this runner acts with it; one the env started before its module got here acts through
    the placeholder `NEWCOMER_MODULE_ID` (RLlib keeps an agent's module for the whole
    episode: `MultiAgentEpisode.module_for` caches it, `cut()` passes it on)."""
    slots = list(rl_module.cfg["slot_index"])

    def mapping(agent_id, episode=None, **kwargs):
        if agent_id in rl_module:
            return agent_id
        if agent_id not in slots:
            # Else RLlib fails inside the episode (no space for that id).
            raise ValueError(f"the env started agent {agent_id!r}, which is not a slot of "
                             f"the env; allowed: its possible_agents {slots}")
        return NEWCOMER_MODULE_ID

    return mapping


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


def check_action_spaces(spaces: dict) -> tuple[bool, int]:
    """(continuous, action width) of the slots' action spaces, or one clear error: all
    ``Discrete(n)`` with one n, or all 1-D ``Box`` of one shape with finite bounds."""
    kinds = {a: "Discrete" if isinstance(s, gym.spaces.Discrete) else
             "Box" if isinstance(s, gym.spaces.Box) else type(s).__name__
             for a, s in spaces.items()}
    other = [a for a, k in kinds.items() if k not in ("Discrete", "Box")]
    if other:
        raise ValueError(f"action space of {other[0]!r} is {spaces[other[0]]}; RoMA supports "
                         "Discrete(n) and 1-D Box action spaces")
    if len(set(kinds.values())) > 1:
        by_kind = {k: [a for a in kinds if kinds[a] == k] for k in ("Discrete", "Box")}
        raise ValueError(f"mixed action spaces: {by_kind['Discrete']} are Discrete, "
                         f"{by_kind['Box']} are Box; RoMA's agents share their candidate "
                         "blocks, so every slot needs the same kind of action space")
    if kinds and next(iter(kinds.values())) == "Discrete":
        n_actions = {s.n for s in spaces.values()}
        if len(n_actions) != 1:
            raise ValueError(f"all agent slots need the same number of actions, got "
                             f"{sorted(n_actions)}")
        return False, int(n_actions.pop())
    shapes = {a: tuple(s.shape) for a, s in spaces.items()}
    if len(set(shapes.values())) != 1 or len(next(iter(shapes.values()))) != 1:
        raise ValueError(f"Box action spaces must be 1-D and of one shape for every slot; "
                         f"got {shapes}")
    unbounded = [a for a, s in spaces.items()
                 if not (np.isfinite(s.low).all() and np.isfinite(s.high).all())]
    if unbounded:
        raise ValueError(f"action space of {unbounded[0]!r} is {spaces[unbounded[0]]}; a Box "
                         "needs finite bounds (RoMA's tanh policy is mapped onto them)")
    return True, int(next(iter(shapes.values()))[0])


def env_model_config(env) -> dict:
    """What the networks must know of the env: token layout, slots, types, actions."""
    possible = list(env.possible_agents)
    shapes = {check_entity_token_space(env.observation_spaces[a], a) for a in possible}
    if len(shapes) != 1:
        raise ValueError(f"all agent slots need the same token shape, got {sorted(shapes)}")
    (T, Fdim), = shapes
    continuous, width = check_action_spaces({a: env.action_spaces[a] for a in possible})
    if len(possible) > T:
        raise ValueError(f"{len(possible)} agent slots but only {T} tokens per observation")
    spec = read_spec(env)                     # the env's declared entity-token contract
    types = spec.types()
    box = env.action_spaces[possible[0]]
    bounds = {"action_low": box.low.tolist(), "action_high": box.high.tolist()} \
        if continuous else {}
    return {
        "token_dim": int(Fdim),
        "num_tokens": int(T),
        "num_agent_slots": len(possible),
        # Discrete(n): n (one-hot width); Box(D,): D (the policy acts in [-1, 1]^D).
        "num_actions": width,
        "continuous": continuous,
        **bounds,                     # Box: where [-1, 1] maps to (outside RLlib's runners)
        "slot_index": {a: i for i, a in enumerate(possible)},
        "agent_types": types,
        "slot_types": [types.index(spec.agent_types[a]) for a in possible],
        # Token feature that flags the observer's own token.
        "is_self_feature": spec.self_feature,
    }


def roma_module_spec(model_config: dict, agent_ids, observation_space, action_space,
                     inference_only: bool, classes,
                     newcomer_class=None) -> MultiRLModuleSpec:
    """``classes``: (shared, agent, multi) module classes, picked by the config
    (`RoMAConfig.module_classes`: this module imports no framework's module);
    ``newcomer_class``: the env runners' placeholder module (`NEWCOMER_MODULE_ID`), added
    to inference-only specs if given."""
    shared_cls, agent_cls, multi_cls = classes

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
    if inference_only and newcomer_class is not None:
        specs[NEWCOMER_MODULE_ID] = spec(newcomer_class)
    return MultiRLModuleSpec(multi_rl_module_class=multi_cls, rl_module_specs=specs,
                             inference_only=inference_only)


def agent_module_spec(model_config: dict, env, inference_only: bool,
                      module_class) -> RLModuleSpec:
    """The spec of one agent's module, for `Algorithm.add_module` at runtime.

    ``inference_only=True``: the env runners build it from this spec as is (RLlib sets it
    False on the learners' copy, `Learner.add_module`, ray 2.60); the full model config is
    given here because runtime specs do not get ``config.model_config`` merged in.
    ``module_class``: the algorithm's agent module class (`RoMAConfig.module_classes`).
    """
    first = env.possible_agents[0]
    return RLModuleSpec(module_class=module_class,
                        observation_space=env.observation_spaces[first],
                        action_space=env.action_spaces[first],
                        model_config=dict(model_config), inference_only=inference_only)
