"""Finding Home (paper VI.A.1, Fig. 3a): each agent must find its own colour's home.

Cooperative. Green and red agents, one home landmark per colour. Every agent gets the same
reward each step::

    r = -( sum over present agents of |p_i - home(colour_i)| ) - collision_penalty * C

where C is the number of agent–agent pairs that overlap this step (distance below the sum
of the radii) and ``collision_penalty`` defaults to 1.0 (as in mpe2's ``simple_spread``).
An agent cannot see its own colour (see `tokens.py`): it has to learn which home is its own.

Bodies use mpe2's defaults for a plain agent (mass 1, accel 5, no speed cap) with radius
0.05, so that a few agents fit around one home; homes have radius 0.05 and do not collide.
"""

from __future__ import annotations

import numpy as np
from mpe2._mpe_utils.core import Agent, Landmark

from .base import TeamParticleEnv

_COLOURS = {"green": np.array([0.35, 0.85, 0.35]), "red": np.array([0.85, 0.35, 0.35])}


class FindingHomeEnv(TeamParticleEnv):
    metadata = {**TeamParticleEnv.metadata, "name": "finding_home"}
    TEAMS = ("green", "red")
    LANDMARK_KINDS = ("home",)
    COLOURS = ("green", "red")

    def __init__(self, num_green: int = 2, num_red: int = 2, capacity: int | dict = 8,
                 collision_penalty: float = 1.0, agent_size: float = 0.05, **kwargs):
        """
        Args:
            num_green, num_red: team sizes at the start (each 0..capacity).
            capacity: slots per team (int, or {"green": n, "red": m}); fixes the
                observation shape, not the number of agents present.
            collision_penalty: c in the reward, per overlapping pair per step.
            **kwargs: max_cycles (25), continuous_actions (False), schedule, dropout_prob,
                arrival_prob, arrival_teams (env-started joins: `base.py`),
                render_mode, members (explicit roster, wins over the team sizes)
                — see `TeamParticleEnv`.
        """
        if not isinstance(collision_penalty, (int, float)) or collision_penalty < 0:
            raise ValueError(f"collision_penalty is {collision_penalty!r}; it must be >= 0")
        if not isinstance(agent_size, (int, float)) or agent_size <= 0:
            raise ValueError(f"agent_size is {agent_size!r}; it must be > 0")
        self.collision_penalty = float(collision_penalty)
        self.agent_size = float(agent_size)
        super().__init__({"green": num_green, "red": num_red}, capacity, **kwargs)
        self._home_index = {t: i for i, t in enumerate(self.TEAMS)}

    def _make_body(self, agent_id):
        body = Agent()
        body.name = agent_id
        body.silent = True
        body.collide = True
        body.size = self.agent_size
        body.color = _COLOURS[self.roster.team_of[agent_id]]
        return body

    def _make_landmarks(self):
        homes = []
        for team in self.TEAMS:
            lm = Landmark()
            lm.name = f"home_{team}"
            lm.collide = False
            lm.movable = False
            lm.size = 0.05
            lm.color = _COLOURS[team] * 0.6
            lm.team = team
            homes.append(lm)
        return homes

    def _landmark_kind_colour(self, landmark):
        return "home", landmark.team

    def _place_landmarks(self):
        for lm in self.world.landmarks:
            lm.state.p_pos = self.np_random.uniform(-0.9, 0.9, 2)

    def home_position(self, agent_id: str) -> np.ndarray:
        return self.world.landmarks[self._home_index[self.team_of(agent_id)]].state.p_pos

    def _team_reward(self):
        present = self._in_physics
        if not present:
            return 0.0, 0
        pos = np.array([self._bodies[a].state.p_pos for a in present])
        homes = np.array([self.home_position(a) for a in present])
        dist_sum = np.linalg.norm(pos - homes, axis=1).sum()
        d = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)
        collisions = int(np.triu(d < 2 * self.agent_size, k=1).sum())
        return float(-dist_sum - self.collision_penalty * collisions), collisions

    def _rewards(self, reporting):
        reward, self._collisions = self._team_reward()
        return dict.fromkeys(reporting, reward)

    def _step_info(self):
        return {"collisions": self._collisions}
