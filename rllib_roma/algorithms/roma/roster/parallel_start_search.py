"""The parallel "search" start: every newcomer tries its options at the same time, and an
additive least-squares fit over a randomised design says which option earned the most.

Why: the sequential search (`start_search.py`) tries one newcomer and one option at a time,
so it costs newcomers × options × ``init_search_episodes`` episodes: 200 at 3g3r, over a
thousand at 8g8r, longer than the few-shot budget. Here all undecided newcomers wear an
option in every *block* (one training iteration: the runners play with one set of weights)
and switch together at the next. Each newcomer goes through its options in rounds, each
round a fresh random order (seeded per agent and round, so a resume draws the same design),
independently of the others; so across blocks every newcomer's option is close to
orthogonal to every other's.

The estimate. In team rewards (Finding Home: every agent gets the team's reward) a
newcomer's own return also moves with the other newcomers' options. So for newcomer ``a``
each block's mean own return is fit by least squares on an intercept plus dummy columns of
``a``'s option *and every other searcher's option* in that block (an additive model); ``a``
keeps the option with the largest fitted effect. When the blocks are too few for that many
unknowns (rank-deficient design, or no residual degree of freedom), the fit keeps only
``a``'s own option, which is the plain per-option mean: unbiased under the randomised
design, only noisier. Only own returns and parameters decide: never a team label.

A newcomer is decided once it has ``total_episodes`` own episodes in closed blocks and has
worn every option at least once; all newcomers of one join are decided together, whatever
their number. `DynamicAgents` picks how many options there are (`options_for`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rllib_roma.algorithms.roma.roster.start_search import MEAN

#: Residual degrees of freedom the additive fit keeps (the option cap leaves this many).
RESIDUAL_DOF = 4


def max_options(num_searchers: int, blocks: int) -> int:
    """The most options per newcomer that keep the additive fit of ``num_searchers``
    newcomers determined in ``blocks`` blocks (1 + n (K - 1) unknowns, plus
    `RESIDUAL_DOF`); at least 2, or there is nothing to choose."""
    return max(2, 1 + (blocks - 1 - RESIDUAL_DOF) // max(1, num_searchers))


class ParallelStartSearch:
    design = "parallel"

    def __init__(self, options, total_episodes: int, seed: int = 0):
        if len(options) < 1:
            raise ValueError("a start search needs at least one option")
        self.options = list(options)
        self.total_episodes = int(total_episodes)
        self.seed = int(seed)
        self.joined: list[str] = []          # every agent that ever searched (rng index)
        self.agents: list[str] = []          # undecided, in join order
        self.mean_of: dict[str, list[str]] = {}
        self.worn: dict[str, str] = {}       # option each undecided agent wears now
        self.rounds: dict[str, int] = {}     # rounds drawn per agent
        self.queue: dict[str, list[str]] = {}   # rest of each agent's current round
        self.block: dict[str, list[float]] = {}  # own returns in the open block
        self.blocks: list[dict[str, Any]] = []   # closed: {"worn": {...}, "returns": {...}}
        self.chosen: dict[str, str] = {}
        self.estimates: dict[str, dict[str, float | None]] = {}

    # ------------------------------------------------------------------ queries
    @property
    def done(self) -> bool:
        return not self.agents

    def undecided(self) -> list[str]:
        return list(self.agents)

    def summary(self) -> dict[str, dict[str, float | None]]:
        """Per decided agent, the fitted own return of each option (None: never worn)."""
        return {a: dict(e) for a, e in self.estimates.items()}

    def episodes_of(self, agent: str) -> int:
        return sum(len(b["returns"].get(agent, [])) for b in self.blocks)

    # ------------------------------------------------------------------ updates
    def add_agents(self, agents, mean_of) -> list[tuple[str, str]]:
        """New searchers; returns the option each wears from now (its first draw)."""
        out = []
        for a in agents:
            if a in self.agents or a in self.chosen:
                continue
            self.joined.append(a)
            self.agents.append(a)
            self.mean_of[a] = list(mean_of)
            self.rounds[a], self.queue[a] = 0, []
            self.worn[a] = self._draw(a)
            out.append((a, self.worn[a]))
        return out

    def record_episode(self, own_returns: dict[str, float]) -> None:
        """One finished episode: the own return of every searcher that played in it."""
        for a, r in own_returns.items():
            if a in self.worn:
                self.block.setdefault(a, []).append(float(r))

    def step(self) -> list[tuple[str, str]]:
        """After an iteration: closes the block if it saw any episode, decides the agents
        that have their episodes, and draws everyone else's next option. Returns the
        (agent, option) pairs whose option changed (a final choice included)."""
        if not self.block:
            return []
        self.blocks.append({"worn": dict(self.worn),
                            "returns": {a: list(r) for a, r in self.block.items()}})
        self.block = {}
        out, drawn = [], {}
        for a in list(self.agents):
            tried = {o for b in self.blocks if a in b["returns"] for o in [b["worn"][a]]}
            if self.episodes_of(a) >= self.total_episodes and tried >= set(self.options):
                out += self._decide(a)
                continue
            option = drawn[a] = self._draw(a, drawn)
            if option != self.worn[a]:
                out.append((a, option))
            self.worn[a] = option
        return out

    def finish_now(self) -> list[tuple[str, str]]:
        """The few-shot budget ran out: every searcher keeps its best option so far."""
        self._close_partial_block()
        return [pair for a in list(self.agents) for pair in self._decide(a)]

    def leave(self, agent: str) -> list[tuple[str, str]]:
        """``agent`` left during its search: it keeps its best option so far."""
        if agent not in self.agents:
            return []
        self._close_partial_block()
        return self._decide(agent)

    def forget(self, module_id: str) -> list[tuple[str, str]]:
        """``module_id``'s module was removed: it searches no more and is no option or part
        of a mean; an agent wearing it moves on to its next option."""
        out = []
        if module_id in self.agents:
            self.agents.remove(module_id)
            for store in (self.worn, self.queue, self.block):
                store.pop(module_id, None)
        for refs in self.mean_of.values():
            if module_id in refs:
                refs.remove(module_id)
        if module_id in self.options and len(self.options) > 1:
            self.options.remove(module_id)
            for a in self.agents:
                self.queue[a] = [o for o in self.queue[a] if o != module_id]
                if self.worn[a] == module_id:
                    self.worn[a] = self._draw(a)
                    out.append((a, self.worn[a]))
        return out

    # ------------------------------------------------------------------ internals
    def _draw(self, agent: str, drawn: dict[str, str] | None = None) -> str:
        """``agent``'s next option: one still left in its round (a fresh random order when
        none is), the one that has met the options ``drawn`` for the others in this block
        least often in the closed blocks (ties: the round's order). So every pair of
        searchers' options stays close to balanced, which keeps their columns of the
        additive fit close to orthogonal. On a synthetic game (`benchmarks/studies/
        start_design.py`, 25 blocks, 40 seeds) 12 newcomers with 2 options found their
        planted option 99.6 % of the time, against 87 % with each round's random order
        as drawn; 4 newcomers with 5 options 91 % against 79 %."""
        if not self.queue[agent]:
            rng = np.random.default_rng([self.seed, self.joined.index(agent),
                                         self.rounds[agent]])
            self.queue[agent] = [self.options[i] for i in rng.permutation(len(self.options))]
            self.rounds[agent] += 1
        if drawn:
            def met(option):
                return sum(b["worn"].get(agent) == option and b["worn"].get(other) == theirs
                           for b in self.blocks for other, theirs in drawn.items())
            pick = min(range(len(self.queue[agent])),
                       key=lambda i: (met(self.queue[agent][i]), i))
            return self.queue[agent].pop(pick)
        return self.queue[agent].pop(0)

    def _close_partial_block(self) -> None:
        if self.block:
            self.blocks.append({"worn": dict(self.worn),
                                "returns": {a: list(r) for a, r in self.block.items()}})
            self.block = {}

    def _decide(self, agent: str) -> list[tuple[str, str]]:
        self.estimates[agent] = fit_own_effects(self.blocks, agent, self.options,
                                                self.chosen)
        tried = {o: v for o, v in self.estimates[agent].items() if v is not None}
        best = max(tried, key=tried.get) if tried else \
            (MEAN if MEAN in self.options else self.options[0])
        self.chosen[agent] = best
        self.agents.remove(agent)
        for store in (self.worn, self.queue, self.block):
            store.pop(agent, None)
        return [(agent, best)]

    # ------------------------------------------------------------------ checkpoints
    def get_state(self) -> dict[str, Any]:
        return {"design": self.design, "options": self.options,
                "total_episodes": self.total_episodes, "seed": self.seed,
                "joined": self.joined, "agents": self.agents, "mean_of": self.mean_of,
                "worn": self.worn, "rounds": self.rounds, "queue": self.queue,
                "block": self.block, "blocks": self.blocks, "chosen": self.chosen,
                "estimates": self.estimates}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> ParallelStartSearch:
        s = cls(state["options"], state["total_episodes"], state["seed"])
        s.joined, s.agents = list(state["joined"]), list(state["agents"])
        s.mean_of = {a: list(m) for a, m in state["mean_of"].items()}
        s.worn, s.rounds = dict(state["worn"]), dict(state["rounds"])
        s.queue = {a: list(q) for a, q in state["queue"].items()}
        s.block = {a: list(r) for a, r in state["block"].items()}
        s.blocks = [{"worn": dict(b["worn"]), "returns": {a: list(r) for a, r in
                                                           b["returns"].items()}}
                    for b in state["blocks"]]
        s.chosen = dict(state["chosen"])
        s.estimates = {a: dict(e) for a, e in state["estimates"].items()}
        return s


def fit_own_effects(blocks, agent: str, options, chosen=None,
                    only_own: bool = False) -> dict[str, float | None]:
    """``agent``'s fitted mean own return per option over the closed ``blocks`` it played
    in (None: an option it never wore). Additive least squares on every searcher's option
    (see the module docstring); the own-option-only fit where that is not determined.
    Another agent absent from a block's ``worn`` (not searching then) counts at one extra
    level, its ``chosen`` option or "absent". ``only_own``: the per-option means."""
    chosen = chosen or {}
    rows = [b for b in blocks if agent in b["returns"] and b["returns"][agent]]
    out: dict[str, float | None] = {o: None for o in options}
    if not rows:
        return out
    y = np.array([np.mean(b["returns"][agent]) for b in rows])
    own = [b["worn"][agent] for b in rows]
    # Options removed since (their module went) still explain the blocks they were worn
    # in; only today's options are reported.
    levels = [o for o in options if o in own] + sorted(set(own) - set(options))
    others = sorted({a for b in rows for a in b["worn"] if a != agent})

    def level(b, a):
        return b["worn"].get(a, f"chosen:{chosen.get(a, 'absent')}")

    def dummies(values):
        cats = sorted(set(values), key=values.index)
        return np.array([[v == c for c in cats[1:]] for v in values], dtype=float)

    own_cols = np.array([[o == c for c in levels[1:]] for o in own], dtype=float)
    full = [np.ones((len(rows), 1)), own_cols.reshape(len(rows), -1)]
    full += [dummies([level(b, a) for b in rows]).reshape(len(rows), -1) for a in others]
    x = np.concatenate(full, axis=1)
    if only_own or np.linalg.matrix_rank(x) < x.shape[1] or x.shape[0] <= x.shape[1]:
        x = np.concatenate(full[:2], axis=1)       # own option only: per-option means
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    effect = {levels[0]: 0.0, **{c: float(coef[1 + i]) for i, c in enumerate(levels[1:])}}
    # Centre on the blocks played: the fitted return had every block worn option o.
    base = float(np.mean(y)) - float(np.mean([effect[o] for o in own]))
    for o in levels:
        if o in out:
            out[o] = base + effect[o]
    return out
