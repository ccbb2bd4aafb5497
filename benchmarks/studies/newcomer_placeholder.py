"""How long does an env-started newcomer act through the placeholder (issue 15)?

Finding Home 1g1r (capacity 3 per team) with ``arrival_prob`` p: agents come online in
the env copies on their own; each acts through the env runners' `__newcomer__`
placeholder until its own module exists there and its running episode ends. Counted on
the driver from the episodes themselves (each agent's steps whose module was the
placeholder), per newcomer, for the local env runner and for 2 remote env runners (which
sample while the learner updates, so their samples are one cycle old).

    python -m benchmarks.studies.newcomer_placeholder     # both set-ups, seeds 0 1 2

Writes `benchmarks/results/newcomer_placeholder.json` (no plot: a table of numbers).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import set_env_defaults

TINY = dict(hidden_dim=8, embedding_dim=4, num_heads=2, policy_feature_dim=16,
            value_feature_dim=8, block_hidden_dim=8)


def measure(num_env_runners: int, seed: int, episodes: int, p: float) -> dict:
    from rllib_roma import RoMA, RoMAConfig
    from rllib_roma.algorithms.roma.default_roma_rl_module import NEWCOMER_MODULE_ID

    steps: dict[str, int] = defaultdict(int)

    class Counting(RoMA):
        def _ingest(self, episodes, env_runner_results):
            for ep in episodes:
                for aid, sa in ep.agent_episodes.items():
                    if sa.module_id == NEWCOMER_MODULE_ID:
                        steps[aid] += len(sa)
            super()._ingest(episodes, env_runner_results)

    config = (RoMAConfig(algo_class=Counting)
              .environment("finding_home", env_config={"num_green": 1, "num_red": 1,
                                                       "capacity": 3, "arrival_prob": p})
              .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=2)
              .training(num_steps_sampled_before_learning_starts=100,
                        train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
              .dynamic_agents(few_shot_episodes=20, new_agent_init="all_mean")
              .debugging(seed=seed))
    algo = config.build_algo()
    try:
        while algo.dynamic_agents.episodes < episodes:
            algo.train()
        joins = [e for e in algo.dynamic_agents.events
                 if e["event"] == "join" and e["source"] == "env"]
    finally:
        algo.stop()
    newcomers = sorted({a for e in joins for a in e["new"]})
    return {"newcomers": newcomers, "placeholder_steps": {a: steps[a] for a in newcomers},
            "adopted_at_iteration": {a: e["iteration"] for e in joins for a in e["new"]}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--arrival-prob", type=float, default=0.5)
    args = p.parse_args()
    set_env_defaults()
    from rllib_roma.ray_setup import init_ray

    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    out = {"meta": {**base_metadata(), "episodes": args.episodes,
                    "arrival_prob": args.arrival_prob, "seeds": args.seeds}, "runs": {}}
    for runners in (0, 2):
        for seed in args.seeds:
            res = measure(runners, seed, args.episodes, args.arrival_prob)
            out["runs"][f"{runners}_runners/seed{seed}"] = res
            print(f"[{runners} remote runners, seed {seed}] placeholder steps per newcomer: "
                  f"{res['placeholder_steps']}", flush=True)
        steps = [s for k, r in out["runs"].items() if k.startswith(f"{runners}_")
                 for s in r["placeholder_steps"].values()]
        out[f"summary_{runners}_runners"] = {
            "newcomers": len(steps), "median_steps": float(np.median(steps)) if steps else None,
            "min_steps": min(steps, default=None), "max_steps": max(steps, default=None)}
        print(out[f"summary_{runners}_runners"], flush=True)
    (RESULTS / "newcomer_placeholder.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
