"""Stage 1 of the reproduction: train the models that joins start from, one per seed.

    python benchmarks/pretrain_2g2r.py --seeds 0 1 2 --episodes 2000
    python benchmarks/pretrain_2g2r.py --algo MATD3Attention --seeds 0 1 2   # baselines' models
    python benchmarks/pretrain_2g2r.py --algo MAAC --seeds 0 1 2
    python benchmarks/pretrain_2g2r.py --env predator_prey --episodes 6000 --seeds 0 1 2 3 4

Same settings as the fixed-team benchmark (`learn_fixed_team.py`: RoMAConfig defaults, 4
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
PP_3V1 = {"num_predators": 3, "num_prey": 1, "num_obstacles": 2, "capacity": 8}
#: env -> (setting name, env_config) of the pretrained models
SETTINGS = {"finding_home": ("2g2r", FH_2G2R), "predator_prey": ("3v1", PP_3V1)}


#: model name -> (config class in `rllib_roma`, training settings): the algorithms, and
#: the paper's two ablations of RoMA (Fig. 6).
MODELS = {
    "RoMA": ("RoMAConfig", {}),
    "MATD3Attention": ("MATD3AttentionConfig", {}),
    "MAAC": ("MAACConfig", {}),
    "RoMANoEmbedding": ("RoMAConfig", {"use_id_embedding": False}),
    "RoMANoEnsembleHeads": ("RoMAConfig", {"ensemble_heads": False}),
}
ALGOS = tuple(MODELS)


def weights_path(seed: int, tag: str = "", algo: str = "RoMA", setting: str = "2g2r") -> Path:
    name = "" if algo == "RoMA" else f"_{algo}"
    return PRETRAINED / f"{setting}{name}{tag}_seed{seed}.pkl"


def model_config(algo: str):
    """A fresh config of the model ``algo`` (a key of `MODELS`), with its settings."""
    import rllib_roma

    if algo not in MODELS:
        raise ValueError(f"algo {algo!r} unknown; allowed: {ALGOS}")
    cls, training = MODELS[algo]
    return getattr(rllib_roma, cls)().training(**training)


def model_score(module, env: str, episodes: int) -> dict:
    """Finding Home: the greedy team return and its normalized score. Predator-Prey:
    touches per episode of the trained predators against the scripted prey, and of the
    scripted predators against the trained prey (the paper's Table I counts touches)."""
    from rllib_roma.anchors import normalized_score
    from rllib_roma.evaluation import evaluate

    setting, env_config = SETTINGS[env]
    if env == "finding_home":
        ret = evaluate(module, env, env_config, episodes=episodes)["team_return"]["green"]
        return {"greedy_team_return": ret,
                "normalized_score": normalized_score(env, setting, ret)}
    return {"touches_trained_predators_vs_scripted_prey": evaluate(
                module, env, env_config, episodes=episodes, scripted_teams=("prey",))["touches"],
            "touches_scripted_predators_vs_trained_prey": evaluate(
                module, env, env_config, episodes=episodes,
                scripted_teams=("predator",))["touches"]}


def pretrain(seed: int, episodes: int, num_envs: int = 4, selector_lr=None,
             tag: str = "", algo_name: str = "RoMA", eval_every: int = 500,
             env: str = "finding_home") -> dict:
    setting, env_config = SETTINGS[env]
    training = {"selector_lr": selector_lr} if selector_lr is not None else {}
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
    weights_path(seed, tag, algo_name, setting).write_bytes(
        pickle.dumps(state["learner"]["rl_module"]))
    out = {"episodes": done, "train_seconds": round(train_seconds, 1), **final,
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
    args = p.parse_args(argv)
    import ray
    import torch

    import rllib_roma  # noqa: F401
    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(1)
    init_ray(num_cpus=1, logging_level="ERROR", log_to_driver=False)
    name = "" if args.algo == "RoMA" else f"_{args.algo}"
    setting = SETTINGS[args.env][0]
    path = RESULTS / f"pretrain_{setting}{name}{args.tag}.json"
    for seed in args.seeds:
        result = pretrain(seed, args.episodes, selector_lr=args.selector_lr, tag=args.tag,
                          algo_name=args.algo, eval_every=args.eval_every, env=args.env)
        # Read-merge-write per seed: several processes may pretrain different seeds.
        out = json.loads(path.read_text()) if path.exists() else {}
        if out.get("episodes") != args.episodes:
            out = {"seeds": {}}
        out.update({**base_metadata(), "episodes": args.episodes, "algo": args.algo,
                    "selector_lr": args.selector_lr})
        out["seeds"][str(seed)] = result
        path.write_text(json.dumps(out, indent=1))
    ray.shutdown()


if __name__ == "__main__":
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # Ray on 127.0.0.1
    main()
