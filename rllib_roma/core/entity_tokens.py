"""The entity-token contract: what an env (or a wrapper) declares so that RoMA can train on
it, and the one place where RoMA reads it.

An env's observations are ``Dict(tokens=Box(T, F), mask=Box(T,))`` for every agent slot.
Tokens ``0 .. S-1`` stand for the agent slots, in ``agent_slots`` order (the env's
``possible_agents``); the others are further entities (landmarks, obstacles). ``mask`` is
1 for a token that is there. The env says the rest through ``entity_token_spec()``:

.. code-block:: python

    def entity_token_spec(self) -> EntityTokenSpec:
        return EntityTokenSpec(num_tokens=T, token_dim=F, self_feature=4,
                               agent_slots=tuple(self.possible_agents),
                               agent_types={"robot_0": "robot", ...})

``validate_spec`` checks it against the env's spaces when the algorithm is built; each
violation is one ``ValueError`` naming the field. For joins and leaves the env also takes a
roster: ``set_roster(members, mid_episode=False)`` and ``env_config["members"]``
(optional: a ``members`` attribute and a fixed ``max_cycles``). The whole contract, step by
step: docs/custom_envs.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import gymnasium as gym


@dataclass(frozen=True)
class EntityTokenSpec:
    """``num_tokens`` / ``token_dim``: T and F of the observations; ``self_feature``: the
    token feature that is 1 on the observer's own token (and 0 on every other); the
    ``agent_slots`` (== ``possible_agents``, in token order); ``agent_types``: slot ->
    type (a team: agents of one type share candidate blocks); ``capacity``: type -> its
    number of slots (optional: the count of ``agent_types``)."""

    num_tokens: int
    token_dim: int
    self_feature: int
    agent_slots: tuple[str, ...]
    agent_types: Mapping[str, str]
    capacity: Mapping[str, int] | None = field(default=None)

    def types(self) -> list[str]:
        """The agent types, in order of their first slot."""
        out: list[str] = []
        for slot in self.agent_slots:
            if self.agent_types[slot] not in out:
                out.append(self.agent_types[slot])
        return out


def find_spec_provider(env):
    """The env object (itself, or what a wrapper or RLlib adapter holds) that declares
    ``entity_token_spec``; None if none does."""
    seen = set()
    while env is not None and id(env) not in seen:
        seen.add(id(env))
        if callable(getattr(type(env), "entity_token_spec", None)):
            return env
        env = getattr(env, "par_env", None) or getattr(env, "env", None) or \
            getattr(env, "unwrapped", None)
    return None


def read_spec(env) -> EntityTokenSpec:
    """The env's declared, validated spec."""
    provider = find_spec_provider(env)
    if provider is None:
        raise ValueError(
            f"env {type(env).__name__} does not declare its entity tokens: give it (or a "
            "wrapper) an `entity_token_spec()` method returning "
            "rllib_roma.core.entity_tokens.EntityTokenSpec (see docs/custom_envs.md)")
    spec = provider.entity_token_spec()
    if not isinstance(spec, EntityTokenSpec):
        raise ValueError(f"{type(provider).__name__}.entity_token_spec() returned "
                         f"{type(spec).__name__}; it must return an EntityTokenSpec")
    validate_spec(spec, env)
    return spec


def _int(name, value, low=0):
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"EntityTokenSpec.{name}={value!r} is not allowed; it must be an "
                         f"int >= {low}")


def validate_spec(spec: EntityTokenSpec, env) -> None:
    """``spec`` against the env's ``possible_agents`` and observation spaces."""
    _int("num_tokens", spec.num_tokens, 1)
    _int("token_dim", spec.token_dim, 1)
    _int("self_feature", spec.self_feature)
    if spec.self_feature >= spec.token_dim:
        raise ValueError(f"EntityTokenSpec.self_feature={spec.self_feature} is not a "
                         f"feature of a {spec.token_dim}-feature token; allowed: 0.."
                         f"{spec.token_dim - 1}")
    possible = list(getattr(env, "possible_agents", []))
    if list(spec.agent_slots) != possible:
        raise ValueError(f"EntityTokenSpec.agent_slots={list(spec.agent_slots)} must be the "
                         f"env's possible_agents, in token order: {possible}")
    if len(spec.agent_slots) > spec.num_tokens:
        raise ValueError(f"EntityTokenSpec.agent_slots has {len(spec.agent_slots)} slots but "
                         f"num_tokens={spec.num_tokens}; every slot needs its token")
    untyped = [a for a in spec.agent_slots if a not in spec.agent_types]
    extra = sorted(set(spec.agent_types) - set(spec.agent_slots))
    if untyped or extra:
        raise ValueError(f"EntityTokenSpec.agent_types must give the type of every slot and "
                         f"nothing else: missing {untyped}, not slots {extra}")
    counts = {t: sum(1 for a in spec.agent_slots if spec.agent_types[a] == t)
              for t in spec.types()}
    if spec.capacity is not None and dict(spec.capacity) != counts:
        raise ValueError(f"EntityTokenSpec.capacity={dict(spec.capacity)} does not match "
                         f"the slots of each type in agent_types: {counts}")
    want = (spec.num_tokens, spec.token_dim)
    for agent in possible:
        space = env.observation_spaces[agent]
        if not isinstance(space, gym.spaces.Dict) or "tokens" not in space.spaces:
            continue                              # the space check names this one
        if tuple(space["tokens"].shape) != want:
            raise ValueError(f"EntityTokenSpec (num_tokens, token_dim)={want} but the "
                             f"observation space of {agent!r} has tokens of shape "
                             f"{tuple(space['tokens'].shape)}")
