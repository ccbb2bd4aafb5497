"""A PettingZoo ParallelEnv of mpe2 particles whose set of agents changes.

Subclasses (`FindingHomeEnv`, `PredatorPreyEnv`) say what the bodies and landmarks are and
how rewards are computed; this class owns the parts that make agent sets dynamic:

* ``possible_agents`` — every slot up to capacity, in a fixed order; every slot has the
  same observation and action space, whatever the number of agents present.
* ``agents`` — the agents that the next ``step()`` reports on (PettingZoo's meaning).
* ``add_agent(team, mid_episode=False)`` / ``remove_agent(agent_id)`` / the config's
  ``schedule`` / random ``dropout_prob`` / random ``arrival_prob``.

Arrivals (``arrival_prob`` p, ``arrival_teams``): at each reset an agent of a random team
(of ``arrival_teams``, default all) with a free slot joins with probability p, and with
probability p another joins mid-episode after a uniformly drawn step in
1..max_cycles-1 — until the capacity is reached. These joins start in the env itself
(a robot coming online); a trainer learns of them from the agent ids it sees
(RoMA: docs/architecture.md, "Env-started joins"). Seeded like ``dropout_prob``: the draws
come from the env's ``np_random``, and none is drawn when p = 0.

Leaving (remove, schedule or dropout) mid-episode: the body is taken out of the physics and
masked out of everyone's observation at once; the next ``step()`` still reports the agent,
with the observation it had when it left, its reward for that step and
``terminated=True``; after that it is gone from ``agents``. ``infos[agent]["left"]`` says
why (``"removed"``, ``"schedule"`` or ``"dropout"``), so a trainer can tell a dropout (back
next episode, same id) from a real departure.

Joining mid-episode: the body is placed at once and first reported (observation, reward 0)
by the next ``step()``; it sends no action in that step. RLlib rejects an agent id that
rejoins within one episode (`MultiAgentEpisode.add_env_step`, ray 2.60), so a mid-episode join
never reuses a slot that was used earlier in the same episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from mpe2._mpe_utils.core import Agent, Landmark
from pettingzoo import ParallelEnv

from rllib_roma.core.entity_tokens import EntityTokenSpec
from rllib_roma.core.roster import Roster
from rllib_roma.core.schedule import entries_at, parse_schedule

from .physics import VectorizedContactWorld
from .tokens import TokenLayout, build_tokens

# Discrete action k moves along _DIRECTIONS[k]: stay, left, right, down, up (mpe2's order).
_DIRECTIONS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float64)
NUM_ACTIONS = 5


class TeamParticleEnv(ParallelEnv):
    metadata = {"render_modes": ["human", "rgb_array"], "is_parallelizable": True,
                "render_fps": 10, "name": "team_particle"}

    #: Team names, in slot order. Set by subclasses.
    TEAMS: tuple[str, ...] = ()
    #: Landmark kinds and colours that appear in tokens. Set by subclasses.
    LANDMARK_KINDS: tuple[str, ...] = ()
    COLOURS: tuple[str, ...] = ()

    def __init__(self, team_sizes: dict[str, int], capacity: int | dict[str, int] = 8,
                 max_cycles: int = 25, continuous_actions: bool = False,
                 schedule: list[dict] | None = None, dropout_prob: float = 0.0,
                 render_mode: str | None = None, members: list[str] | None = None,
                 arrival_prob: float = 0.0, arrival_teams: list[str] | None = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} is not allowed; allowed: "
                f"{[None, *self.metadata['render_modes']]}"
            )
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles is {max_cycles!r}; it must be an int >= 1")
        for name, p in (("dropout_prob", dropout_prob), ("arrival_prob", arrival_prob)):
            if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} is {p!r}; it must be in [0, 1]")
        self.roster = Roster(team_sizes, capacity, self.TEAMS)
        if members is not None:
            # An explicit roster (e.g. written into env_config by a trainer after joins and
            # leaves) wins over the team sizes.
            self.roster.set_members(members)
        self.max_cycles = max_cycles
        self.continuous_actions = bool(continuous_actions)
        self.dropout_prob = float(dropout_prob)
        self.arrival_prob = float(arrival_prob)
        if arrival_teams is None:
            arrival_teams = list(self.TEAMS)
        if isinstance(arrival_teams, str) or not all(t in self.TEAMS for t in arrival_teams) \
                or not arrival_teams:
            raise ValueError(f"arrival_teams is {arrival_teams!r}; it must be a non-empty list "
                             f"of teams from {list(self.TEAMS)}")
        self.arrival_teams = [t for t in self.TEAMS if t in arrival_teams]
        self.render_mode = render_mode
        self.schedule = parse_schedule(schedule, self.TEAMS, self.roster.possible_agents,
                                       max_cycles)
        self._check_schedule_fits()

        self.possible_agents = list(self.roster.possible_agents)
        self.world = VectorizedContactWorld()
        self.world.dim_c = 0
        self._bodies = {aid: self._make_body(aid) for aid in self.possible_agents}
        self.world.landmarks = self._make_landmarks()
        kinds, colours = zip(*[self._landmark_kind_colour(lm) for lm in self.world.landmarks],
                             strict=True) if self.world.landmarks else ((), ())
        self.layout = TokenLayout(len(self.possible_agents), self.LANDMARK_KINDS, self.COLOURS,
                                  len(self.world.landmarks))
        self._landmark_static = self.layout.landmark_features(list(kinds), list(colours))

        obs_space = spaces.Dict({
            "tokens": spaces.Box(-np.inf, np.inf, (self.layout.num_tokens, self.layout.token_dim),
                                 np.float32),
            "mask": spaces.Box(0.0, 1.0, (self.layout.num_tokens,), np.float32),
        })
        # One object per agent (PettingZoo requires the same object on every call), all equal.
        self.observation_spaces = {aid: obs_space for aid in self.possible_agents}
        self.action_spaces = {aid: self._make_action_space() for aid in self.possible_agents}
        n_slots, n_lm = len(self.possible_agents), len(self.world.landmarks)
        self.state_space = spaces.Box(-np.inf, np.inf, (n_slots * 5 + n_lm * 2,), np.float32)

        self.np_random, _ = seeding.np_random(None)
        self.agents: list[str] = []
        self.steps = 0
        self._episode = -1
        self._in_physics: list[str] = []      # bodies currently simulated, slot order
        self._leaving: dict[str, tuple[dict, str]] = {}   # id -> (final obs, why)
        self._joined: set[str] = set()        # reported next step, sent no action
        self._used_this_episode: set[str] = set()
        self._dropout_at: dict[str, int] = {}
        self._arrival_at: int | None = None   # step of this episode's mid-episode arrival
        self._canvas = None
        self._rng_at_reset: dict | None = None       # see `resume_state`
        self._resume: dict | None = None

    # ================================================================ subclass hooks
    def _make_body(self, agent_id: str) -> Agent:
        raise NotImplementedError

    def _make_landmarks(self) -> list[Landmark]:
        raise NotImplementedError

    def _landmark_kind_colour(self, landmark: Landmark) -> tuple[str, str | None]:
        raise NotImplementedError

    def _place_landmarks(self) -> None:
        raise NotImplementedError

    def _rewards(self, reporting: list[str]) -> dict[str, float]:
        """Rewards after physics for every agent the step reports on (incl. leaving ones)."""
        raise NotImplementedError

    def _step_info(self) -> dict[str, Any]:
        """Extra per-step info, copied into every reported agent's info."""
        return {}

    # ================================================================ spaces / queries
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def _make_action_space(self):
        if self.continuous_actions:
            return spaces.Box(0.0, 1.0, (NUM_ACTIONS,), np.float32)
        return spaces.Discrete(NUM_ACTIONS)

    def entity_token_spec(self) -> EntityTokenSpec:
        """The entity-token contract RoMA reads (`rllib_roma.core.entity_tokens`)."""
        return EntityTokenSpec(
            num_tokens=self.layout.num_tokens, token_dim=self.layout.token_dim,
            self_feature=self.layout.fields["is_self"].start,
            agent_slots=tuple(self.possible_agents),
            agent_types=dict(self.roster.team_of), capacity=dict(self.roster.capacity))

    def team_of(self, agent_id: str) -> str:
        self.roster.check_agent_id(agent_id)
        return self.roster.team_of[agent_id]

    @property
    def members(self) -> list[str]:
        """Agents in the roster (present next episode), slot order."""
        return self.roster.sorted_members()

    def team_counts(self) -> dict[str, int]:
        return self.roster.team_counts()

    # ================================================================ roster changes
    def add_agent(self, team: str, mid_episode: bool = False,
                  agent_id: str | None = None) -> str:
        """Adds one agent of ``team`` and returns its id.

        It joins at the next reset, or at once with ``mid_episode=True`` (first reported
        by the next ``step()``). ``agent_id`` picks the slot (a trainer that created the
        agent's policy first names it); default: the team's lowest free slot. A named slot
        that was already used in the running episode joins at the next reset instead.
        """
        return self._join(team, mid_episode, why="added", agent_id=agent_id)

    def remove_agent(self, agent_id: str, mid_episode: bool = True) -> None:
        """The agent leaves and does not come back: at once (see the module docstring), or
        with ``mid_episode=False`` at the next reset (it finishes the running episode)."""
        self._leave(agent_id, why="removed", now=mid_episode)

    def set_roster(self, members, mid_episode: bool = False) -> None:
        """Makes the roster ``members`` (a trainer's roster, which it owns): a named agent
        that is not a member joins, a member that is not named leaves — at once with
        ``mid_episode=True``, else at the next reset. Validated before anything changes."""
        members = list(members) if not isinstance(members, str) else members
        self.roster.check_members(members)
        target = set(members)
        for aid in self._ordered(target - self.roster.members):   # joins first: the
            self._join(self.roster.team_of[aid], mid_episode, why="added", agent_id=aid)
        for aid in self._ordered(self.roster.members - target):   # roster never empties
            self._leave(aid, why="removed", now=mid_episode)

    def _episode_running(self) -> bool:
        return bool(self._in_physics) and self.steps < self.max_cycles

    def _join(self, team: str, mid_episode: bool, why: str, agent_id: str | None = None) -> str:
        self.roster.check_team(team)
        now = mid_episode and self._episode_running()
        if agent_id is not None:
            self.roster.check_free(agent_id, team)
            aid = agent_id
            now = now and aid not in self._used_this_episode
        else:
            aid = self.roster.free_slot(team, exclude=self._used_this_episode if now else ())
        self.roster.members.add(aid)
        if now:
            self._spawn(aid)
            self._joined.add(aid)
            self._used_this_episode.add(aid)
            self.agents = self._ordered(set(self.agents) | {aid})
        return aid

    def _leave(self, agent_id: str, why: str, now: bool = True) -> None:
        self.roster.check_removable(agent_id)
        self.roster.members.discard(agent_id)
        if now and agent_id in self._in_physics:
            self._depart(agent_id, why)

    def _check_schedule_fits(self) -> None:
        """Replays the schedule on a copy of the roster so capacity errors show up now."""
        members = set(self.roster.members)
        for entry in self.schedule:
            for aid in entry.leave:
                if aid not in members:
                    raise ValueError(
                        f"schedule entry at_episode={entry.at_episode}: cannot remove {aid!r}, "
                        f"it is not in the roster at that time (members then: "
                        f"{sorted(members, key=self.roster.slot_index.__getitem__)})"
                    )
                members.discard(aid)
            for team, n in entry.join.items():
                have = sum(1 for m in members if self.roster.team_of[m] == team)
                if have + n > self.roster.capacity[team]:
                    raise ValueError(
                        f"schedule entry at_episode={entry.at_episode} joins {n} to team "
                        f"{team!r}, which would then have {have + n} agents, above its "
                        f"capacity {self.roster.capacity[team]}"
                    )
                free = [f"{team}_{k}" for k in range(self.roster.capacity[team])
                        if f"{team}_{k}" not in members]
                members.update(free[:n])
            if not members:
                raise ValueError(
                    f"schedule entry at_episode={entry.at_episode} leaves the roster empty; "
                    "an episode needs at least one agent"
                )

    def _arrive(self, mid_episode: bool) -> str | None:
        """One agent of a random arrival team with a free slot joins (an env-started
        join); None when every such team is full."""
        exclude = self._used_this_episode if mid_episode else ()
        open_teams = [t for t in self.arrival_teams
                      if self.roster.has_free_slot(t, exclude=exclude)]
        if not open_teams:
            return None
        team = open_teams[int(self.np_random.integers(len(open_teams)))]
        return self._join(team, mid_episode, why="arrival")

    def _apply_schedule(self, step: int | None) -> None:
        for entry in entries_at(self.schedule, self._episode, step):
            for aid in entry.leave:
                self._leave(aid, why="schedule")
            for team, n in entry.join.items():
                for _ in range(n):
                    self._join(team, mid_episode=step is not None, why="schedule")

    # ================================================================ physics bookkeeping
    def _ordered(self, ids) -> list[str]:
        return sorted(ids, key=self.roster.slot_index.__getitem__)

    def _spawn(self, aid: str) -> None:
        body = self._bodies[aid]
        body.state.p_pos = self.np_random.uniform(-1.0, 1.0, 2)
        body.state.p_vel = np.zeros(2)
        body.action.u = np.zeros(2)
        self._in_physics = self._ordered(set(self._in_physics) | {aid})
        self.world.agents = [self._bodies[a] for a in self._in_physics]

    def _depart(self, aid: str, why: str) -> None:
        final_obs = self._observations([aid])[aid]
        self._in_physics = [a for a in self._in_physics if a != aid]
        self.world.agents = [self._bodies[a] for a in self._in_physics]
        self._joined.discard(aid)
        self._leaving[aid] = (final_obs, why)

    # ================================================================ observations
    def _observations(self, ids: list[str]) -> dict[str, dict[str, np.ndarray]]:
        present = self._in_physics
        slots = np.array([self.roster.slot_index[a] for a in present], dtype=np.int64)
        pos = np.array([self._bodies[a].state.p_pos for a in present]).reshape(-1, 2)
        vel = np.array([self._bodies[a].state.p_vel for a in present]).reshape(-1, 2)
        lm_pos = np.array([lm.state.p_pos for lm in self.world.landmarks]).reshape(-1, 2)
        tokens, mask = build_tokens(self.layout, slots, pos, vel, lm_pos, self._landmark_static)
        row = {a: i for i, a in enumerate(present)}
        return {a: {"tokens": tokens[row[a]], "mask": mask.copy()} for a in ids}

    def state(self) -> np.ndarray:
        """Global state: per slot [present, x, y, vx, vy], then each landmark's [x, y]."""
        n = len(self.possible_agents)
        agents = np.zeros((n, 5), np.float32)
        for a in self._in_physics:
            b = self._bodies[a]
            agents[self.roster.slot_index[a]] = (1.0, *b.state.p_pos, *b.state.p_vel)
        lms = np.array([lm.state.p_pos for lm in self.world.landmarks], np.float32)
        return np.concatenate([agents.ravel(), lms.ravel()])

    # ================================================================ reset / step
    def resume_state(self) -> dict:
        """What the next reset of a copy of this env needs to go on as this one will: the
        random state and episode count it starts from (a trainer's checkpoint keeps it,
        `resume_from` applies it). An episode still running has no such state (its
        bodies are not kept): then it is that episode's own start, played again."""
        if self._rng_at_reset is not None and self._episode_running():
            out = {"rng": self._rng_at_reset, "episode": self._episode}
        else:
            out = {"rng": self.np_random.bit_generator.state, "episode": self._episode + 1}
        fixed = getattr(self, "_fixed_reset_seed", None)
        if fixed is not None:          # common seeds of a start search: they decide resets
            out["fixed_reset_seed"] = fixed
            out["main_rng"] = self._main_rng.bit_generator.state
        return out

    def resume_from(self, state: dict) -> None:
        """The next ``reset()`` starts from ``state`` (`resume_state`): same random draws,
        same episode count, whatever seed it is given."""
        self._resume = dict(state)

    def fix_reset_seed(self, seed: int | None) -> None:
        """Every reset from now on starts from ``seed`` (the same placements each episode),
        until ``None`` puts back the env's own random stream where it was. RoMA's parallel
        start search uses it for common random numbers: its blocks then differ by the
        options worn, not by where agents and homes were placed."""
        if seed is not None and getattr(self, "_main_rng", None) is None:
            self._main_rng = self.np_random
        if seed is None and getattr(self, "_main_rng", None) is not None:
            self.np_random, self._main_rng = self._main_rng, None
        self._fixed_reset_seed = seed

    def reset(self, seed: int | None = None, options: dict | None = None):
        if self._resume is not None and self._resume.get("fixed_reset_seed") is not None:
            # A checkpoint taken during common seeds: the fixed seed decides this reset,
            # and the env's own stream (kept aside) is the checkpoint's.
            main, _ = seeding.np_random(0)
            main.bit_generator.state = self._resume["main_rng"]
            self._main_rng, self._fixed_reset_seed = main, self._resume["fixed_reset_seed"]
            self._episode = self._resume["episode"] - 1
            self._resume = None
        fixed = getattr(self, "_fixed_reset_seed", None)
        if fixed is not None and self._resume is None:   # wins over a given seed too
            self.np_random, _ = seeding.np_random(fixed)
        elif self._resume is not None and self._resume["rng"] is not None:
            self.np_random, _ = seeding.np_random(0)
            self.np_random.bit_generator.state = self._resume["rng"]
            self._episode = self._resume["episode"] - 1
        elif seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        self._resume = None
        self._rng_at_reset = self.np_random.bit_generator.state
        self._episode += 1
        self._leaving.clear()
        self._joined.clear()
        self._apply_schedule(step=None)
        self._arrival_at = None
        if self.arrival_prob > 0.0:
            if self.np_random.random() < self.arrival_prob:
                self._arrive(mid_episode=False)
            if self.max_cycles > 1 and self.np_random.random() < self.arrival_prob:
                self._arrival_at = int(self.np_random.integers(1, self.max_cycles))
        self.agents = self.roster.sorted_members()
        self._used_this_episode = set(self.agents)
        self._in_physics = []
        for aid in self.agents:
            self._spawn(aid)
        self._place_landmarks()
        for lm in self.world.landmarks:
            lm.state.p_vel = np.zeros(2)
        self.steps = 0
        self._dropout_at = {}
        if self.dropout_prob > 0.0 and self.max_cycles > 1:
            for aid in self.agents:
                if self.np_random.random() < self.dropout_prob:
                    self._dropout_at[aid] = int(self.np_random.integers(1, self.max_cycles))
        obs = self._observations(self.agents)
        return obs, {a: {} for a in self.agents}

    def _force(self, aid: str, action) -> np.ndarray:
        """The action force for one agent; raises before anything in the env changes."""
        body = self._bodies[aid]
        if self.continuous_actions:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != (NUM_ACTIONS,):
                raise ValueError(
                    f"action for {aid!r} has shape {a.shape}; allowed: ({NUM_ACTIONS},) in [0, 1]"
                )
            u = np.array([a[2] - a[1], a[4] - a[3]])     # mpe2's continuous convention
        else:
            if not self.action_spaces[aid].contains(action):
                raise ValueError(
                    f"action {action!r} for {aid!r} is not allowed; allowed: 0..{NUM_ACTIONS - 1}"
                    " (stay, left, right, down, up)"
                )
            u = _DIRECTIONS[int(action)]
        return u * (5.0 if body.accel is None else body.accel)

    def step(self, actions: dict):
        if not self.agents:
            raise ValueError("step() called with no agents left; call reset() first")
        forces = {a: self._force(a, actions[a]) for a in self._in_physics
                  if a in actions and a not in self._joined}
        # Roster changes due now (schedule entries and dropouts after `self.steps` steps).
        self._apply_schedule(step=self.steps)
        if self._arrival_at == self.steps:
            self._arrive(mid_episode=True)
        for aid, at in self._dropout_at.items():
            if at == self.steps and aid in self._in_physics:
                self._depart(aid, "dropout")
        for aid in self._in_physics:            # no action (e.g. just joined): stay
            self._bodies[aid].action.u = forces.get(aid, np.zeros(2))
        self.world.step()
        self.steps += 1

        leaving = dict(self._leaving)
        self._leaving.clear()
        self._joined.clear()
        reporting = self._ordered(set(self._in_physics) | set(leaving))
        rewards = self._rewards(reporting)
        obs = self._observations(list(self._in_physics))
        truncated = self.steps >= self.max_cycles
        extra = self._step_info()
        infos = {a: dict(extra) for a in reporting}
        for aid, (final_obs, why) in leaving.items():
            obs[aid] = final_obs
            infos[aid]["left"] = why
        terminations = {a: a in leaving for a in reporting}
        truncations = {a: truncated and a not in leaving for a in reporting}
        if truncated:
            self.agents = []
        else:
            self.agents = list(self._in_physics)
        return obs, rewards, terminations, truncations, infos

    # ================================================================ rendering
    def render(self):
        if self.render_mode is None:
            raise ValueError(
                "render() needs a render_mode; create the env with render_mode='rgb_array'"
            )
        from .render import MPECanvas

        if self._canvas is None:
            self._canvas = MPECanvas(self.world, self.continuous_actions)
        return self._canvas.render(self.render_mode, self.metadata["render_fps"])

    def close(self):
        if self._canvas is not None:
            self._canvas.close()
            self._canvas = None
