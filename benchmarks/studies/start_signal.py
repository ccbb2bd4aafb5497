"""How much one episode tells the parallel start search at 8g8r: the blocks of one long
search (400 own episodes) on a pretrained model, and the decisions its first N blocks give.

    python -m benchmarks.studies.start_signal --seed 10 --size 8g8r --episodes 400

Runs the default parallel search with ``init_search_total_episodes=--episodes`` (training
starts only after it), keeps every block (options worn, own returns), and refits each
newcomer's choice on the first N blocks with the additive fit and with per-option means.
``correct`` compares the choice with the option of the newcomer's own team — a diagnostic
that reads the team labels, which the search never does. Also reports the episode-return
spread and the fitted gap between the right and the wrong option (the signal-to-noise the
search works with). Writes ``--out``: ``start_signal.json`` (the default: the episodes
explore) and, with ``--greedy --out benchmarks/results/start_signal_greedy.json``, the same
with greedy search episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import init_worker, set_env_defaults


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=10)
    p.add_argument("--size", default="8g8r")
    p.add_argument("--episodes", type=int, default=400)
    p.add_argument("--greedy", action="store_true",
                   help="init_search_explore=False: the search's episodes act greedily")
    p.add_argument("--common-seeds", action="store_true",
                   help="init_search_common_seeds=True: every block replays the same seeds")
    p.add_argument("--out", default=str(RESULTS / "start_signal.json"))
    args = p.parse_args(argv)
    set_env_defaults()
    init_worker()
    from benchmarks.lib.evaluation import team_sizes
    from benchmarks.lib.models import pretrained
    from rllib_roma.algorithms.roma.roster import parallel_start_search as search_module

    kept = {}
    decide = search_module.ParallelStartSearch._decide

    def keep_blocks(self, agent):
        kept.update(blocks=[dict(b) for b in self.blocks], options=list(self.options))
        return decide(self, agent)

    search_module.ParallelStartSearch._decide = keep_blocks
    g, r = team_sizes(args.size)
    algo = pretrained("RoMA", args.seed, 4, {"adaptation_mode": "few_shot",
                                             "few_shot_episodes": 10 * args.episodes,
                                             "init_search_total_episodes": args.episodes,
                                             "init_search_explore": not args.greedy,
                                             "init_search_common_seeds": args.common_seeds})
    try:
        algo.add_agents("green", g - 2)
        algo.add_agents("red", r - 2)
        while algo.dynamic_agents.search is not None:
            algo.train()
    finally:
        algo.stop()
    blocks, options = kept["blocks"], kept["options"]
    agents = sorted({a for b in blocks for a in b["worn"]})
    team = {o: o.rsplit("_", 1)[0] for o in options}
    own = {a: [o for o in options if team[o] == a.rsplit("_", 1)[0]] for a in agents}
    returns = [x for b in blocks for x in b["returns"][agents[0]]]
    rows = []
    for n in sorted({len(blocks) // 8, len(blocks) // 4, len(blocks) // 2, len(blocks)}):
        for fit in ("additive", "per_option_means"):
            correct, gaps = [], []
            for a in agents:
                est = search_module.fit_own_effects(blocks[:n], a, options,
                                                    only_own=fit == "per_option_means")
                tried = {o: v for o, v in est.items() if v is not None}
                best = max(tried, key=tried.get)
                correct.append(best in own[a])
                right = [v for o, v in tried.items() if o in own[a]]
                wrong = [v for o, v in tried.items() if o not in own[a]]
                if right and wrong:
                    gaps.append(max(right) - max(wrong))
            rows.append({"blocks": n, "own_episodes": sum(
                len(b["returns"][agents[0]]) for b in blocks[:n]), "fit": fit,
                "correct": float(np.mean(correct)),
                "median_gap": float(np.median(gaps)) if gaps else None})
            print(rows[-1], flush=True)
    out = {**base_metadata(), "seed": args.seed, "size": args.size, "options": options,
           "explore": not args.greedy, "common_seeds": args.common_seeds,
           "episode_return_mean": float(np.mean(returns)),
           "episode_return_std": float(np.std(returns)), "rows": rows}
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
