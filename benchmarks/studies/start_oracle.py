"""What a copy start can give at all: the newcomer score right after a join, with every
newcomer wearing a start picked by its *team label* (a diagnostic; RoMA's search never reads
it), against the starts the label-free search can choose from.

    python -m benchmarks.studies.start_oracle --sizes 3g3r 8g8r --seed 10

Per size, from the seed's pretrained 2g2r RoMA model, before any gradient step, on the
measure's fixed references (200 confirm episodes): ``mean`` (every newcomer at the mean of
all agents, the join's start), ``own_team_medoid`` (each wears the first old agent of its
team: a clone), ``own_team_second`` (its team's second old agent), ``own_team_spread``
(each wears its team's old agents in turn: fewer exact clones of one agent),
``other_team`` (each wears an old agent of the other team). If even
the label-picked copies stay below the target, no choice among the copies reaches it and the
gap must come from the gradient phase. Writes ``benchmarks/results/start_oracle.json``
(``--out``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import init_worker, set_env_defaults

OLD = {"green": ["green_0", "green_1"], "red": ["red_0", "red_1"]}


def measure_noise(algo, measure, size: str, newcomers, episodes: int) -> dict:
    """How precisely a k-episode evaluation reads the newcomer score at the current start:
    the per-episode spread of the team return in score units (the measure's fixed
    references), the standard error of a 40- and a 200-episode mean, and the means on the
    evaluation seeds' first 40 and all 200 against the confirm seeds'. With fixed seeds a
    small sample's error is the same at every evaluation point: a bias, not noise."""
    import numpy as np

    from benchmarks.lib.evaluation import CONFIRM_SEED, EVAL_SEED, fh_config, reference_key
    from rllib_roma.evaluation import play_episodes

    module = algo.learner_group._learner.module
    env_config = {**fh_config(size), "members": algo.dynamic_agents.members}
    teams = sorted({a.rsplit("_", 1)[0] for a in newcomers})

    def per_episode(seed):
        ref = measure.references[reference_key(episodes, seed)]
        out = play_episodes(module, "finding_home", env_config, episodes, seed)
        r = np.mean([out["team_return"][t] for t in teams], axis=0)
        return (r - ref["random"]) / (ref["scripted"] - ref["random"])

    ev, conf = per_episode(EVAL_SEED), per_episode(CONFIRM_SEED)
    std = float(np.std(np.concatenate([ev, conf]), ddof=1))
    return {"per_episode_std": std, "standard_error_40": std / 40 ** 0.5,
            "standard_error_200": std / episodes ** 0.5,
            "eval_seeds_first_40": float(np.mean(ev[:40])),
            "eval_seeds_200": float(np.mean(ev)), "confirm_seeds_200": float(np.mean(conf))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["3g3r", "8g8r"])
    p.add_argument("--seed", type=int, default=10)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--out", default=str(RESULTS / "start_oracle.json"))
    args = p.parse_args(argv)
    set_env_defaults()
    init_worker()
    from benchmarks.lib.evaluation import CONFIRM_SEED, EVAL_SEED, Measure, team_sizes
    from benchmarks.lib.models import pretrained

    out = {**base_metadata(), "seed": args.seed, "episodes": args.episodes, "sizes": {}}
    path = Path(args.out)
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
            measure.fix_references((args.episodes, CONFIRM_SEED), (args.episodes, EVAL_SEED))
            team = {a: a.rsplit("_", 1)[0] for a in newcomers}
            other = {"green": "red", "red": "green"}
            starts = {
                "mean": {a: ["green_0", "green_1", "red_0", "red_1"] for a in newcomers},
                "own_team_medoid": {a: [OLD[team[a]][0]] for a in newcomers},
                "own_team_second": {a: [OLD[team[a]][1]] for a in newcomers},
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
            for a, refs in starts["own_team_medoid"].items():
                lrn.init_agent_modules([a], refs)
            rows["own_team_medoid_measure_noise"] = measure_noise(
                algo, measure, size, newcomers, args.episodes)
            print(f"[start_oracle {size} seed {args.seed}] measure noise: "
                  f"{rows['own_team_medoid_measure_noise']}", flush=True)
            out["sizes"][size] = rows
        finally:
            algo.stop()
        path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
