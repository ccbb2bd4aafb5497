"""Declarative roster changes from the env config.

An entry is a dict::

    {"at_episode": 500, "join": {"green": 1}}          # joins at the reset of episode 500
    {"at_episode": 800, "leave": ["red_1"]}            # leaves before episode 800 starts
    {"at_episode": 3, "at_step": 10, "join": {"red": 1}}  # joins after step 10 of episode 3

``at_episode`` counts the resets of this env instance from 0 (RLlib's env checker resets
once on construction, which counts). ``at_step`` (optional, 1 … max_cycles-1) makes the
change happen mid-episode, after that many steps.

``"by"`` (optional) says who applies an entry when a trainer runs the env: ``"algorithm"``
(the default: RoMA takes the entry over and applies it from the driver, modules first) or
``"env"`` (each env copy applies it itself, as an env started by no one would: for RoMA an
env-started join). An env on its own applies every entry.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

_ALLOWED_KEYS = {"at_episode", "at_step", "join", "leave", "by"}
#: Who applies an entry under a trainer (see the module docstring).
APPLIERS = ("algorithm", "env")


@dataclass(frozen=True)
class ScheduleEntry:
    at_episode: int
    at_step: int | None = None  # None: at the reset that starts the episode
    join: dict[str, int] = field(default_factory=dict)
    leave: tuple[str, ...] = ()
    by: str = "algorithm"


def _nonneg_int(value, name: str, entry, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(
            f"schedule entry {entry!r}: {name}={value!r} is not allowed; it must be an "
            f"int >= {minimum}"
        )
    return value


def parse_schedule(schedule, teams: Sequence[str], possible_agents: Sequence[str],
                   max_cycles: int | None) -> list[ScheduleEntry]:
    """Validates every entry up front so a malformed schedule fails at construction."""
    if schedule is None:
        return []
    if isinstance(schedule, Mapping) or not isinstance(schedule, Sequence):
        raise ValueError(
            f"schedule must be a list of entries like {{'at_episode': 5, 'join': {{'green': 1}}}}"
            f", got {schedule!r}"
        )
    entries = []
    for entry in schedule:
        if not isinstance(entry, Mapping):
            raise ValueError(f"schedule entry {entry!r} is not a dict")
        unknown = set(entry) - _ALLOWED_KEYS
        if unknown:
            raise ValueError(
                f"schedule entry {dict(entry)!r} has unknown key(s) {sorted(unknown)}; "
                f"allowed keys: {sorted(_ALLOWED_KEYS)}"
            )
        if "at_episode" not in entry:
            raise ValueError(f"schedule entry {dict(entry)!r} needs an 'at_episode'")
        if "join" not in entry and "leave" not in entry:
            raise ValueError(f"schedule entry {dict(entry)!r} needs a 'join' or a 'leave'")
        at_episode = _nonneg_int(entry["at_episode"], "at_episode", entry)
        at_step = entry.get("at_step")
        if at_step is not None:
            at_step = _nonneg_int(at_step, "at_step", entry, minimum=1)
            if max_cycles is not None and at_step >= max_cycles:
                raise ValueError(
                    f"schedule entry {dict(entry)!r}: at_step={at_step} is not allowed; "
                    f"episodes last {max_cycles} steps, so it must be in 1..{max_cycles - 1}"
                )
        join = entry.get("join", {})
        if not isinstance(join, Mapping):
            raise ValueError(
                f"schedule entry {dict(entry)!r}: 'join' must be a dict {{team: count}}"
            )
        for team, n in join.items():
            if team not in teams:
                raise ValueError(
                    f"schedule entry {dict(entry)!r}: unknown team {team!r}; allowed teams: "
                    f"{list(teams)}"
                )
            _nonneg_int(n, f"join[{team!r}]", entry, minimum=1)
        leave = entry.get("leave", [])
        if isinstance(leave, str) or not isinstance(leave, Sequence):
            raise ValueError(
                f"schedule entry {dict(entry)!r}: 'leave' must be a list of agent ids"
            )
        for aid in leave:
            if aid not in possible_agents:
                raise ValueError(
                    f"schedule entry {dict(entry)!r}: unknown agent id {aid!r}; allowed ids "
                    f"are the slots {possible_agents[0]!r} … {possible_agents[-1]!r}"
                )
        by = entry.get("by", "algorithm")
        if by not in APPLIERS:
            raise ValueError(f"schedule entry {dict(entry)!r}: by={by!r} is not allowed; "
                             f"allowed: {list(APPLIERS)}")
        entries.append(ScheduleEntry(at_episode, at_step, dict(join), tuple(leave), by))
    # Stable order: by time, reset-time entries of an episode before its mid-episode ones.
    entries.sort(key=lambda e: (e.at_episode, -1 if e.at_step is None else e.at_step))
    return entries


def entries_at(entries: Sequence[ScheduleEntry], episode: int,
               step: int | None) -> list[ScheduleEntry]:
    return [e for e in entries if e.at_episode == episode and e.at_step == step]


def split_by_applier(schedule) -> tuple[list, list]:
    """A raw schedule (list of entry dicts) → (the algorithm's entries, the env's)."""
    entries = list(schedule or [])
    env = [e for e in entries if isinstance(e, Mapping) and e.get("by") == "env"]
    return [e for e in entries if not (isinstance(e, Mapping) and e.get("by") == "env")], env
