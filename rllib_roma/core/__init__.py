"""The neutral layer that the algorithms, the bundled envs and a user's env all share:
the entity-token contract an env declares (`entity_tokens`), the roster of agent slots
(`roster`) and the roster schedule (`schedule`). It imports nothing else of rllib_roma."""

from rllib_roma.core.entity_tokens import (
    EntityTokenSpec,
    find_spec_provider,
    read_spec,
    validate_spec,
)
from rllib_roma.core.roster import Roster
from rllib_roma.core.schedule import (
    ScheduleEntry,
    entries_at,
    parse_schedule,
    split_by_applier,
)

__all__ = ["EntityTokenSpec", "Roster", "ScheduleEntry", "entries_at", "find_spec_provider",
           "parse_schedule", "read_spec", "split_by_applier", "validate_spec"]
