"""Does each algorithm learn with a fixed team? Finding Home 2g2r over seeds and
Predator-Prey 3v1, RoMA and the paper's baselines measured in one run (throughput:
`benchmarks/throughput.py`).

    python -m benchmarks.learn_fixed_team                       # paper budget: 30k episodes
    python -m benchmarks.learn_fixed_team --time-budget-min 60  # what fits in an hour
    python -m benchmarks.learn_fixed_team --algos RoMA MATD3Attention MAAC --episodes 3000
    python -m benchmarks.learn_fixed_team --algos MAAC --lr 3e-4   # one point of a sweep

The algorithms run one after another (each one's seeds in parallel); ``--resume`` skips
those already complete in ``--out``.

Seeds (and the Predator-Prey run) train in parallel processes, one torch thread each; each
stops at ``--episodes`` or at ``--time-budget-min`` of wall-clock, whichever comes first.

Finding Home: every ``--eval-every`` episodes the greedy policy plays 20 fixed-seed episodes;
its team return is normalized against the anchors of `benchmarks/anchors.py`
((R − R_random) / (R_scripted − R_random)); the episodes and wall-clock to reach 0.8 are
recorded per seed, medians over seeds reported. Predator-Prey 3v1: predators and prey learn
together; afterwards, prey touches per episode of the trained predators against the scripted
prey, and of the scripted predators against the trained prey.

Throughput (same run, same machine): env steps/s of full RoMA training, of RoMA's sampling
alone, of the raw env with random actions, and of RLlib PPO's sampling on the same env.

Writes `benchmarks/results/learn_fixed_team.json` after every evaluation (a long run that is
stopped keeps what it measured) and `learn_fixed_team.png`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import command
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import init_worker, popen_module, set_env_defaults

FH_CONFIG = {"num_green": 2, "num_red": 2, "capacity": 8}
PP_CONFIG = {"num_predators": 3, "num_prey": 1, "num_obstacles": 2}


ALGOS = ("RoMA", "MATD3Attention", "MAAC")


def roma_config(env, env_config, seed, run):
    """``run``: --worker-algo, --num-envs, --sample-while-learning (one remote env runner),
    --token-encoder-dtype, --lr and --tau, as parsed."""
    import rllib_roma

    config_class = getattr(rllib_roma, f"{run.worker_algo}Config")
    training = {"sample_while_learning": run.sample_while_learning}
    if run.worker_algo != "MAAC":
        training["token_encoder_dtype"] = run.token_encoder_dtype
    if run.lr is not None:
        training.update(actor_lr=run.lr, critic_lr=run.lr)
    if run.tau is not None:
        training["tau"] = run.tau
    return (config_class().environment(env, env_config=env_config)
            .env_runners(num_env_runners=int(run.sample_while_learning),
                         num_envs_per_env_runner=run.num_envs)
            .training(**training)
            .debugging(seed=seed))


def env_info():
    import gymnasium
    import mpe2
    import pettingzoo
    import ray
    import torch

    return {"python": sys.version.split()[0], "ray": ray.__version__,
            "torch": torch.__version__, "mpe2": getattr(mpe2, "__version__", "?"),
            "pettingzoo": pettingzoo.__version__, "gymnasium": gymnasium.__version__,
            "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                        "processor": platform.processor()}}


# ---------------------------------------------------------------------------- training
def train_finding_home(seed, episodes, eval_every, eval_episodes, run, record,
                       deadline=float("inf")):
    from rllib_roma.anchors import normalized_score
    from rllib_roma.evaluation import evaluate

    algo = roma_config("finding_home", FH_CONFIG, seed, run).build_algo()
    module = algo.learner_group._learner.module
    curve, reached, train_time, t0 = [], None, 0.0, time.perf_counter()
    next_eval, done_eps = 0, 0
    while True:
        if done_eps >= next_eval:
            ev = evaluate(module, "finding_home", FH_CONFIG, episodes=eval_episodes)
            r = ev["team_return"]["green"]
            score = normalized_score("finding_home", "2g2r", r)
            curve.append({"episodes": done_eps, "train_seconds": round(train_time, 1),
                          "team_return": r, "normalized_score": score})
            if reached is None and score >= 0.8:
                reached = {"episodes": done_eps, "train_seconds": round(train_time, 1)}
            print(f"[{run.worker_algo} FH seed {seed}] episodes {done_eps:6d}  "
                  f"train {train_time:7.0f}s  "
                  f"greedy team return {r:8.2f}  normalized {score:6.3f}", flush=True)
            record(curve, reached)
            next_eval += eval_every
            if done_eps >= episodes or time.perf_counter() > deadline:
                break
        t = time.perf_counter()
        result = algo.train()
        train_time += time.perf_counter() - t
        done_eps = int(result["env_runners"]["num_env_steps_sampled_lifetime"]) // 25
    steps = int(result["env_runners"]["num_env_steps_sampled_lifetime"])
    algo.stop()
    return {"curve": curve, "reached_0.8": reached, "env_steps": steps,
            "train_seconds": train_time, "wall_seconds": time.perf_counter() - t0,
            "train_env_steps_per_s": steps / train_time}


def train_predator_prey(seed, episodes, run, eval_episodes, deadline=float("inf")):
    from rllib_roma.evaluation import evaluate

    algo = roma_config("predator_prey", PP_CONFIG, seed, run).build_algo()
    t = time.perf_counter()
    while True:
        result = algo.train()
        eps = int(result["env_runners"]["num_env_steps_sampled_lifetime"]) // 25
        if result["training_iteration"] % 50 == 0:
            print(f"[{run.worker_algo} PP seed {seed}] episodes {eps}", flush=True)
        if eps >= episodes or time.perf_counter() > deadline:
            break
    module = algo.learner_group._learner.module
    vs_scripted_prey = evaluate(module, "predator_prey", PP_CONFIG, episodes=eval_episodes,
                                scripted_teams=("prey",))
    vs_scripted_predators = evaluate(module, "predator_prey", PP_CONFIG,
                                     episodes=eval_episodes, scripted_teams=("predator",))
    algo.stop()
    return {"episodes": eps, "train_seconds": time.perf_counter() - t,
            "touches_trained_predators_vs_scripted_prey": vs_scripted_prey["touches"],
            "touches_scripted_predators_vs_trained_prey": vs_scripted_predators["touches"]}


def plot(out, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (algo, res) in enumerate(out["algorithms"].items()):
        for j, run in enumerate(res.get("finding_home", {}).values()):
            c = run["curve"]
            ax.plot([p["episodes"] for p in c], [p["normalized_score"] for p in c],
                    color=f"C{i}", alpha=0.8, label=algo if j == 0 else None)
    ax.axhline(0.8, ls="--", c="gray", label="target 0.8")
    ax.axhline(1.0, ls=":", c="green", label="scripted")
    ax.axhline(0.0, ls=":", c="red", label="random")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("normalized score (greedy, 20 episodes)")
    ax.set_title("Finding Home 2g2r, fixed team (one line per seed)")
    ax.legend()
    save(fig, path)


def worker(args):
    """One training process: Finding Home seed ``--worker-seed`` or the Predator-Prey run."""
    init_worker(num_cpus=1 + int(args.sample_while_learning))
    deadline = time.perf_counter() + 60 * args.time_budget_min
    part = {}

    def save():
        Path(args.out).write_text(json.dumps(part, indent=1))

    if args.worker == "fh":
        def record(curve, reached):
            part.update({"curve": curve, "reached_0.8": reached, "status": "running"})
            save()

        part.update(train_finding_home(args.worker_seed, args.episodes, args.eval_every,
                                       args.eval_episodes, args, record, deadline))
    else:
        part.update(train_predator_prey(args.pp_seed, args.pp_episodes, args,
                                        args.eval_episodes, deadline))
    part["status"] = "complete"
    save()


def summarize(runs):
    reached = [r.get("reached_0.8") for r in runs]
    return {
        "episodes_trained_median": float(np.median([r["curve"][-1]["episodes"] for r in runs])),
        "final_normalized_score_median": float(np.median([r["curve"][-1]["normalized_score"]
                                                          for r in runs])),
        "best_normalized_score_median": float(np.median([max(c["normalized_score"]
                                                             for c in r["curve"])
                                                         for r in runs])),
        "seeds_reaching_0.8": sum(x is not None for x in reached),
        "episodes_to_0.8_median": (float(np.median([x["episodes"] for x in reached]))
                                   if all(reached) else None),
        "train_seconds_to_0.8_median": (float(np.median([x["train_seconds"] for x in reached]))
                                        if all(reached) else None),
    }


def run_algorithm(algo, args, out_path):
    """Every seed (and the Predator-Prey run) of one algorithm, in parallel processes."""
    parts = {f"fh_seed{s}": ["--worker", "fh", "--worker-seed", str(s)] for s in args.seeds}
    if args.pp_episodes > 0:
        parts["pp"] = ["--worker", "pp"]
    common = ["--episodes", str(args.episodes), "--eval-every", str(args.eval_every),
              "--eval-episodes", str(args.eval_episodes), "--pp-episodes",
              str(args.pp_episodes), "--pp-seed", str(args.pp_seed), "--num-envs",
              str(args.num_envs), "--time-budget-min", str(args.time_budget_min),
              "--worker-algo", algo, "--token-encoder-dtype", args.token_encoder_dtype] + (
                  ["--sample-while-learning"] if args.sample_while_learning else []) + (
                  ["--lr", str(args.lr)] if args.lr is not None else []) + (
                  ["--tau", str(args.tau)] if args.tau is not None else [])
    # Named after --out too: runs sharing a results folder must not share part files.
    files = {k: out_path.with_name(f".part_{out_path.stem}_{algo}_{k}.json") for k in parts}
    procs = {k: popen_module(__spec__.name, *v, *common, "--out", str(files[k]))
             for k, v in parts.items()}
    for p_ in procs.values():
        p_.wait()
    results = {k: json.loads(f.read_text()) for k, f in files.items() if f.exists()}
    res = {"finding_home": {k.removeprefix("fh_seed"): v for k, v in results.items()
                            if k.startswith("fh_")}}
    runs = list(res["finding_home"].values())
    if runs:
        res["summary"] = summarize(runs)
        res["train_env_steps_per_s_parallel_median"] = float(
            np.median([r["train_env_steps_per_s"] for r in runs if "train_env_steps_per_s" in r]
                      or [float("nan")]))
    if "pp" in results:
        res["predator_prey_3v1"] = results["pp"]
    res["status"] = "complete" if all(r.get("status") == "complete"
                                      for r in results.values()) else "incomplete"
    for f in files.values():
        f.unlink(missing_ok=True)
    return res


SETTINGS = {
    "RoMA": "RoMAConfig defaults (paper VI.B): replay 1e6, batch 1024, 4 critic updates per "
            "100 env steps, policy/targets every 2nd, tau 0.01, gamma 0.99, lr 1e-3",
    "MATD3Attention": "MATD3AttentionConfig defaults: RoMA's MATD3 settings and extractors, "
                      "per-agent encoders and heads, no ID embeddings, no ensemble, "
                      "lr 3e-3 (sweep)",
    "MAAC": "MAACConfig defaults (MAAC main.py): hidden 128, 4 heads, lr 1e-3, tau 1e-2 "
            "(sweep; MAAC: 1e-3), reward_scale 100, every update steps policies; RoMA's "
            "replay and schedule",
}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=30_000)
    p.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2],
                   help="Finding Home seeds (none: only the Predator-Prey run)")
    p.add_argument("--eval-every", type=int, default=500, help="episodes")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--pp-episodes", type=int, default=30_000)
    p.add_argument("--pp-seed", type=int, default=0)
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--time-budget-min", type=float, default=float("inf"))
    p.add_argument("--sample-while-learning", action="store_true",
                   help="one remote env runner samples the next cycle during the updates")
    p.add_argument("--token-encoder-dtype", default="float32", choices=["float32", "bfloat16"])
    p.add_argument("--algos", nargs="+", choices=ALGOS, default=["RoMA"])
    p.add_argument("--lr", type=float, help="actor_lr = critic_lr (default: each algorithm's)")
    p.add_argument("--tau", type=float, help="(default: each algorithm's)")
    p.add_argument("--resume", action="store_true",
                   help="keep the algorithms already complete in --out")
    p.add_argument("--out", default=str(RESULTS / "learn_fixed_team.json"))
    p.add_argument("--worker-algo", choices=ALGOS, default="RoMA", help=argparse.SUPPRESS)
    p.add_argument("--worker", choices=["fh", "pp"], help=argparse.SUPPRESS)
    p.add_argument("--worker-seed", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    set_env_defaults()
    if args.worker:
        return worker(args)
    import rllib_roma  # noqa: F401

    out_path = Path(args.out)
    previous = json.loads(out_path.read_text()) if args.resume and out_path.exists() else {}
    out = {"command": command(),
           "date": datetime.now(UTC).isoformat(timespec="seconds"), **env_info(),
           "args": vars(args), "status": "running",
           "settings": {a: SETTINGS[a] for a in args.algos},
           "common": "4 envs per runner; greedy evaluation on 20 fixed seeds"
                     + ("; sample_while_learning (1 remote env runner)"
                        if args.sample_while_learning else "")
                     + f"; token_encoder_dtype {args.token_encoder_dtype} (RoMA, MATD3Attention)"
                     + (f"; lr {args.lr}" if args.lr is not None else "")
                     + (f"; tau {args.tau}" if args.tau is not None else ""),
           "algorithms": {a: r for a, r in previous.get("algorithms", {}).items()
                          if r.get("status") == "complete"}}

    def save():
        out_path.write_text(json.dumps(out, indent=1))

    save()
    for algo in args.algos:
        if algo in out["algorithms"]:
            print(f"{algo}: complete in {out_path}, skipped (--resume)")
            continue
        out["algorithms"][algo] = run_algorithm(algo, args, out_path)
        save()
    out["status"] = "complete"
    save()
    plot(out, out_path.with_suffix(".png"))
    print(json.dumps({a: {"summary": r.get("summary"),
                          "train_env_steps_per_s": r.get("train_env_steps_per_s_parallel_median"),
                          "predator_prey_3v1": r.get("predator_prey_3v1")}
                      for a, r in out["algorithms"].items()}, indent=1))


if __name__ == "__main__":
    main()
