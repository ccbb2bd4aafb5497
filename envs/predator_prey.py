"""Predator-Prey (paper VI.A.2, Fig. 3b) on mpe2 ``simple_tag`` physics.

Mixed cooperative-competitive. Bodies and obstacles are exactly ``simple_tag``'s: predators
radius 0.075, accel 3.0, max speed 1.0; prey radius 0.05, accel 4.0, max speed 1.3;
obstacles radius 0.2, solid and fixed. A *touch* is a predator–prey pair that overlaps.

Rewards per step (defaults in brackets):

* every predator (shared):  ``touch_reward`` [10] × touches
  − ``predator_distance_coef`` [0.1] × Σ_predators distance to the nearest prey;
* each prey (its own):  ``prey_distance_coef`` [0.1] × Σ_predators distance to it
  − ``touch_penalty`` [10] × touches on it − ``simple_tag``'s out-of-bounds penalty.

The 0.1 distance weights are ``simple_tag``'s own shaping coefficients (its ``shape=True``
branch); the paper gives no numbers. ``infos[agent]["touches"]`` is this step's touch count.
"""

from __future__ import annotations

import numpy as np
from mpe2._mpe_utils.core import Agent, Landmark

from .base import TeamParticleEnv

_PREDATOR = {"size": 0.075, "accel": 3.0, "max_speed": 1.0, "color": [0.85, 0.35, 0.35]}
_PREY = {"size": 0.05, "accel": 4.0, "max_speed": 1.3, "color": [0.35, 0.85, 0.35]}


def out_of_bounds_penalty(pos: np.ndarray) -> np.ndarray:
    """``simple_tag``'s ``bound()`` summed over x and y, vectorized; pos (n, 2)."""
    x = np.abs(pos)
    pen = np.where(x < 0.9, 0.0,
                   np.where(x < 1.0, (x - 0.9) * 10, np.minimum(np.exp(2 * x - 2), 10)))
    return pen.sum(axis=-1)


class PredatorPreyEnv(TeamParticleEnv):
    metadata = {**TeamParticleEnv.metadata, "name": "predator_prey"}
    TEAMS = ("predator", "prey")
    LANDMARK_KINDS = ("obstacle",)
    COLOURS = ()

    def __init__(self, num_predators: int = 3, num_prey: int = 1, num_obstacles: int = 2,
                 capacity: int | dict = 8, touch_reward: float = 10.0,
                 touch_penalty: float = 10.0, predator_distance_coef: float = 0.1,
                 prey_distance_coef: float = 0.1, **kwargs):
        """
        Args:
            num_predators, num_prey: team sizes at the start (each 0..capacity).
            num_obstacles: fixed obstacles (landmarks), >= 0.
            capacity: slots per team (int or {"predator": n, "prey": m}).
            **kwargs: max_cycles (25), continuous_actions, schedule, dropout_prob,
                arrival_prob, arrival_teams (env-started joins: `base.py`),
                render_mode, members (explicit roster, wins over the team sizes)
                — see `TeamParticleEnv`.
        """
        if isinstance(num_obstacles, bool) or not isinstance(num_obstacles, int) \
                or num_obstacles < 0:
            raise ValueError(f"num_obstacles is {num_obstacles!r}; it must be an int >= 0")
        for name, v in [("touch_reward", touch_reward), ("touch_penalty", touch_penalty),
                        ("predator_distance_coef", predator_distance_coef),
                        ("prey_distance_coef", prey_distance_coef)]:
            if not isinstance(v, (int, float)) or v < 0:
                raise ValueError(f"{name} is {v!r}; it must be a number >= 0")
        self.num_obstacles = num_obstacles
        self.touch_reward = float(touch_reward)
        self.touch_penalty = float(touch_penalty)
        self.predator_distance_coef = float(predator_distance_coef)
        self.prey_distance_coef = float(prey_distance_coef)
        self._touches = 0
        super().__init__({"predator": num_predators, "prey": num_prey}, capacity, **kwargs)

    def _make_body(self, agent_id):
        spec = _PREDATOR if self.roster.team_of[agent_id] == "predator" else _PREY
        body = Agent()
        body.name = agent_id
        body.silent = True
        body.collide = True
        body.size, body.accel, body.max_speed = spec["size"], spec["accel"], spec["max_speed"]
        body.color = np.array(spec["color"])
        return body

    def _make_landmarks(self):
        obstacles = []
        for i in range(self.num_obstacles):
            lm = Landmark()
            lm.name = f"obstacle_{i}"
            lm.collide = True
            lm.movable = False
            lm.size = 0.2
            lm.color = np.array([0.25, 0.25, 0.25])
            obstacles.append(lm)
        return obstacles

    def _landmark_kind_colour(self, landmark):
        return "obstacle", None

    def _place_landmarks(self):
        for lm in self.world.landmarks:
            lm.state.p_pos = self.np_random.uniform(-0.9, 0.9, 2)

    def _split(self, ids):
        team = self.roster.team_of
        return [a for a in ids if team[a] == "predator"], [a for a in ids if team[a] == "prey"]

    def _positions(self, ids):
        return np.array([self._bodies[a].state.p_pos for a in ids]).reshape(-1, 2)

    def _rewards(self, reporting):
        predators, prey = self._split(self._in_physics)
        pred_pos, prey_pos = self._positions(predators), self._positions(prey)
        radius = _PREDATOR["size"] + _PREY["size"]
        d = np.linalg.norm(pred_pos[:, None] - prey_pos[None, :], axis=-1)   # [pred, prey]
        self._touches = int((d < radius).sum())
        nearest = d.min(axis=1).sum() if len(prey) else 0.0
        predator_reward = float(self.touch_reward * self._touches
                                - self.predator_distance_coef * nearest)

        rewards = {}
        reporting_prey = [a for a in reporting if self.roster.team_of[a] == "prey"]
        if reporting_prey:   # includes prey leaving this step, at their final position
            q = self._positions(reporting_prey)
            dq = np.linalg.norm(pred_pos[:, None] - q[None, :], axis=-1)        # [pred, prey]
            r = (self.prey_distance_coef * dq.sum(axis=0)
                 - self.touch_penalty * (dq < radius).sum(axis=0)
                 - out_of_bounds_penalty(q))
            rewards.update({a: float(v) for a, v in zip(reporting_prey, r, strict=True)})
        for a in reporting:
            if self.roster.team_of[a] == "predator":
                rewards[a] = predator_reward
        return {a: rewards[a] for a in reporting}

    def _step_info(self):
        return {"touches": self._touches}
