"""`EntityTokenWrapper`: stock mpe2 ParallelEnvs as entity tokens, for RoMA.

mpe2 gives every agent one flat vector, built in a fixed order by the scenario's
``observation()`` (mpe2 1.2, full observability)::

    simple_spread_v4     [self vel, self pos, landmarks' rel pos, others' rel pos, others' comm]
    simple_tag_v4        [self vel, self pos, obstacles' rel pos, others' rel pos,
                          good others' vel]
    simple_adversary_v3  agent:     [goal rel pos, landmarks' rel pos, others' rel pos]
                         adversary: [landmarks' rel pos, others' rel pos]

The wrapper moves every number of that vector, by index, into a token::

    tokens: one per agent (possible_agents order), one per landmark, + one "goal" token
            (simple_adversary; seen by the good agents only)
    features: [ x, y | vx, vy | is_self | kind one-hot (agent, landmark[, goal]) | comm ]

``layout(agent)`` is that index map ((token, feature) of each number of mpe2's vector);
`flat_observation` inverts it exactly. Features mpe2 does not give an observer (another
agent's velocity in simple_spread, the adversary's in simple_tag, the goal for the
adversary) stay 0; mask is 1 for every token the observer sees. The scenario's own
arguments (agent, landmark and obstacle counts) are read from the wrapped env.

Partial observability (``num_agent_neighbors``, ``num_landmark_neighbors``, ``radius``)
reorders or zeroes mpe2's slots per step, so a vector index no longer names one entity:
the wrapper refuses it rather than mixing entities up.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from rllib_roma.core.entity_tokens import EntityTokenSpec

#: mpe2 scenario module -> the layout function below.
SCENARIOS = {
    "mpe2.simple_spread.simple_spread": "simple_spread",
    "mpe2.simple_tag.simple_tag": "simple_tag",
    "mpe2.simple_adversary.simple_adversary": "simple_adversary",
}
POS, VEL, IS_SELF, KIND0 = slice(0, 2), slice(2, 4), 4, 5


class EntityTokenWrapper(BaseParallelWrapper):
    """``EntityTokenWrapper(simple_spread_v4.parallel_env(N=3))``: the same env, with
    ``Dict(tokens=Box(T, F), mask=Box(T,))`` observations and `entity_token_spec()`.

    Actions, rewards and episode ends pass through unchanged (Discrete or, with mpe2's
    ``continuous_actions=True``, its Box). mpe2 cannot change its number of agents, so
    this env has no ``set_roster``: RoMA trains on it with a fixed roster.
    """

    def __init__(self, env):
        super().__init__(env)
        raw = env.unwrapped
        scenario = getattr(raw, "scenario", None)
        module = type(scenario).__module__ if scenario is not None else None
        if module not in SCENARIOS:
            raise ValueError(
                f"EntityTokenWrapper knows the mpe2 scenarios {sorted(SCENARIOS.values())}; "
                f"got {type(raw).__name__} with scenario {module!r}. For another env, "
                "declare its tokens yourself: entity_token_spec() (docs/custom_envs.md)")
        partial = {k: getattr(scenario, k, None) for k in
                   ("num_agent_neighbors", "num_landmark_neighbors", "radius")}
        partial = {k: v for k, v in partial.items() if v is not None}
        if partial:
            raise ValueError(
                f"EntityTokenWrapper needs mpe2's full observability; got {partial}: with "
                "partial observability a vector slot stands for a different entity each "
                "step. Allowed: num_agent_neighbors=None, num_landmark_neighbors=None, "
                "radius=None")
        self.scenario_name = SCENARIOS[module]
        world = raw.world
        self._world_agents = list(world.agents)
        self._landmarks = [lm for lm in world.landmarks
                           if not (self.scenario_name == "simple_tag" and lm.boundary)]
        self._comm_dim = world.dim_c if self.scenario_name == "simple_spread" else 0
        self.kinds = ("agent", "landmark") + (("goal",) if self.scenario_name ==
                                              "simple_adversary" else ())
        slots = [a.name for a in self._world_agents]
        if slots != list(env.possible_agents):
            raise ValueError(f"mpe2's world agents {slots} are not its possible_agents "
                             f"{list(env.possible_agents)}; this mpe2 version is not one "
                             "EntityTokenWrapper knows (mpe2 1.2)")
        self.num_tokens = len(slots) + len(self._landmarks) + ("goal" in self.kinds)
        self.token_dim = KIND0 + len(self.kinds) + self._comm_dim
        self._maps = {}
        for i, agent in enumerate(self._world_agents):
            tok, feat = self._index_map(i)
            want = env.observation_space(agent.name).shape[0]
            if len(tok) != want:
                raise ValueError(f"mpe2's {self.scenario_name} gives {agent.name!r} {want} "
                                 f"numbers; its known layout has {len(tok)}: this mpe2 "
                                 "version is not one EntityTokenWrapper knows (mpe2 1.2)")
            self._maps[agent.name] = (tok, feat, self._static(i))
        self._space = gym.spaces.Dict({
            "tokens": gym.spaces.Box(-np.inf, np.inf, (self.num_tokens, self.token_dim),
                                     np.float32),
            "mask": gym.spaces.Box(0.0, 1.0, (self.num_tokens,), np.float32)})
        self.observation_spaces = {a: self._space for a in slots}

    # ------------------------------------------------------------------ the layout
    def _index_map(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(token, feature) of each number of agent i's mpe2 vector, in mpe2's order."""
        me = self._world_agents[i]
        S = len(self._world_agents)
        others = [j for j in range(S) if j != i]
        segments: list[tuple[int, slice]] = []
        landmarks = [(S + k, POS) for k in range(len(self._landmarks))]
        if self.scenario_name in ("simple_spread", "simple_tag"):
            segments += [(i, VEL), (i, POS)] + landmarks + [(j, POS) for j in others]
            if self.scenario_name == "simple_spread":
                comm = slice(KIND0 + len(self.kinds), KIND0 + len(self.kinds) + self._comm_dim)
                segments += [(j, comm) for j in others]
            else:
                segments += [(j, VEL) for j in others if not self._world_agents[j].adversary]
        else:                                                      # simple_adversary
            goal = [] if me.adversary else [(self.num_tokens - 1, POS)]
            segments += goal + landmarks + [(j, POS) for j in others]
        tok, feat = [], []
        for token, features in segments:
            for f in range(features.start, features.stop):
                tok.append(token)
                feat.append(f)
        return np.array(tok, np.intp), np.array(feat, np.intp)

    def _static(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The parts of agent i's tokens that do not change: is_self, kinds, the mask."""
        tokens = np.zeros((self.num_tokens, self.token_dim), np.float32)
        mask = np.ones(self.num_tokens, np.float32)
        S, L = len(self._world_agents), len(self._landmarks)
        tokens[:S, KIND0 + self.kinds.index("agent")] = 1.0
        tokens[S:S + L, KIND0 + self.kinds.index("landmark")] = 1.0
        if "goal" in self.kinds:
            tokens[-1, KIND0 + self.kinds.index("goal")] = 1.0
            if self._world_agents[i].adversary:
                mask[-1] = 0.0                   # the adversary is not told the goal
                tokens[-1] = 0.0
        tokens[i, IS_SELF] = 1.0
        return tokens, mask

    def layout(self, agent: str) -> list[tuple[int, int]]:
        """(token, feature) of every number of ``agent``'s mpe2 vector, in its order."""
        tok, feat, _ = self._maps[agent]
        return list(zip(tok.tolist(), feat.tolist(), strict=True))

    def tokens_of(self, agent: str, flat: np.ndarray) -> dict:
        """``agent``'s mpe2 vector → {"tokens": (T, F), "mask": (T,)}."""
        tok, feat, (static, mask) = self._maps[agent]
        tokens = static.copy()
        tokens[tok, feat] = flat
        return {"tokens": tokens, "mask": mask.copy()}

    def flat_observation(self, agent: str, obs: dict) -> np.ndarray:
        """The inverse of `tokens_of`: mpe2's vector back from the tokens."""
        tok, feat, _ = self._maps[agent]
        return np.asarray(obs["tokens"])[tok, feat]

    # ------------------------------------------------------------------ the env
    def entity_token_spec(self) -> EntityTokenSpec:
        """The entity-token contract (`rllib_roma.core.entity_tokens`)."""
        types = {a.name: "adversary" if getattr(a, "adversary", False) else "agent"
                 for a in self._world_agents}
        return EntityTokenSpec(num_tokens=self.num_tokens, token_dim=self.token_dim,
                               self_feature=IS_SELF, agent_slots=tuple(types),
                               agent_types=types)

    @property
    def max_cycles(self) -> int:
        return self.env.unwrapped.max_cycles

    def observation_space(self, agent):
        return self._space

    def _convert(self, obs: dict) -> dict:
        return {a: self.tokens_of(a, o) for a, o in obs.items()}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._convert(obs), infos

    def step(self, actions):
        obs, rewards, terminateds, truncateds, infos = self.env.step(actions)
        return self._convert(obs), rewards, terminateds, truncateds, infos
