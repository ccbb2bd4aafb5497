"""``few_shot_check_episodes``: a few-shot phase that keeps what its start found.

Why: at the phase lr a newcomer's own parameters can step away from a good start and back
(Adam moves every coordinate by about the lr), so a user who looks between two updates
may find it far below where its start search put it. Here every learner update of a
learning agent is checked before anyone looks: right after the updates its agents play
greedy episodes on fixed reset seeds (the same seeds at every check, so two checks differ
by the parameters, not the placements), and an agent whose own return there is below its
best check goes back to the parameters of that check (`RoMATorchLearner.keep_or_restore`).
Its first check is before its first update: its start is the first best.

Only own returns on the agent's own episodes decide, as in the start search. The driver's
half lives here; `RoMA._check_newcomers` plays the episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Base of the env reset seeds of the checks' episodes (not the start search's: those
#: picked the start, so its return on them is biased up).
CHECK_RESET_SEED = 91_000_000


class NewcomerCheck:
    """Each learning agent's best check return; decides keep or restore per agent."""

    def __init__(self, episodes: int, seed: int = 0):
        self.episodes = int(episodes)
        self.reset_seed = CHECK_RESET_SEED + int(seed)
        self.best: dict[str, float] = {}

    @property
    def enabled(self) -> bool:
        return self.episodes > 0

    def unchecked(self, learning) -> list[str]:
        """Learning agents without a first check (their start's return) yet."""
        return [a for a in learning if a not in self.best]

    def judge(self, returns: dict[str, list[float]], learning) -> tuple[list, list]:
        """(agents that keep their parameters as they are, agents that go back to their
        best) from each one's own returns in the check's episodes. Agents that no longer
        learn are forgotten; one without an episode in the check is neither."""
        learning = set(learning)
        self.best = {a: b for a, b in self.best.items() if a in learning}
        keep, restore = [], []
        for agent in sorted(learning):
            if not returns.get(agent):
                continue
            score = float(np.mean(returns[agent]))
            if agent not in self.best or score >= self.best[agent]:
                self.best[agent] = score
                keep.append(agent)
            else:
                restore.append(agent)
        return keep, restore

    def get_state(self) -> dict[str, Any]:
        return {"best": dict(self.best)}

    def set_state(self, state: dict[str, Any] | None) -> None:
        self.best = dict((state or {}).get("best") or {})
