"""Does RoMA learn beyond the two bundled envs (issue 14)? Two experiments:

* ``spread``: stock mpe2 ``simple_spread_v4`` through `EntityTokenWrapper`, N = 3 and
  N = 6 (fixed N), RoMA and MATD3Attention with the same settings and budget. Score:
  the greedy policy's mean per-agent episode return on 20 fixed-seed episodes,
  normalized against the random policy (0) and the scripted one (1; privileged: it reads
  mpe2's world state, `envs/mpe2_scripted.py`), both measured here on the same seeds.
* ``box``: the bundled envs with ``continuous_actions=True`` (TD3 proper): Finding Home
  2g2r (normalized score against random and scripted with Box actions, same seeds) and
  Predator-Prey 3v1 (prey touches per episode: trained predators vs the scripted prey,
  and the scripted predators vs the trained prey).

    python -m benchmarks.learn_new_envs box spread --parallel 2 --episodes 2000   # as measured
    python -m benchmarks.learn_new_envs spread --sizes 3 --seeds 0 --episodes 500
    python -m benchmarks.learn_new_envs --summarize-only

Each run is its own process (own Ray, one CPU, `benchmarks/lib/workers.py`), ``--parallel`` at a
time; a run's result is saved as soon as it ends, and runs already in
``benchmarks/results/learn_new_envs.json`` are skipped (rerun the same command to go on).
Settings: RoMA's defaults (paper VI.B) except one local env runner with 4 envs and ε
decaying over the first half of the budget (the default 50k steps is 2000 episodes).
Plot: `learn_new_envs.png`.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS, plotting
from benchmarks.lib.evaluation import EVAL_SEED
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import init_worker, run_module, set_env_defaults

OUT = RESULTS / "learn_new_envs.json"
BOX_FH = {"num_green": 2, "num_red": 2, "continuous_actions": True}
BOX_PP = {"num_predators": 3, "num_prey": 1, "num_obstacles": 2, "continuous_actions": True}


def runs_of(args) -> list[dict]:
    """Every run of the experiments asked for, in the order asked."""
    runs = []
    for experiment in args.experiments:
        if experiment == "spread":
            for n in args.sizes:
                for algo in args.algos:
                    for seed in args.seeds:
                        runs.append({"key": f"spread_N{n}/{algo}/seed{seed}", "env": "spread",
                                     "size": n, "algo": algo, "seed": seed})
        else:
            for env in ("finding_home", "predator_prey"):
                for seed in args.seeds:
                    runs.append({"key": f"box_{env}/RoMA/seed{seed}", "env": env,
                                 "size": None, "algo": "RoMA", "seed": seed})
    return runs


# ---------------------------------------------------------------------------- playing
def play_spread(n: int, policy, module=None, episodes: int = 20) -> float:
    """Mean per-agent return on ``episodes`` fixed seeds; ``policy``: "module", "random",
    "scripted". The episodes run side by side (one batched forward pass per step)."""
    from rllib_roma.envs import make_mpe2_env
    from rllib_roma.envs.mpe2_scripted import spread_scripted_actions

    from rllib_roma.evaluation import batched_greedy_actions, random_action

    envs = [make_mpe2_env("mpe2_simple_spread", N=n) for _ in range(episodes)]
    obs = [env.reset(seed=EVAL_SEED + i)[0] for i, env in enumerate(envs)]
    rngs = [np.random.default_rng(EVAL_SEED + i) for i in range(episodes)]
    totals = np.zeros(episodes)
    while any(env.agents for env in envs):
        live = [i for i, env in enumerate(envs) if env.agents]
        if policy == "module":
            acts = batched_greedy_actions(module, {i: obs[i] for i in live})
        elif policy == "scripted":
            acts = {i: spread_scripted_actions(envs[i]) for i in live}
        else:
            acts = {i: {a: random_action(envs[i].action_space(a), rngs[i])
                        for a in envs[i].agents} for i in live}
        for i in live:
            obs[i], rewards, *_ = envs[i].step(acts[i])
            totals[i] += sum(rewards.values()) / n
    return float(totals.mean())


def anchors(args) -> dict:
    """Random and scripted returns on the evaluation seeds (no training: computed here)."""
    from rllib_roma.evaluation import play_episodes

    out = {}
    if "spread" in args.experiments:
        for n in args.sizes:
            out[f"spread_N{n}"] = {p: play_spread(n, p, episodes=args.eval_episodes)
                                   for p in ("random", "scripted")}
    if "box" in args.experiments:
        fh = {}
        for p in ("random", "scripted"):
            r = play_episodes(None, "finding_home", BOX_FH, args.eval_episodes, EVAL_SEED,
                              controller=lambda env, aid, p=p: p)
            fh[p] = float(np.mean(r["team_return"]["green"]))
        out["box_finding_home"] = fh
        # Predator-Prey's scale: touches per episode of (predators, prey) policies.
        pp = {}
        for pred, prey in (("random", "scripted"), ("scripted", "scripted"),
                           ("scripted", "random")):
            def control(env, aid, _pred=pred, _prey=prey):
                return _pred if env.team_of(aid) == "predator" else _prey

            r = play_episodes(None, "predator_prey", BOX_PP, args.eval_episodes, EVAL_SEED,
                              controller=control)
            pp[f"{pred}_predators_vs_{prey}_prey"] = float(np.mean(r["touches"]))
        out["box_predator_prey_touches"] = pp
    return out


# ---------------------------------------------------------------------------- training
def build(run, args):
    import rllib_roma

    if run["env"] == "spread":
        env, env_config = "mpe2_simple_spread", {"N": run["size"]}
    else:
        env, env_config = run["env"], BOX_FH if run["env"] == "finding_home" else BOX_PP
    cls = getattr(rllib_roma, f"{run['algo']}Config")
    return (cls().environment(env, env_config=env_config)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
            .training(exploration_timesteps=25 * args.episodes // 2)
            .debugging(seed=run["seed"])).build_algo()


def evaluate_run(run, module, args) -> dict:
    from rllib_roma.evaluation import evaluate

    if run["env"] == "spread":
        return {"return": play_spread(run["size"], "module", module, args.eval_episodes)}
    if run["env"] == "finding_home":
        r = evaluate(module, "finding_home", BOX_FH, episodes=args.eval_episodes,
                     seed=EVAL_SEED)
        return {"return": float(r["team_return"]["green"])}
    prey = evaluate(module, "predator_prey", BOX_PP, episodes=args.eval_episodes,
                    seed=EVAL_SEED, scripted_teams=("prey",))
    predators = evaluate(module, "predator_prey", BOX_PP, episodes=args.eval_episodes,
                         seed=EVAL_SEED, scripted_teams=("predator",))
    return {"touches_vs_scripted_prey": float(np.mean(prey["touches"])),
            "touches_vs_scripted_predators": float(np.mean(predators["touches"]))}


def worker(args) -> None:
    init_worker()
    run = json.loads(args.worker_run)
    algo = build(run, args)
    module = algo.learner_group._learner.module
    curve, train_s, episodes, next_eval = [], 0.0, 0, 0
    while True:
        if episodes >= next_eval:
            point = {"episodes": episodes, "train_seconds": round(train_s, 1),
                     **evaluate_run(run, module, args)}
            curve.append(point)
            print(f"[{run['key']}] " + "  ".join(f"{k} {v:.2f}" if isinstance(v, float)
                                                 else f"{k} {v}" for k, v in point.items()),
                  flush=True)
            next_eval += args.eval_every
            if episodes >= args.episodes:
                break
        t = time.perf_counter()
        result = algo.train()
        train_s += time.perf_counter() - t
        episodes = int(result["env_runners"]["num_env_steps_sampled_lifetime"]) // 25
    algo.stop()
    Path(args.out).write_text(json.dumps({"curve": curve, "train_seconds": train_s,
                                          "env_steps_per_s": 25 * episodes / train_s}))


# ---------------------------------------------------------------------------- report
def normalized(value, anchor):
    return (value - anchor["random"]) / (anchor["scripted"] - anchor["random"])


def summarize(data: dict) -> dict:
    groups: dict[str, list] = {}
    for key, res in data["runs"].items():
        groups.setdefault(key.rsplit("/", 1)[0], []).append(res)
    out = {}
    for group, results in sorted(groups.items()):
        exp = group.split("/")[0]
        last = [r["curve"][-1] for r in results]
        row = {"seeds": len(results), "episodes": int(np.median([p["episodes"] for p in last])),
               "env_steps_per_s_median": round(float(np.median(
                   [r["env_steps_per_s"] for r in results])), 1)}
        if exp in data["anchors"]:
            scores = [normalized(p["return"], data["anchors"][exp]) for p in last]
            row.update({"final_return_median": round(float(np.median(
                [p["return"] for p in last])), 2),
                "final_normalized_score_median": round(float(np.median(scores)), 3),
                "final_normalized_scores": [round(s, 3) for s in scores]})
        else:
            for k in ("touches_vs_scripted_prey", "touches_vs_scripted_predators"):
                row[f"{k}_median"] = round(float(np.median([p[k] for p in last])), 2)
                row[k] = [round(p[k], 2) for p in last]
        out[group] = row
    return out


def plot(data: dict, path: Path) -> None:
    plt = plotting.pyplot()
    panels = sorted({k.split("/")[0] for k in data["runs"]})
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    colours = {"RoMA": "C0", "MATD3Attention": "C1"}
    for ax, panel in zip(axes[0], panels, strict=True):
        for key, res in sorted(data["runs"].items()):
            if key.split("/")[0] != panel:
                continue
            algo = key.split("/")[1]
            xs = [p["episodes"] for p in res["curve"]]
            if panel in data["anchors"]:
                ys = [normalized(p["return"], data["anchors"][panel]) for p in res["curve"]]
                ax.set_ylabel("normalized score (random 0, scripted 1)")
            else:
                ys = [p["touches_vs_scripted_prey"] for p in res["curve"]]
                ax.set_ylabel("touches/episode vs scripted prey")
            ax.plot(xs, ys, color=colours.get(algo, "C2"), alpha=0.8,
                    label=algo if key.endswith("seed0") else None)
        if panel in data["anchors"]:
            ax.axhline(1.0, ls=":", c="green")
            ax.axhline(0.0, ls=":", c="red")
        touches = data["anchors"].get("box_predator_prey_touches")
        if panel == "box_predator_prey" and touches:
            ax.axhline(touches["scripted_predators_vs_scripted_prey"], ls=":", c="green",
                       label="scripted predators")
            ax.axhline(touches["random_predators_vs_scripted_prey"], ls=":", c="red",
                       label="random predators")
        ax.set_title(panel)
        ax.set_xlabel("training episodes")
        ax.legend(fontsize=8)
    plotting.save(fig, path)


def save(data: dict, out: Path) -> None:
    data["summary"] = summarize(data)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(out)
    plot(data, out.with_suffix(".png"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("experiments", nargs="*", default=[], help="spread and/or box")
    p.add_argument("--sizes", type=int, nargs="+", default=[3, 6])
    p.add_argument("--algos", nargs="+", default=["RoMA", "MATD3Attention"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--parallel", type=int, default=1)
    p.add_argument("--summarize-only", action="store_true")
    p.add_argument("--results", type=Path, default=OUT, help="the results JSON (PNG beside)")
    p.add_argument("--worker-run", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker_run:
        return worker(args)
    bad = sorted(set(args.experiments) - {"spread", "box"})
    if bad:
        p.error(f"unknown experiment(s) {bad}; allowed: spread, box")
    set_env_defaults()
    out = args.results
    data = json.loads(out.read_text()) if out.exists() else {"runs": {}, "anchors": {}}
    if args.summarize_only:
        save(data, out)
        print(json.dumps(data["summary"], indent=1))
        return None
    data["anchors"].update(anchors(args))
    # Every invocation's command, versions and machine (a resumed run adds one).
    data.setdefault("invocations", []).append({
        **base_metadata(), "episodes": args.episodes, "seeds": args.seeds,
        "eval_episodes": args.eval_episodes, "eval_seed": EVAL_SEED})
    save(data, out)
    print("anchors:", json.dumps(data["anchors"]), flush=True)
    todo = [r for r in runs_of(args) if r["key"] not in data["runs"]]
    print(f"{len(todo)} runs to go", flush=True)

    def one(run):
        part = RESULTS / f".part_learn_new_envs_{run['key'].replace('/', '_')}.json"
        common = ["--episodes", str(args.episodes), "--eval-every", str(args.eval_every),
                  "--eval-episodes", str(args.eval_episodes)]
        run_module(__spec__.name, "--worker-run", json.dumps(run), *common, "--out", str(part))
        res = json.loads(part.read_text())
        part.unlink()
        return run, res

    with ThreadPoolExecutor(args.parallel) as pool:
        for future in as_completed([pool.submit(one, run) for run in todo]):
            run, res = future.result()
            data["runs"][run["key"]] = {**res, "run": run}
            save(data, out)
    print(json.dumps(data["summary"], indent=1))
    return None


if __name__ == "__main__":
    main()
