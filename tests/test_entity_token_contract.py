"""The entity-token contract (issue 14, part 1; in progress): a third-party env declares
its tokens with `entity_token_spec()`; RoMA reads only that, and a wrong declaration is
one error naming the field."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from rllib_roma import RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import env_model_config
from rllib_roma.entity_tokens import EntityTokenSpec

SLOTS = ("scout_0", "scout_1", "hauler_0")
#: Token features: x, y, is_self (at index 2, not where the bundled envs have it).
GOOD = EntityTokenSpec(num_tokens=4, token_dim=3, self_feature=2, agent_slots=SLOTS,
                       agent_types={"scout_0": "scout", "scout_1": "scout",
                                    "hauler_0": "hauler"})


class Depot(MultiAgentEnv):
    """A small third-party env (not built on rllib_roma.envs): 3 robot slots and a depot
    token; ``spec`` is what it declares."""

    spec_to_declare = GOOD

    def __init__(self, config=None):
        super().__init__()
        self.possible_agents = list(SLOTS)
        self.agents = list(SLOTS)
        space = gym.spaces.Dict({"tokens": gym.spaces.Box(-1, 1, (4, 3), np.float32),
                                 "mask": gym.spaces.Box(0, 1, (4,), np.float32)})
        self.observation_spaces = {a: space for a in SLOTS}
        self.action_spaces = {a: gym.spaces.Discrete(5) for a in SLOTS}

    def entity_token_spec(self):
        return type(self).spec_to_declare


def declaring(spec):
    return type("DepotDeclaring", (Depot,), {"spec_to_declare": spec})


def test_roma_reads_the_declared_contract_and_nothing_else():
    mc = env_model_config(Depot())
    assert mc["is_self_feature"] == 2                  # not the bundled envs' 4
    assert mc["agent_types"] == ["scout", "hauler"]    # from the spec, not id prefixes
    assert mc["slot_types"] == [0, 0, 1] and mc["num_tokens"] == 4


@pytest.mark.parametrize("change,needle", [
    ({"self_feature": 3}, r"EntityTokenSpec.self_feature=3 is not a feature of a 3-feature "
                          r"token; allowed: 0..2"),
    ({"self_feature": -1}, r"EntityTokenSpec.self_feature=-1 is not allowed"),
    ({"agent_slots": ("scout_1", "scout_0", "hauler_0")},
     r"EntityTokenSpec.agent_slots=.* must be the env's possible_agents, in token order"),
    ({"agent_types": {"scout_0": "scout", "scout_1": "scout"}},
     r"EntityTokenSpec.agent_types must give the type of every slot and nothing else: "
     r"missing \['hauler_0'\]"),
    ({"capacity": {"scout": 3, "hauler": 1}},
     r"EntityTokenSpec.capacity=.* does not match the slots of each type"),
    ({"token_dim": 4, "self_feature": 3},
     r"EntityTokenSpec \(num_tokens, token_dim\)=\(4, 4\) but the observation space of "
     r"'scout_0' has tokens of shape \(4, 3\)"),
    ({"num_tokens": 2}, r"EntityTokenSpec.agent_slots has 3 slots but num_tokens=2"),
])
def test_a_wrong_declaration_is_one_error_naming_the_field(change, needle):
    env = declaring(dataclasses.replace(GOOD, **change))()
    with pytest.raises(ValueError, match=needle):
        env_model_config(env)


def test_an_env_that_declares_nothing_is_told_what_to_add():
    class Silent(Depot):
        entity_token_spec = None

    with pytest.raises(ValueError, match=r"env Silent does not declare its entity tokens: "
                                         r"give it \(or a wrapper\) an `entity_token_spec\(\)`"):
        RoMAConfig().environment(Silent).validate()
