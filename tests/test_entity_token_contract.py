"""The entity-token contract (issue 14, part 1): a third-party env declares its tokens with
`entity_token_spec()` (and, for joins, takes a roster with `set_roster`); RoMA reads only
that, trains on it through a join, and a wrong declaration is one error naming the
field."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from roma_helpers import TINY, local_learner

from rllib_roma import RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import env_model_config
from rllib_roma.core.entity_tokens import EntityTokenSpec

SLOTS = ("scout_0", "scout_1", "hauler_0")
#: Token features: x, y, is_self (at index 2, not where the bundled envs have it).
GOOD = EntityTokenSpec(num_tokens=4, token_dim=3, self_feature=2, agent_slots=SLOTS,
                       agent_types={"scout_0": "scout", "scout_1": "scout",
                                    "hauler_0": "hauler"})


MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], np.float32) * 0.1


class Depot(MultiAgentEnv):
    """A small third-party env (not built on rllib_roma.envs): robots on a plane drive to a
    depot (reward: minus the distance). Tokens: one per robot slot, then the depot;
    features (dx, dy, is_self) relative to the observer. ``env_config["members"]`` says
    who plays; `set_roster` changes it at the next reset — what RoMA needs for joins."""

    spec_to_declare = GOOD

    def __init__(self, config=None):
        super().__init__()
        config = dict(config or {})
        self.possible_agents = list(SLOTS)
        self.members = list(config.get("members", ["scout_0", "scout_1"]))
        self.agents = list(self.members)
        space = gym.spaces.Dict({"tokens": gym.spaces.Box(-9, 9, (4, 3), np.float32),
                                 "mask": gym.spaces.Box(0, 1, (4,), np.float32)})
        self.observation_spaces = {a: space for a in SLOTS}
        self.action_spaces = {a: gym.spaces.Discrete(5) for a in SLOTS}
        self.rng = np.random.default_rng(0)

    def entity_token_spec(self):
        return type(self).spec_to_declare

    def set_roster(self, members, mid_episode=False):
        self.members = [a for a in SLOTS if a in members]      # from the next reset on

    def _obs(self):
        out = {}
        for a in self.agents:
            tokens, mask = np.zeros((4, 3), np.float32), np.zeros(4, np.float32)
            for b in self.agents:
                i = SLOTS.index(b)
                tokens[i, :2] = self.pos[b] if b == a else self.pos[b] - self.pos[a]
                tokens[i, 2], mask[i] = float(b == a), 1.0
            tokens[3, :2], mask[3] = self.depot - self.pos[a], 1.0
            out[a] = {"tokens": tokens, "mask": mask}
        return out

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.members), 0
        self.pos = {a: self.rng.uniform(-1, 1, 2).astype(np.float32) for a in self.agents}
        self.depot = self.rng.uniform(-1, 1, 2).astype(np.float32)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        for a, act in actions.items():
            self.pos[a] = np.clip(self.pos[a] + MOVES[int(act)], -2, 2)
        obs = self._obs()
        rewards = {a: -float(np.linalg.norm(self.depot - self.pos[a])) for a in self.agents}
        done = self.t >= 25
        flags = {a: False for a in self.agents}
        return (obs, rewards, {**flags, "__all__": False},
                {**{a: done for a in self.agents}, "__all__": done}, {a: {} for a in obs})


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


def test_roma_trains_on_a_third_party_env_with_a_join(ray_session):
    algo = (RoMAConfig().environment(Depot)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(few_shot_episodes=8, new_agent_init="all_mean")
            .debugging(seed=0)).build_algo()
    try:
        for _ in range(3):
            algo.train()
        assert algo.add_agents("hauler") == ["hauler_0"]        # its type from the spec
        assert "hauler_0" in local_learner(algo).module.keys()
        assert algo.dynamic_agents.phase == "few_shot"
        seen = set()
        for _ in range(4):
            result = algo.train()
            seen |= set(result["env_runners"].get("agent_episode_returns_mean", {}))
        assert "hauler_0" in seen and algo.config.env_config["members"] == list(SLOTS)
        assert np.isfinite(result["learners"]["__shared__"]["critic_loss"])
        with pytest.raises(ValueError, match=r"unknown team 'digger'; allowed teams: "
                                             r"\['scout', 'hauler'\]"):
            algo.add_agents("digger")
    finally:
        algo.stop()


def test_joins_on_an_env_without_set_roster_are_refused_clearly(ray_session):
    class Fixed(Depot):
        set_roster = None

    algo = (RoMAConfig().environment(Fixed).env_runners(num_env_runners=0)
            .training(**TINY)).build_algo()
    try:
        with pytest.raises(ValueError, match=r"env Fixed has no set_roster\(members, "
                                             r"mid_episode=False\) method"):
            algo.add_agents("hauler")
    finally:
        algo.stop()
