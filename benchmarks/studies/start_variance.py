"""Where the spread of an 8g8r team return comes from: placements or one newcomer's option.

    python -m benchmarks.studies.start_variance --seed 10

From the seed's pretrained 2g2r RoMA model at 8g8r, every newcomer on a copy of its own
team's old agent (picked by label: a diagnostic), greedy, 200 fixed placements: the spread
of the team return over placements; then one newcomer switched to the other team's copy
on the same placements: the paired difference (its mean is the signal one option gives
the start search, its std what is left when placements are shared). Writes
``benchmarks/results/start_variance.json``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import init_worker, set_env_defaults


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=10)
    p.add_argument("--episodes", type=int, default=200)
    args = p.parse_args(argv)
    set_env_defaults()
    init_worker()
    from benchmarks.lib.evaluation import CONFIRM_SEED, fh_config
    from benchmarks.lib.models import pretrained
    from rllib_roma.evaluation import play_episodes

    algo = pretrained("RoMA", args.seed, 4, {"new_agent_init": "all_mean",
                                             "adaptation_mode": "few_shot"})
    try:
        algo.add_agents("green", 6)
        algo.add_agents("red", 6)
        lrn = algo.learner_group._learner
        new = [a for a in algo.dynamic_agents.members
               if a not in ("green_0", "green_1", "red_0", "red_1")]
        for a in new:
            lrn.init_agent_modules([a], ["green_0" if a.startswith("green") else "red_1"])
        cfg = {**fh_config("8g8r"), "members": algo.dynamic_agents.members}

        def returns():
            return np.array(play_episodes(lrn.module, "finding_home", cfg, args.episodes,
                                          CONFIRM_SEED)["team_return"]["green"])

        right = returns()
        lrn.init_agent_modules([new[0]], ["red_1"])
        one_wrong = returns()
    finally:
        algo.stop()
    diff = one_wrong - right
    out = {**base_metadata(), "seed": args.seed, "episodes": args.episodes,
           "switched": new[0], "right_mean": float(right.mean()),
           "right_std_over_placements": float(right.std()),
           "one_wrong_mean": float(one_wrong.mean()),
           "paired_difference_mean": float(diff.mean()),
           "paired_difference_std": float(diff.std())}
    print(out, flush=True)
    (RESULTS / "start_variance.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
