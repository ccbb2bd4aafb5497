"""The "search" start of a joining agent: try on the existing agents' identities, keep the
one that earns the most.

Why: a newcomer's type is not in its observation, so its ID embedding must say it. Its
gradient few-shot alone is unreliable (from the all-agents mean, newcomer scores 0.19 →
0.35, 0.50 → 0.17, 0.40 → 0.68 over 1000 episodes at 3g3r, `benchmarks/studies/few_shot.py`):
the policy follows the frozen critic, which does not know the newcomer yet. The shared layers
already know every *existing* identity, though. So each newcomer in turn wears each
option for ``episodes_per_option`` training episodes — the mean of all agents (its
start) and then a copy of each existing agent's own parameters (embeddings and
selectors) — and keeps the option with the highest mean return of its own. What decides
is the newcomer's own reward, never its team label.

This class only keeps the books (which agent wears what, the returns seen); the driver
(`dynamic_agents.DynamicAgents`) applies the options on the learner(s) and runners.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The option that is the newcomer's own start (the mean of all agents at its join).
MEAN = "mean"


class StartSearch:
    design = "sequential"

    def __init__(self, candidates, episodes_per_option: int):
        self.options = [MEAN, *candidates]
        self.episodes_per_option = episodes_per_option
        self.agents: list[str] = []          # still to decide; agents[0] is being tried
        self.mean_of: dict[str, list[str]] = {}
        self.index = 0                       # option that agents[0] wears now
        self.returns: dict[str, dict[str, list[float]]] = {}
        self.chosen: dict[str, str] = {}

    # ------------------------------------------------------------------ queries
    @property
    def done(self) -> bool:
        return not self.agents

    @property
    def current(self) -> tuple[str, str] | None:
        """(agent, option) being tried now."""
        return (self.agents[0], self.options[self.index]) if self.agents else None

    def undecided(self) -> list[str]:
        return list(self.agents)

    def summary(self) -> dict[str, dict[str, float | None]]:
        """Per agent, the mean own return of each option (None: not tried)."""
        return {a: {o: (float(np.mean(r)) if r else None) for o, r in by.items()}
                for a, by in self.returns.items()}

    # ------------------------------------------------------------------ updates
    def add_agents(self, agents, mean_of) -> list[tuple[str, str]]:
        """New joiners wait their turn wearing their start (the mean of ``mean_of``, which
        they wear already: nothing to apply)."""
        for a in agents:
            if a not in self.agents and a not in self.chosen:
                self.agents.append(a)
                self.mean_of[a] = list(mean_of)
                self.returns[a] = {o: [] for o in self.options}
        return []

    def record_episode(self, own_returns: dict[str, float]) -> None:
        """One finished episode's own returns; only the agent being tried counts."""
        if self.current is not None and self.current[0] in own_returns:
            self.record({self.current[0]: own_returns[self.current[0]]})

    def record(self, agent_returns: dict[str, float]) -> None:
        """Own episode returns of the agent being tried (other agents' are ignored)."""
        if self.current is None:
            return
        agent, option = self.current
        if agent in agent_returns:
            self.returns[agent][option].append(float(agent_returns[agent]))

    def step(self) -> list[tuple[str, str]]:
        """Moves on once the current option has its episodes. Returns the (agent,
        option) pairs to apply now: the next option, or an agent's final choice."""
        if self.current is None:
            return []
        agent, option = self.current
        if len(self.returns[agent][option]) < self.episodes_per_option:
            return []
        if self.index + 1 < len(self.options):
            self.index += 1
            return [(agent, self.options[self.index])]
        return self._decide()

    def finish_now(self) -> list[tuple[str, str]]:
        """The few-shot budget ran out: every agent keeps the best option it has tried
        (its start if it has tried none)."""
        out = []
        while self.agents:
            out += self._decide()
        return out

    def leave(self, agent: str) -> list[tuple[str, str]]:
        """``agent`` left before its search ended: it keeps the best option it has tried
        (the current one's returns so far count), or its start if it has tried none.
        Returns what to apply now."""
        if agent not in self.agents:
            return []
        if self.agents[0] == agent:
            return self._decide()
        self.agents.remove(agent)
        self.chosen[agent] = MEAN                 # waiting agents wear their start
        return []

    def forget(self, module_id: str) -> list[tuple[str, str]]:
        """``module_id``'s module was removed: no agent searches with it any more, and it
        is no option or part of a mean. Returns what to apply now (the current agent
        moves on if it wore the removed option)."""
        out = self.leave(module_id)
        for refs in self.mean_of.values():
            if module_id in refs:
                refs.remove(module_id)
        if module_id not in self.options[1:]:
            return out
        k = self.options.index(module_id)
        self.options.pop(k)
        for by in self.returns.values():
            by.pop(module_id, None)
        if self.agents and k < self.index:
            self.index -= 1
        elif self.agents and k == self.index:
            if self.index < len(self.options):
                return out + [(self.agents[0], self.options[self.index])]
            return out + self._decide()
        return out

    def _decide(self) -> list[tuple[str, str]]:
        agent = self.agents.pop(0)
        tried = {o: np.mean(r) for o, r in self.returns[agent].items() if r}
        best = max(tried, key=tried.get) if tried else MEAN
        self.chosen[agent] = best
        self.index = 0
        return [(agent, best)]

    # ------------------------------------------------------------------ checkpoints
    def get_state(self) -> dict[str, Any]:
        return {"design": self.design, "options": self.options,
                "episodes_per_option": self.episodes_per_option, "agents": self.agents,
                "mean_of": self.mean_of, "index": self.index,
                "returns": self.returns, "chosen": self.chosen}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> StartSearch:
        search = cls(state["options"][1:], state["episodes_per_option"])
        search.agents = list(state["agents"])
        search.mean_of = {a: list(m) for a, m in state["mean_of"].items()}
        search.index = state["index"]
        search.returns = {a: {o: list(r) for o, r in by.items()}
                          for a, by in state["returns"].items()}
        search.chosen = dict(state["chosen"])
        return search
