"""Who is in the team: slot ids up to capacity, membership, and validation.

Kept apart from the physics so the rules of joining and leaving can be read (and tested)
on their own. Every check runs before anything is changed, so a bad request raises one
`ValueError` and leaves the roster exactly as it was.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping


class Roster:
    """Slots ``<team>_<k>`` for ``k < capacity[team]`` and the set of current members.

    ``possible_agents`` is every slot in a fixed order (team by team, index ascending);
    ``members`` is who takes part in the next episode. Which members are *present* in the
    running episode is the env's business (dropout and mid-episode leaves).
    """

    def __init__(self, team_sizes: Mapping[str, int], capacity: int | Mapping[str, int],
                 teams: tuple[str, ...]):
        self.teams = tuple(teams)
        self.capacity = self._validate_capacity(capacity)
        self._validate_team_sizes(team_sizes)
        self._set_slots({f"{t}_{k}": t for t in self.teams for k in range(self.capacity[t])})
        self.members: set[str] = {
            f"{t}_{k}" for t in self.teams for k in range(int(team_sizes.get(t, 0)))
        }

    @classmethod
    def from_slots(cls, team_of: Mapping[str, str], members) -> Roster:
        """A roster over explicit slots (an env's declared `EntityTokenSpec`: any ids, in
        token order, each with its team), ``members`` present now."""
        roster = cls.__new__(cls)
        roster.teams = tuple(dict.fromkeys(team_of.values()))
        roster._set_slots(dict(team_of))
        roster.capacity = {t: len(s) for t, s in roster.slots_of_team.items()}
        roster.set_members(members)
        return roster

    def _set_slots(self, team_of: dict[str, str]) -> None:
        self.possible_agents = list(team_of)
        self.slot_index = {aid: i for i, aid in enumerate(self.possible_agents)}
        self.team_of = team_of
        self.slots_of_team = {t: [a for a in team_of if team_of[a] == t] for t in self.teams}

    # ----------------------------------------------------------------- validation
    def _validate_capacity(self, capacity) -> dict[str, int]:
        if isinstance(capacity, Mapping):
            unknown = set(capacity) - set(self.teams)
            if unknown:
                raise ValueError(
                    f"capacity names unknown team(s) {sorted(unknown)}; allowed teams: "
                    f"{list(self.teams)}"
                )
            caps = {t: capacity.get(t, 8) for t in self.teams}
        else:
            caps = {t: capacity for t in self.teams}
        for t, c in caps.items():
            if isinstance(c, bool) or not isinstance(c, int) or c < 1:
                raise ValueError(f"capacity for team {t!r} is {c!r}; it must be an int >= 1")
        return caps

    def _validate_team_sizes(self, team_sizes: Mapping[str, int]) -> None:
        if not isinstance(team_sizes, Mapping):
            raise ValueError(
                f"team_sizes must be a dict {{team: count}} over {list(self.teams)}, "
                f"got {team_sizes!r}"
            )
        for team, n in team_sizes.items():
            self.check_team(team)
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ValueError(f"team size for {team!r} is {n!r}; it must be an int >= 0")
            if n > self.capacity[team]:
                raise ValueError(
                    f"team size {n} for {team!r} exceeds its capacity {self.capacity[team]}; "
                    f"allowed: 0..{self.capacity[team]} (raise `capacity` to allow more)"
                )
        if sum(int(n) for n in team_sizes.values()) < 1:
            raise ValueError(f"team_sizes {dict(team_sizes)} has no agent; at least one is needed")

    def check_team(self, team) -> None:
        if team not in self.teams:
            raise ValueError(f"unknown team {team!r}; allowed teams: {list(self.teams)}")

    def check_agent_id(self, agent_id) -> None:
        if agent_id not in self.slot_index:
            raise ValueError(
                f"unknown agent id {agent_id!r}; allowed ids are the slots "
                f"{self.possible_agents[0]!r} … {self.possible_agents[-1]!r} "
                f"(see `possible_agents`)"
            )

    def set_members(self, members) -> None:
        """Replaces the members with an explicit list of slot ids (validated first)."""
        self.check_members(members)
        self.members = set(members)

    def check_members(self, members) -> None:
        """``members`` is a non-empty list of distinct slot ids."""
        if isinstance(members, str) or not isinstance(members, Iterable):
            raise ValueError(f"members must be a list of agent ids, got {members!r}")
        members = list(members)
        for aid in members:
            self.check_agent_id(aid)
        if len(set(members)) != len(members):
            raise ValueError(f"members {members} names an agent id twice")
        if not members:
            raise ValueError("members is empty; an episode needs at least one agent")

    def check_free(self, agent_id, team: str) -> None:
        """``agent_id`` is a slot of ``team`` that is not a member now."""
        self.check_agent_id(agent_id)
        if self.team_of[agent_id] != team:
            raise ValueError(f"agent id {agent_id!r} is a slot of team "
                             f"{self.team_of[agent_id]!r}, not of {team!r}")
        if agent_id in self.members:
            raise ValueError(f"cannot add {agent_id!r}: it is already in the roster")

    def check_removable(self, agent_id) -> None:
        """``agent_id`` is a member and not the last one (an episode needs one agent)."""
        self.check_agent_id(agent_id)
        if agent_id not in self.members:
            raise ValueError(
                f"cannot remove {agent_id!r}: it is not in the roster; current members: "
                f"{self.sorted_members()}"
            )
        if len(self.members) == 1:
            raise ValueError(
                f"cannot remove {agent_id!r}: it is the last agent in the roster and an "
                f"episode needs at least one; add another agent first"
            )

    # ----------------------------------------------------------------- queries
    def team_counts(self) -> dict[str, int]:
        return {t: sum(1 for m in self.members if self.team_of[m] == t) for t in self.teams}

    def sorted_members(self) -> list[str]:
        return sorted(self.members, key=self.slot_index.__getitem__)

    def has_free_slot(self, team: str, exclude: Iterable[str] = ()) -> bool:
        """Whether ``team`` has a slot that is neither a member nor in ``exclude``."""
        taken = self.members | set(exclude)
        return any(aid not in taken for aid in self.slots_of_team[team])

    def free_slot(self, team: str, exclude: Iterable[str] = ()) -> str:
        """Lowest slot of ``team`` that is neither a member nor in ``exclude``."""
        self.check_team(team)
        taken = self.members | set(exclude)
        for aid in self.slots_of_team[team]:
            if aid not in taken:
                return aid
        n = sum(1 for m in self.members if self.team_of[m] == team)
        extra = ""
        if n < self.capacity[team]:
            extra = (
                " (the free slots were used earlier in this episode, and RLlib does not let an "
                "agent id rejoin within one episode: join at the next reset instead)"
            )
        raise ValueError(
            f"cannot add to team {team!r}: it has {n} of {self.capacity[team]} slots "
            f"filled{extra}; raise `capacity` to allow more"
        )
