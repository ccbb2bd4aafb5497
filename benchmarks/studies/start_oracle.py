"""What a copy start can give at all: the newcomer score right after a join, with every
newcomer wearing a start picked by its *team label* (a diagnostic; RoMA's search never reads
it), against the starts the label-free search can choose from.

    python -m benchmarks.studies.start_oracle --sizes 3g3r 8g8r --seed 10

Per size, from the seed's pretrained 2g2r RoMA model, before any gradient step, on the
measure's fixed references (200 confirm episodes): ``mean`` (every newcomer at the mean of
all agents, the join's start), ``own_team_medoid`` (each wears the first old agent of its
team: a clone), ``own_team_spread`` (each wears its team's old agents in turn: fewer exact
clones of one agent), ``other_team`` (each wears an old agent of the other team). If even
the label-picked copies stay below the target, no choice among the copies reaches it and the
gap must come from the gradient phase. Writes ``benchmarks/results/start_oracle.json``.
"""

from __future__ import annotations

import argparse
import json

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import init_worker, set_env_defaults

OLD = {"green": ["green_0", "green_1"], "red": ["red_0", "red_1"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["3g3r", "8g8r"])
    p.add_argument("--seed", type=int, default=10)
    p.add_argument("--episodes", type=int, default=200)
    args = p.parse_args(argv)
    set_env_defaults()
    init_worker()
    from benchmarks.lib.evaluation import CONFIRM_SEED, Measure, team_sizes
    from benchmarks.lib.models import pretrained

    out = {**base_metadata(), "seed": args.seed, "episodes": args.episodes, "sizes": {}}
    path = RESULTS / "start_oracle.json"
    for size in args.sizes:
        g, r = team_sizes(size)
        algo = pretrained("RoMA", args.seed, 4, {"new_agent_init": "all_mean",
                                                 "adaptation_mode": "few_shot"})
        try:
            algo.add_agents("green", g - 2)
            algo.add_agents("red", r - 2)
            lrn = algo.learner_group._learner
            newcomers = [a for a in algo.dynamic_agents.members
                         if a not in ("green_0", "green_1", "red_0", "red_1")]
            measure = Measure(algo, size, newcomers)
            measure.fix_references((args.episodes, CONFIRM_SEED))
            team = {a: a.rsplit("_", 1)[0] for a in newcomers}
            other = {"green": "red", "red": "green"}
            starts = {
                "mean": {a: ["green_0", "green_1", "red_0", "red_1"] for a in newcomers},
                "own_team_medoid": {a: [OLD[team[a]][0]] for a in newcomers},
                "own_team_spread": {a: [OLD[team[a]][i % 2]]
                                    for i, a in enumerate(newcomers)},
                "other_team": {a: [OLD[other[team[a]]][0]] for a in newcomers}}
            rows = {}
            for name, start in starts.items():
                for a, refs in start.items():
                    lrn.init_agent_modules([a], refs)
                m = measure(args.episodes, CONFIRM_SEED)
                rows[name] = {k: m[k] for k in ("newcomer_score", "team_score",
                                                "old_agents_drift")}
                print(f"[start_oracle {size} seed {args.seed}] {name}: {rows[name]}",
                      flush=True)
            out["sizes"][size] = rows
        finally:
            algo.stop()
        path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
