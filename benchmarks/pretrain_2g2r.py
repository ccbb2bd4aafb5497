"""Stage 1 of the adaptation benchmark: train Finding Home 2g2r models, one per seed.

    python benchmarks/pretrain_2g2r.py --seeds 0 1 2 --episodes 2000

Same settings as the fixed-team benchmark (`learn_fixed_team.py`: RoMAConfig defaults, 4
envs per runner). Saves each seed's learner module weights (numpy state of every module,
``__shared__`` included) to ``benchmarks/results/.pretrained/2g2r_seed<s>.pkl``
(gitignored: a weight dump is an artifact, not a result) and the seed's greedy normalized
score to ``benchmarks/results/pretrain_2g2r.json``. Weights rather than a full checkpoint:
the adaptation runs rebuild the algorithm with their own settings and load these.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from run_metadata import base_metadata  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PRETRAINED = RESULTS / ".pretrained"
FH_2G2R = {"num_green": 2, "num_red": 2, "capacity": 8}


def weights_path(seed: int, tag: str = "") -> Path:
    return PRETRAINED / f"2g2r{tag}_seed{seed}.pkl"


def pretrain(seed: int, episodes: int, num_envs: int = 4, selector_lr=None,
             tag: str = "") -> dict:
    from rllib_roma import RoMAConfig
    from rllib_roma.anchors import normalized_score
    from rllib_roma.evaluation import evaluate

    algo = (RoMAConfig().environment("finding_home", env_config=FH_2G2R)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
            .training(selector_lr=selector_lr)
            .debugging(seed=seed)).build_algo()
    t0, done = time.perf_counter(), 0
    while done < episodes:
        result = algo.train()
        done = int(result["env_runners"]["num_env_steps_sampled_lifetime"]) // 25
        if result["training_iteration"] % 50 == 0:
            print(f"[pretrain seed {seed}] episodes {done}", flush=True)
    module = algo.learner_group._learner.module
    ev = evaluate(module, "finding_home", FH_2G2R, episodes=20)
    score = normalized_score("finding_home", "2g2r", ev["team_return"]["green"])
    state = algo.learner_group.get_state(components="learner/rl_module")
    PRETRAINED.mkdir(parents=True, exist_ok=True)
    weights_path(seed, tag).write_bytes(pickle.dumps(state["learner"]["rl_module"]))
    out = {"episodes": done, "train_seconds": round(time.perf_counter() - t0, 1),
           "greedy_team_return": ev["team_return"]["green"], "normalized_score": score}
    print(f"[pretrain seed {seed}] {out}", flush=True)
    algo.stop()
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--selector-lr", type=float, default=None,
                   help="RoMAConfig selector_lr (default: actor_lr / critic_lr)")
    p.add_argument("--tag", default="", help="weights file and JSON name suffix, e.g. _sel")
    args = p.parse_args(argv)
    import ray
    import torch

    import rllib_roma  # noqa: F401

    torch.set_num_threads(1)
    ray.init(num_cpus=1, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    path = RESULTS / f"pretrain_2g2r{args.tag}.json"
    for seed in args.seeds:
        result = pretrain(seed, args.episodes, selector_lr=args.selector_lr, tag=args.tag)
        # Read-merge-write per seed: several processes may pretrain different seeds.
        out = json.loads(path.read_text()) if path.exists() else {}
        if out.get("episodes") != args.episodes:
            out = {"seeds": {}}
        out.update({**base_metadata(), "episodes": args.episodes,
                    "selector_lr": args.selector_lr})
        out["seeds"][str(seed)] = result
        path.write_text(json.dumps(out, indent=1))
    ray.shutdown()


if __name__ == "__main__":
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # Ray on 127.0.0.1
    main()
