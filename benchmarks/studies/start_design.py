"""How often the parallel start search picks a planted best option, on a synthetic game.

    python -m benchmarks.studies.start_design

Each episode's own return of every searcher is the team return: the sum of every searcher's
planted option effect (0 for its best option, -gap × U(0.5, 1.5) for each other) plus
N(0, sigma) noise; 4 episodes per block, 100 episodes (25 blocks), as in a default 2g2r
join. For each (newcomers, options) it reports the share of newcomers that found their
planted option, over 40 seeds, with the option orders drawn balanced
(`ParallelStartSearch._draw`) and purely at random (each round's order as drawn). Writes
``benchmarks/results/start_design.json``.
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from rllib_roma.algorithms.roma.roster.parallel_start_search import ParallelStartSearch

CASES = [(2, 5), (4, 5), (6, 4), (12, 2), (12, 3)]
NOISE = [1.0, 2.0]
SEEDS = range(40)


class RandomOrderSearch(ParallelStartSearch):
    """The same search with each round's random order as drawn (no balancing)."""

    def _draw(self, agent, drawn=None):
        return super()._draw(agent, None)


def play(cls, num_new: int, num_options: int, gap: float, sigma: float, seed: int) -> float:
    rng = np.random.default_rng(1000 + seed)
    options = [f"o{k}" for k in range(num_options)]
    best = {f"n{i}": options[rng.integers(num_options)] for i in range(num_new)}
    effect = {a: {o: 0.0 if o == best[a] else -gap * rng.uniform(0.5, 1.5) for o in options}
              for a in best}
    search = cls(options, 100, seed=seed)
    worn = dict(search.add_agents(list(best), []))
    while not search.done:
        for _ in range(4):
            team = sum(effect[a][worn[a]] for a in best) + rng.normal(0, sigma)
            search.record_episode({a: team for a in search.undecided()})
        worn.update(search.step())
    return float(np.mean([search.chosen[a] == best[a] for a in best]))


def main():
    rows = []
    for num_new, num_options in CASES:
        for sigma in NOISE:
            row = {"newcomers": num_new, "options": num_options, "gap": 1.0, "sigma": sigma}
            for name, cls in (("balanced", ParallelStartSearch),
                              ("random_order", RandomOrderSearch)):
                row[name] = float(np.mean([play(cls, num_new, num_options, 1.0, sigma, s)
                                           for s in SEEDS]))
            rows.append(row)
            print(row, flush=True)
    out = {**base_metadata(), "seeds": list(SEEDS), "episodes_per_block": 4,
           "total_episodes": 100, "rows": rows}
    (RESULTS / "start_design.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
