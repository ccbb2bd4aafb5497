"""Many Finding Home episodes with one fixed roster, stepped together as numpy arrays.

Why: evaluation plays hundreds of episodes (`rllib_roma.evaluation`); stepping one Python
env object per episode was two thirds of a 200-episode newcomer score. Here the state of
E episodes is arrays — positions and velocities (E, n, 2), homes (E, L, 2) — and one
`FindingHomeBatch.step` does for all of them what `FindingHomeEnv.step` does for one, with
the same operations in the same order, element by element (so the numbers are the env's):

* the action force (Discrete or ``continuous_actions``), as `TeamParticleEnv._force`;
* mpe2's ``World.step``: action force, the soft contact force as `physics.py` computes
  it, then p += v·dt, v ← v·(1 − damping) + f/m·dt, the max-speed clamp where set;
* the team reward with its collision count (`FindingHomeEnv._team_reward`);
* the token observations (`tokens.build_tokens_batch`) and the scripted policy
  (`policies.scripted_actions`).

It applies only where nothing in the roster can change during an episode (`why_not`): a
`FindingHomeEnv` itself (not a subclass), no ``schedule``, ``dropout_prob`` 0,
``arrival_prob`` 0, at least one agent. Everything else — Predator-Prey, the mpe2
wrappers, dynamic rosters — steps env objects (the per-env path of
`rllib_roma.evaluation`). The starting states are the env's own: `state_of` copies them
from an env after ``env.reset(seed=...)``.
"""

from __future__ import annotations

import numpy as np

from .base import _DIRECTIONS, NUM_ACTIONS
from .finding_home import FindingHomeEnv
from .tokens import build_tokens_batch


def why_not(env) -> str | None:
    """Why ``env``'s episodes cannot be stepped as a `FindingHomeBatch`; None if they can."""
    if type(env) is not FindingHomeEnv:
        return f"{type(env).__name__} is not FindingHomeEnv"
    if env.schedule:
        return "the env has a schedule (its roster changes)"
    if env.dropout_prob > 0.0 or env.arrival_prob > 0.0:
        return "dropout_prob or arrival_prob > 0 (the roster changes during an episode)"
    if not env.members:
        return "the roster is empty"
    bodies = [env._bodies[a] for a in env.members]
    if any(not b.movable or not b.collide or b.u_noise for b in bodies):
        return "an agent body is not movable, does not collide or has motor noise"
    if any(lm.collide or lm.movable for lm in env.world.landmarks):
        return "a landmark collides or moves"
    return None


def state_of(env: FindingHomeEnv) -> dict:
    """A copy of the state one episode steps from: the env's own, e.g. just after
    ``env.reset(seed=...)``. Its bodies must be exactly its roster's members."""
    agents = env.members
    if list(env._in_physics) != agents:
        raise ValueError(f"the env simulates {env._in_physics}, not its roster {agents}; "
                         "copy its state after reset()")
    return {"pos": np.array([env._bodies[a].state.p_pos for a in agents], np.float64),
            "vel": np.array([env._bodies[a].state.p_vel for a in agents], np.float64),
            "landmark_pos": np.array([lm.state.p_pos for lm in env.world.landmarks],
                                     np.float64).reshape(-1, 2),
            "steps": env.steps}


class FindingHomeBatch:
    """E episodes of ``env``'s configuration from the given starting states (`state_of`),
    agents in slot order (``self.agents``, the env's members)."""

    def __init__(self, env: FindingHomeEnv, starts: list[dict]):
        reason = why_not(env)
        if reason is not None:
            raise ValueError(f"FindingHomeBatch cannot step this env: {reason}; step the env "
                             "objects instead")
        if not starts:
            raise ValueError("FindingHomeBatch needs at least one starting state")
        if len({s["steps"] for s in starts}) != 1:
            raise ValueError("the starting states are at different steps")
        self.agents = env.members
        self.teams = env.TEAMS
        self.team_of = {a: env.team_of(a) for a in self.agents}
        self.continuous_actions = env.continuous_actions
        self.max_cycles = env.max_cycles
        self.steps = starts[0]["steps"]
        self.layout, self._landmark_static = env.layout, env._landmark_static
        self._slots = np.array([env.roster.slot_index[a] for a in self.agents], np.int64)
        self._home = np.array([env._home_index[self.team_of[a]] for a in self.agents])
        bodies = [env._bodies[a] for a in self.agents]
        self._size = np.array([b.size for b in bodies], np.float64)
        self._accel = np.array([5.0 if b.accel is None else b.accel for b in bodies])
        self._mass = np.array([b.mass for b in bodies], np.float64)
        self._max_speed = np.array([np.inf if b.max_speed is None else b.max_speed
                                    for b in bodies], np.float64)
        w = env.world
        self._dt, self._damping = w.dt, w.damping
        self._contact_force, self._contact_margin = w.contact_force, w.contact_margin
        self._agent_size, self._collision_penalty = env.agent_size, env.collision_penalty
        self.pos = np.stack([s["pos"] for s in starts])
        self.vel = np.stack([s["vel"] for s in starts])
        self.landmark_pos = np.stack([s["landmark_pos"] for s in starts])
        n = len(self.agents)
        if self.pos.shape != (len(starts), n, 2):
            raise ValueError(f"starting positions have shape {self.pos.shape}; this roster "
                             f"needs ({len(starts)}, {n}, 2)")

    @classmethod
    def from_envs(cls, envs: list[FindingHomeEnv]) -> FindingHomeBatch:
        """The current states of ``envs`` (one configuration, e.g. each just reset)."""
        first = envs[0]
        for e in envs[1:]:
            if (type(e) is not type(first) or e.members != first.members
                    or e.continuous_actions != first.continuous_actions):
                raise ValueError("from_envs needs envs of one configuration and roster")
        return cls(first, [state_of(e) for e in envs])

    @property
    def num_envs(self) -> int:
        return self.pos.shape[0]

    @property
    def done(self) -> bool:
        """Every episode has run ``max_cycles`` steps (the env's truncation)."""
        return self.steps >= self.max_cycles

    # ------------------------------------------------------------ actions
    def no_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """An action array to fill (the env's format: (E, n) ints, or (E, n, 5) floats
        with ``continuous_actions``) and its (E, n) "sent an action" mask, all False."""
        E, n = self.pos.shape[:2]
        shape = (E, n, NUM_ACTIONS) if self.continuous_actions else (E, n)
        dtype = np.float32 if self.continuous_actions else np.int64
        return np.zeros(shape, dtype), np.zeros((E, n), bool)

    def action_forces(self, actions: np.ndarray, acted: np.ndarray | None = None) -> np.ndarray:
        """`TeamParticleEnv._force` for every agent (E, n, 2); an agent that sent no action
        (``acted`` False) stays (zero force). Raises on an action the env would refuse."""
        E, n = self.pos.shape[:2]
        acted = np.ones((E, n), bool) if acted is None else np.asarray(acted, bool)
        if self.continuous_actions:
            a = np.asarray(actions, np.float64)
            if a.shape != (E, n, NUM_ACTIONS):
                raise ValueError(f"actions have shape {a.shape}; allowed: {(E, n, NUM_ACTIONS)}"
                                 " in [0, 1] (continuous_actions)")
            u = np.stack([a[..., 2] - a[..., 1], a[..., 4] - a[..., 3]], axis=-1)
        else:
            a = np.asarray(actions)
            if a.shape != (E, n) or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"actions have shape {a.shape} and dtype {a.dtype}; allowed: "
                                 f"integers of shape {(E, n)}")
            bad = acted & ((a < 0) | (a >= NUM_ACTIONS))
            if bad.any():
                e, j = np.argwhere(bad)[0]
                raise ValueError(f"action {a[e, j]} for {self.agents[j]!r} (episode {e}) is not "
                                 f"allowed; allowed: 0..{NUM_ACTIONS - 1} (stay, left, right, "
                                 "down, up)")
            u = _DIRECTIONS[np.where(acted, a, 0)]
        return np.where(acted[..., None], u * self._accel[None, :, None], 0.0)

    def scripted_actions(self) -> np.ndarray:
        """`policies.scripted_actions` for every agent of every episode, in the env's
        action format: the action whose position two steps ahead is nearest its home."""
        p, v = self.pos[:, :, None, :], self.vel[:, :, None, :]          # (E, n, 1, 2)
        p1 = p + v * self._dt
        push = _DIRECTIONS[None] * self._accel[:, None, None] / self._mass[:, None, None] \
            * self._dt                                                    # (n, 5, 2)
        v1 = v * (1 - self._damping) + push[None]
        capped = np.isfinite(self._max_speed)
        if capped.any():
            speed = np.linalg.norm(v1, axis=-1, keepdims=True)
            ms = self._max_speed[None, :, None, None]
            with np.errstate(invalid="ignore", divide="ignore"):
                clamped = v1 / np.maximum(speed, 1e-12) * ms
            v1 = np.where(capped[None, :, None, None] & (speed > ms), clamped, v1)
        cand = p1 + v1 * self._dt                                         # (E, n, 5, 2)
        home = self.landmark_pos[:, self._home][:, :, None, :]
        k = np.argmin(np.linalg.norm(cand - home, axis=-1), axis=-1)      # (E, n)
        if self.continuous_actions:
            return np.eye(NUM_ACTIONS, dtype=np.float32)[k]
        return k.astype(np.int64)

    # ------------------------------------------------------------ step
    def step(self, actions: np.ndarray, acted: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """One step of every episode; returns the team reward (E,) and collisions (E,)."""
        if self.done:
            raise ValueError(f"step() after max_cycles={self.max_cycles} steps; the episodes "
                             "are over")
        force = self.action_forces(actions, acted) + 0.0      # mpe2: u + (no) noise
        n = force.shape[1]
        if n >= 2:
            force = self._contact_forces() + force
        self.pos += self.vel * self._dt
        self.vel = self.vel * (1 - self._damping)
        self.vel += (force / self._mass[None, :, None]) * self._dt
        capped = np.isfinite(self._max_speed)
        if capped.any():
            speed = np.sqrt(np.square(self.vel[..., 0]) + np.square(self.vel[..., 1]))
            over = capped[None] & (speed > self._max_speed[None])
            with np.errstate(invalid="ignore", divide="ignore"):
                clamped = self.vel / speed[..., None] * self._max_speed[None, :, None]
            self.vel = np.where(over[..., None], clamped, self.vel)
        self.steps += 1
        return self.team_reward()

    def _contact_forces(self) -> np.ndarray:
        """`VectorizedContactWorld.apply_environment_force` on every episode (E, n, 2)."""
        n = self.pos.shape[1]
        idx = np.arange(n)
        delta = self.pos[:, :, None, :] - self.pos[:, None, :, :]        # a - b
        dist = np.sqrt(np.sum(np.square(delta), axis=-1))
        dist[:, idx, idx] = 1.0                                          # no self-contact
        k = self._contact_margin
        size = self._size
        penetration = np.logaddexp(0, -(dist - (size[:, None] + size[None, :])) / k) * k
        force = self._contact_force * delta / dist[..., None] * penetration[..., None]
        force[:, idx, idx] = 0.0
        return force.sum(axis=2)                                         # on a, from every b

    def team_reward(self) -> tuple[np.ndarray, np.ndarray]:
        """`FindingHomeEnv._team_reward` of every episode: reward (E,), collisions (E,)."""
        homes = self.landmark_pos[:, self._home]
        dist_sum = np.linalg.norm(self.pos - homes, axis=-1).sum(axis=-1)
        d = np.linalg.norm(self.pos[:, :, None] - self.pos[:, None, :], axis=-1)
        collisions = np.triu(d < 2 * self._agent_size, k=1).sum(axis=(1, 2))
        return -dist_sum - self._collision_penalty * collisions, collisions

    # ------------------------------------------------------------ observations
    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's tokens (E, n, T, F) float32 and the shared mask (T,): what the env's
        ``obs[agent]`` holds for each episode."""
        return build_tokens_batch(self.layout, self._slots, self.pos, self.vel,
                                  self.landmark_pos, self._landmark_static)
