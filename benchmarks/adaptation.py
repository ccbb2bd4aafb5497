"""How fast does a trained team adapt when agents join (paper VI.D, Fig. 4)?

    python benchmarks/pretrain_2g2r.py --seeds 0 1 2 --episodes 1500     # stage 1
    python benchmarks/adaptation.py --seeds 0 1 2 --cap 1000             # stage 2

Starting from each seed's 2g2r model (stage 1), one green and one red agent join (→ 3g3r)
or two of each (→ 4g4r), and the run goes on for ``--cap`` episodes with each method:

* ``few_shot``            — RoMA few-shot: only the new agents' ID embeddings and selectors
                            train, for the whole run (mode ``few_shot``);
* ``few_shot_fine_tune``  — few-shot for ``--few-shot-episodes``, then everything trains;
* ``scratch``             — a fresh RoMA model trained at the new size (RoMAConfig defaults);
* ``few_shot_random_init`` (3g3r only) — ``few_shot`` with the new agents' embeddings and
                            selectors left random instead of the default "search" start.
                            (The full comparison of starts: `few_shot.py`.)

Adding a baseline (MATD3+Attention, MAAC: a later issue) = one more entry in ``METHODS``.

Every ``--eval-every`` episodes the greedy policy plays ``--eval-episodes`` fixed-seed
episodes at the new size; its team return is normalized with the anchors of
`benchmarks/anchors.py` (0 = random, 1 = scripted), and the newcomer score of the joined
agents is recorded beside it (`rllib_roma.evaluation.newcomer_score`; the team score
hardly sees two newcomers — issue 8). "Converged" score of a size = the best
method's median over seeds of its mean score over the last 3 evaluations; the target is
90 % of it; episodes to target are counted from the join, at evaluation resolution, and
ratios are scratch / few-shot per seed (a method that never reaches the target within the
cap gives a lower bound, "> cap").

The leave curve (Fig. 4b): each 2g2r model trains on 2g2r for ``--leave-before``
episodes, then red_1 leaves, then ``--leave-after`` more episodes; the per-agent greedy
return must not fall.

Runs go in ``--parallel`` processes (one torch thread, one Ray CPU each). Writes
``benchmarks/results/adaptation.json`` (updated as runs finish) and PNGs
``adaptation_3g3r.png``, ``adaptation_4g4r.png``, ``adaptation_init.png``,
``adaptation_leave.png``.

Settings shared by the adapted runs: the stage-1 weights are loaded into a fresh 2g2r
algorithm (empty replay: learning restarts after 2500 rows, as for scratch), exploration
continues at the final ε = 0.05 of the pretraining schedule.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pretrain_2g2r import FH_2G2R, weights_path  # noqa: E402
from run_metadata import base_metadata  # noqa: E402
from worker_process import run_worker  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
SIZES = {"3g3r": 1, "4g4r": 2}           # agents that join per team


# ---------------------------------------------------------------------------- methods
def _adapted(seed, num_envs, **settings):
    """The seed's 2g2r model, loaded into a fresh algorithm. ``settings``: dynamic_agents
    kwargs, and training kwargs (e.g. ``token_encoder_dtype``)."""
    from rllib_roma import RoMAConfig
    from rllib_roma.algorithms.roma.roma import ROMA_DEFAULTS

    training = {k: settings.pop(k) for k in list(settings) if k in ROMA_DEFAULTS}
    algo = (RoMAConfig().environment("finding_home", env_config=dict(FH_2G2R))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
            .training(exploration_initial_epsilon=0.05, **training)
            .dynamic_agents(**settings).debugging(seed=seed)).build_algo()
    algo.load_module_weights(pickle.loads(weights_path(seed).read_bytes()))
    return algo


def _join(algo, per_team):
    algo.add_agents("green", per_team)
    algo.add_agents("red", per_team)


def few_shot(size, seed, args, init="search"):
    algo = _adapted(seed, args.num_envs, adaptation_mode="few_shot",
                    few_shot_episodes=args.few_shot_episodes, new_agent_init=init)
    _join(algo, SIZES[size])
    return algo


def few_shot_random_init(size, seed, args):
    return few_shot(size, seed, args, init="random")


def few_shot_fine_tune(size, seed, args):
    algo = _adapted(seed, args.num_envs, adaptation_mode="few_shot_fine_tune",
                    few_shot_episodes=args.few_shot_episodes)
    _join(algo, SIZES[size])
    return algo


def scratch(size, seed, args):
    from rllib_roma import RoMAConfig

    n = 2 + SIZES[size]
    return (RoMAConfig().environment("finding_home", env_config={
        "num_green": n, "num_red": n, "capacity": FH_2G2R["capacity"]})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.num_envs)
        .debugging(seed=seed)).build_algo()


#: method name -> builder(size, seed, args) returning an algorithm at the new size, whose
#: episode count starts at the join. Baselines slot in here.
METHODS = {"few_shot": few_shot, "few_shot_fine_tune": few_shot_fine_tune,
           "scratch": scratch, "few_shot_random_init": few_shot_random_init}
MAIN_METHODS = ("few_shot", "few_shot_fine_tune", "scratch")


# ---------------------------------------------------------------------------- one run
def greedy_return(algo, episodes):
    """Greedy team return of the algorithm's module at its current roster."""
    from rllib_roma.evaluation import evaluate

    env_config = {**algo.config.env_config, "members": algo.dynamic_agents.members}
    return evaluate(algo.learner_group._learner.module, "finding_home", env_config,
                    episodes=episodes)["team_return"]["green"]


def scores(algo, size, newcomers, episodes):
    """Newcomer score of ``newcomers`` (`rllib_roma.evaluation.newcomer_score`) and the
    team's normalized score: the newcomer score's "module" run is the whole team on its
    greedy policy, so both come from the same episodes."""
    from rllib_roma.anchors import normalized_score
    from rllib_roma.evaluation import newcomer_score

    env_config = {**algo.config.env_config, "members": algo.dynamic_agents.members}
    ns = newcomer_score(algo.learner_group._learner.module, "finding_home", env_config,
                        newcomers, episodes=episodes)
    return {"newcomer_score": ns["score"], "newcomer_returns": ns["returns"],
            "team_return": ns["returns"]["module"],
            "team_score": normalized_score("finding_home", size, ns["returns"]["module"])}


def adaptation_run(method, size, seed, args):
    algo = METHODS[method](size, seed, args)
    # The agents beyond the 2g2r team (for scratch: the same slots, trained from zero).
    newcomers = [a for a in algo.dynamic_agents.members
                 if int(a.rsplit("_", 1)[1]) >= FH_2G2R["num_green"]]
    start, curve, t0 = algo.dynamic_agents.episodes, [], time.perf_counter()
    next_eval = 0
    while True:
        done = algo.dynamic_agents.episodes - start
        if done >= next_eval:
            sc = scores(algo, size, newcomers, args.eval_episodes)
            score = sc["team_score"]
            curve.append({"episodes": done, "normalized_score": score, **sc,
                          "phase": algo.dynamic_agents.phase,
                          "seconds": round(time.perf_counter() - t0, 1)})
            print(f"[{method} {size} seed {seed}] episodes {done:5d} "
                  f"{algo.dynamic_agents.phase:10s} team score {score:6.3f} newcomer score "
                  f"{sc['newcomer_score']:6.3f}", flush=True)
            next_eval += args.eval_every
            if done >= args.cap:
                break
        algo.train()
    algo.stop()
    return {"curve": curve, "seconds": round(time.perf_counter() - t0, 1)}


def leave_run(seed, args):
    algo = _adapted(seed, args.num_envs)
    curve, next_eval, left = [], 0, False
    total = args.leave_before + args.leave_after
    while True:
        done = algo.dynamic_agents.episodes
        if not left and done >= args.leave_before:
            algo.remove_agents(["red_1"], mid_episode=False)
            left = True
        if done >= next_eval:
            members = algo.dynamic_agents.members
            r = greedy_return(algo, args.eval_episodes)
            curve.append({"episodes": done - args.leave_before, "team_return": r,
                          "per_agent_return": r / len(members), "agents": len(members)})
            print(f"[leave seed {seed}] episodes {done - args.leave_before:5d} agents "
                  f"{len(members)} team return {r:8.2f}", flush=True)
            next_eval += args.leave_eval_every
            if done >= total:
                break
        algo.train()
    algo.stop()
    return {"curve": curve}


def worker(args):
    import ray
    import torch

    import rllib_roma  # noqa: F401

    torch.set_num_threads(1)
    ray.init(num_cpus=1, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    if args.worker == "leave":
        out = leave_run(args.worker_seed, args)
    else:
        out = adaptation_run(args.worker, args.worker_size, args.worker_seed, args)
    Path(args.out).write_text(json.dumps(out))


# ---------------------------------------------------------------------------- summary
def episodes_to(curve, target):
    for point in curve:
        if point["normalized_score"] >= target:
            return point["episodes"]
    return None


def final_score(curve, k=3):
    return float(np.mean([p["normalized_score"] for p in curve[-k:]]))


def summarize(runs, cap, eval_every):
    """runs[size][method][seed] = run. Returns the adaptation table.

    Converged score, per size and seed: the best main method's final score (mean of its
    last 3 evaluations) — per seed, because each seed adapts its own 2g2r model, whose
    level differs (0.96 … 1.11 at 2g2r). Target: 90 % of it.
    """
    table = {}
    for size, by_method in runs.items():
        main = [m for m in MAIN_METHODS if by_method.get(m)] or list(by_method)
        seeds = sorted({s for m in main for s in by_method[m]})
        converged = {s: max(final_score(by_method[m][s]["curve"]) for m in main
                            if s in by_method[m]) for s in seeds}
        target = {s: 0.9 * c for s, c in converged.items()}
        rows = {}
        for m, runs_m in by_method.items():
            eps = {s: episodes_to(r["curve"], target[s]) for s, r in runs_m.items()}
            reached = [e for e in eps.values() if e is not None]
            rows[m] = {"final_score_median": float(np.median(
                           [final_score(r["curve"]) for r in runs_m.values()])),
                       "episodes_to_target": eps,
                       "seeds_reaching_target": len(reached),
                       "episodes_to_target_median": (float(np.median(reached))
                                                     if len(reached) == len(eps) else None)}
        ratios = {}
        for m in ("few_shot", "few_shot_fine_tune", "few_shot_random_init"):
            if m not in by_method or "scratch" not in by_method:
                continue
            per_seed = {}
            for s in by_method[m]:
                e_fast = rows[m]["episodes_to_target"].get(s)
                e_slow = rows["scratch"]["episodes_to_target"].get(s)
                if e_fast is None:
                    per_seed[s] = None
                    continue
                # Reached at the join: the evaluation interval bounds the ratio from below.
                denom = max(e_fast, eval_every)
                per_seed[s] = {"ratio": (e_slow if e_slow is not None else cap) / denom,
                               "lower_bound": e_slow is None or e_fast == 0}
            vals = [v["ratio"] for v in per_seed.values() if v is not None]
            ratios[f"scratch/{m}"] = {"per_seed": per_seed,
                                      "median": float(np.median(vals)) if vals else None,
                                      "is_lower_bound": any(v["lower_bound"]
                                                            for v in per_seed.values() if v)}
        table[size] = {"converged_score": converged, "target_score": target,
                       "methods": rows, "ratios": ratios}
    return table


def leave_summary(leave_runs):
    """Per seed: mean per-agent greedy return before and after the leave."""
    def mean(r, after):
        return float(np.mean([p["per_agent_return"] for p in r["curve"]
                              if (p["episodes"] >= 0) == after]))
    return {s: {"per_agent_before": mean(r, False), "per_agent_after": mean(r, True)}
            for s, r in leave_runs.items()}


# ---------------------------------------------------------------------------- plots
LABELS = {"few_shot": "Few-Shot", "few_shot_fine_tune": "Few-Shot + Fine-Tune",
          "scratch": "From scratch", "few_shot_random_init": "Few-Shot, random init"}


def _band(ax, seeds, key, label):
    curves = list(seeds.values())
    n = min(len(c["curve"]) for c in curves)
    x = [p["episodes"] for p in curves[0]["curve"][:n]]
    y = np.array([[p[key] for p in c["curve"][:n]] for c in curves])
    ax.plot(x, np.median(y, 0), label=label)
    ax.fill_between(x, y.min(0), y.max(0), alpha=0.2)


def plot(out, stem="adaptation"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = out["runs"]
    for size, methods in [(s, MAIN_METHODS) for s in SIZES] + [("init", None)]:
        fig, ax = plt.subplots(figsize=(7, 4))
        if size == "init":
            by = runs.get("3g3r", {})
            pairs = [("few_shot", "Few-Shot, mean init"),
                     ("few_shot_random_init", LABELS["few_shot_random_init"])]
            title = "3g3r after the join: new agents' initialisation"
        else:
            by = runs.get(size, {})
            pairs = [(m, LABELS[m]) for m in methods]
            title = f"2g2r → {size}: after the join (median, min–max over seeds)"
        if not any(by.get(m) for m, _ in pairs):
            plt.close(fig)
            continue
        for m, label in pairs:
            if by.get(m):
                _band(ax, by[m], "normalized_score", label)
        if size in out.get("table", {}):
            target = float(np.median(list(out["table"][size]["target_score"].values())))
            ax.axhline(target, ls="--", c="gray", label="90% of converged (median seed)")
        ax.axhline(1.0, ls=":", c="green", label="scripted")
        if size != "init":
            ax.axvline(out["args"]["few_shot_episodes"], ls=":", c="orange",
                       label="Fine-Tune starts")
        ax.set_xlabel("episodes since the join")
        ax.set_ylabel("normalized greedy score")
        ax.set_title(title)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(RESULTS / f"{stem}_{size}.png", dpi=110)
        plt.close(fig)
    if runs.get("leave"):
        fig, ax = plt.subplots(figsize=(7, 4))
        _band(ax, runs["leave"], "per_agent_return", "RoMA, return per present agent")
        ax.axvline(0, ls="--", c="red", label="red_1 leaves")
        ax.set_xlabel("episodes since the leave")
        ax.set_ylabel("greedy team return / number of agents")
        ax.set_title("2g2r → 2g1r: one red agent leaves (median, min–max over seeds)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(RESULTS / f"{stem}_leave.png", dpi=110)
        plt.close(fig)


# ---------------------------------------------------------------------------- main
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    p.add_argument("--cap", type=int, default=1000, help="episodes after the join")
    p.add_argument("--few-shot-episodes", type=int, default=300)
    p.add_argument("--eval-every", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--no-leave", action="store_true", help="skip the leave runs")
    p.add_argument("--leave-before", type=int, default=100)
    p.add_argument("--leave-after", type=int, default=300)
    p.add_argument("--leave-eval-every", type=int, default=25)
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--out", default=str(RESULTS / "adaptation.json"))
    p.add_argument("--summarize-only", action="store_true",
                   help="recompute the table and plots from an existing --out JSON")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--worker-size", help=argparse.SUPPRESS)
    p.add_argument("--worker-seed", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # Ray on 127.0.0.1
    if args.worker:
        return worker(args)
    if args.summarize_only:
        out = json.loads(Path(args.out).read_text())
        return finish(out, out["args"]["cap"], out["args"]["eval_every"], args.out)
    missing = [s for s in args.seeds if not weights_path(s).exists()]
    if missing:
        seeds = " ".join(map(str, missing))
        raise SystemExit(f"no 2g2r model for seeds {missing}; run "
                         f"`python benchmarks/pretrain_2g2r.py --seeds {seeds}`")
    pretrain = json.loads((RESULTS / "pretrain_2g2r.json").read_text())
    out = {**base_metadata(), "args": {k: v for k, v in vars(args).items()
                                       if not k.startswith("worker")},
           "pretrained_2g2r": pretrain["seeds"], "runs": {}, "status": "running"}

    jobs = [] if args.no_leave else [("leave", None, s) for s in args.seeds]
    for size in args.sizes:
        for m in args.methods:
            if m == "few_shot_random_init" and size != "3g3r":
                continue
            jobs += [(m, size, s) for s in args.seeds]
    common = [str(x) for x in (
        "--cap", args.cap, "--few-shot-episodes", args.few_shot_episodes, "--eval-every",
        args.eval_every, "--eval-episodes", args.eval_episodes, "--leave-before",
        args.leave_before, "--leave-after", args.leave_after, "--leave-eval-every",
        args.leave_eval_every, "--num-envs", args.num_envs)]

    def save():
        Path(args.out).write_text(json.dumps(out, indent=1))

    def run(job):
        method, size, seed = job
        result = run_worker(__file__, "adapt", method, size, seed, common)
        key = "leave" if method == "leave" else size
        if method == "leave":
            out["runs"].setdefault("leave", {})[str(seed)] = result
        else:
            out["runs"].setdefault(key, {}).setdefault(method, {})[str(seed)] = result
        save()

    save()
    with ThreadPoolExecutor(args.parallel) as pool:
        list(pool.map(run, jobs))
    out["status"] = "complete"
    finish(out, args.cap, args.eval_every, args.out)


def finish(out, cap, eval_every, path):
    adapt = {k: v for k, v in out["runs"].items() if k != "leave"}
    out["table"] = summarize(adapt, cap, eval_every)
    out["leave_summary"] = leave_summary(out["runs"].get("leave", {}))
    Path(path).write_text(json.dumps(out, indent=1))
    plot(out, Path(path).stem)
    print(json.dumps({"table": out["table"], "leave": out["leave_summary"]}, indent=1))


if __name__ == "__main__":
    main()
