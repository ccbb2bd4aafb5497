"""Stage 1 of the reproduction: train the models that joins start from, one per seed.

    python -m benchmarks.reproduction.pretrain_2g2r --seeds 0 1 2 --episodes 2000
    python -m benchmarks.reproduction.pretrain_2g2r --algo MATD3Attention --seeds 0 1 2
    python -m benchmarks.reproduction.pretrain_2g2r --algo MAAC --seeds 0 1 2
    python -m benchmarks.reproduction.pretrain_2g2r --env predator_prey --episodes 6000 \
        --seeds 0 1 2 3 4

Same settings as the fixed-team benchmark (`benchmarks/learn_fixed_team.py`: RoMAConfig defaults, 4
envs per runner). Saves each seed's learner module weights (numpy state of every module,
``__shared__`` included) to ``benchmarks/results/.pretrained/2g2r_seed<s>.pkl``
(gitignored: a weight dump is an artifact, not a result) and the seed's greedy normalized
score to ``benchmarks/results/pretrain_2g2r.json`` (baselines: ``2g2r_<algo>_seed<s>.pkl``,
``pretrain_2g2r_<algo>.json``). Every ``--eval-every`` episodes the greedy score is recorded
(the curve shows whether the model has plateaued). Weights rather than a full checkpoint:
the reproduction runs rebuild the algorithm with their own settings and load these.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import time

from benchmarks.lib import RESULTS
from benchmarks.lib.evaluation import model_score
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import (
    ALGOS,
    PRETRAINED,
    SETTINGS,
    dtype_training,
    model_config,
    parameters_sha256,
    weights_path,
)
from benchmarks.lib.workers import init_worker, set_env_defaults


def pretrain(seed: int, episodes: int, num_envs: int = 4, selector_lr=None,
             tag: str = "", algo_name: str = "RoMA", eval_every: int = 500,
             env: str = "finding_home", dtype: str = "float32") -> dict:
    setting, env_config = SETTINGS[env]
    training = {"selector_lr": selector_lr} if selector_lr is not None else {}
    training.update(dtype_training(algo_name, dtype))
    algo = (model_config(algo_name).environment(env, env_config=dict(env_config))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
            .training(**training)
            .debugging(seed=seed)).build_algo()
    module = algo.learner_group._learner.module

    t0, done, curve, next_eval = time.perf_counter(), 0, [], eval_every
    while done < episodes:
        result = algo.train()
        done = int(result["env_runners"]["num_env_steps_sampled_lifetime"]) // 25
        if done >= next_eval and done < episodes:
            curve.append({"episodes": done, **model_score(module, env, 20)})
            print(f"[pretrain {algo_name} {setting} seed {seed}] {curve[-1]}", flush=True)
            next_eval += eval_every
    train_seconds = time.perf_counter() - t0
    final = model_score(module, env, 20)
    curve.append({"episodes": done, **final})
    state = algo.learner_group.get_state(components="learner/rl_module")
    PRETRAINED.mkdir(parents=True, exist_ok=True)
    weights = pickle.dumps(state["learner"]["rl_module"])
    weights_path(seed, tag, algo_name, setting).write_bytes(weights)
    # The file's hash: join runs record the hash they started from, so a model regenerated
    # on a fresh machine can be told apart from (or matched to) the one a result used.
    out = {"episodes": done, "train_seconds": round(train_seconds, 1), **final,
           "weights_sha256": hashlib.sha256(weights).hexdigest(),
           "parameters_sha256": parameters_sha256(state["learner"]["rl_module"]),
           "curve": curve}
    print(f"[pretrain {algo_name} {setting} seed {seed}] {out}", flush=True)
    algo.stop()
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--selector-lr", type=float, default=None,
                   help="RoMAConfig selector_lr (default: actor_lr / critic_lr)")
    p.add_argument("--tag", default="", help="weights file and JSON name suffix, e.g. _sel")
    p.add_argument("--algo", default="RoMA", choices=ALGOS)
    p.add_argument("--env", default="finding_home", choices=list(SETTINGS),
                   help="finding_home: 2g2r models; predator_prey: 3v1 models (Table I)")
    p.add_argument("--eval-every", type=int, default=500,
                   help="episodes between greedy evaluations (20 episodes) of the curve")
    p.add_argument("--token-encoder-dtype", default="float32",
                   choices=["float32", "bfloat16", "auto"],
                   help="pinned to float32 by default, so that a seed's model is the same "
                   "on every CPU (\"auto\" is bfloat16 on one with native bf16)")
    args = p.parse_args(argv)
    set_env_defaults()
    import ray

    init_worker()
    name = "" if args.algo == "RoMA" else f"_{args.algo}"
    setting = SETTINGS[args.env][0]
    path = RESULTS / f"pretrain_{setting}{name}{args.tag}.json"
    for seed in args.seeds:
        result = pretrain(seed, args.episodes, selector_lr=args.selector_lr, tag=args.tag,
                          algo_name=args.algo, eval_every=args.eval_every, env=args.env,
                          dtype=args.token_encoder_dtype)
        # Read-merge-write per seed: several processes may pretrain different seeds.
        out = json.loads(path.read_text()) if path.exists() else {}
        if out.get("episodes") != args.episodes:
            out = {"seeds": {}}
        out.update({**base_metadata(), "episodes": args.episodes, "algo": args.algo,
                    "selector_lr": args.selector_lr})
        result["token_encoder_dtype"] = None if args.algo == "MAAC" else \
            args.token_encoder_dtype
        out["seeds"][str(seed)] = result
        path.write_text(json.dumps(out, indent=1))
    ray.shutdown()


if __name__ == "__main__":
    main()
