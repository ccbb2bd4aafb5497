"""Does the few-shot phase teach a newcomer, without being told its type? (paper V, Fig. 7)

    python -m benchmarks.reproduction.pretrain_2g2r --seeds 0 1 2 --episodes 2000  # stage 1
    python -m benchmarks.studies.few_shot --seeds 0 1 2 --sizes 3g3r 4g4r          # stage 2

Each seed's 2g2r model (stage 1) gets one (→ 3g3r) or two (→ 4g4r) green and red
newcomers. The shared weights and the old agents stay bitwise frozen for the whole run
(mode ``few_shot``, budget = ``--episodes``, the paper's 1000), and only the newcomers'
ID embeddings and selectors train. A variant (``--variants``) is a start and a set of
few-shot settings, see `VARIANTS`.

Measure: the **newcomer score** (`rllib_roma.evaluation.newcomer_score`, 40 fixed seeds
during the run, 200 at its end and for the levels, ``--final-eval-episodes``):
the old agents play their greedy policy, the newcomers switch between their module,
random actions and the scripted policy; (R − R_rand) / (R_scripted − R_rand). The same
measure on two old agents (green_0, red_0) of the 2g2r model, before the join, is the
seed's **old-agent level**; the target is 0.9 × that, fixed per seed for every variant.
The team's normalized score is reported beside it.

Also recorded: which existing agent the "search" start copied, every agent's selectors
(after softmax) at the end — `selectors.png`, the paper's Fig. 7 — and whether the
shared weights and old agents are bitwise unchanged after the run.

Runs go in ``--parallel`` processes (one torch thread, one Ray CPU each); finished runs
are kept in ``--out`` and skipped when the command is run again (resumable).
Writes ``benchmarks/results/few_shot.json``, ``few_shot_3g3r.png``, ``few_shot_4g4r.png``
and ``selectors.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.evaluation import EVAL_SEED, Measure
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import FH_2G2R, pretrained, require_models, weights_path
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.probes import (
    frozen_digest,
    old_selectors_by_type,
    plot_selector_scatter,
    selector_match,
    selectors,
)
from benchmarks.lib.workers import add_worker_args, init_worker, run_worker, set_env_defaults

SIZES = {"3g3r": 1, "4g4r": 2}           # agents that join per team
OLD_PAIR = ("green_0", "red_0")          # the two old agents of the old-agent level

#: variant -> `RoMAConfig.dynamic_agents` settings (beside mode few_shot and the budget).
#: "search" is the default start. The levers: "*_v03" = v0.3's gradient few-shot (lr 1e-3,
#: every agent's policy term); "*_lr" = only the few-shot lr raised to 1e-2; the plain
#: names also count only the newcomers' own policy terms (today's defaults).
V03 = {"few_shot_lr": None, "few_shot_actor_loss": "all"}     # v0.3's gradient few-shot
VARIANTS = {
    "search": {"new_agent_init": "search"},
    "search_bf16": {"new_agent_init": "search", "token_encoder_dtype": "bfloat16"},
    "all_mean": {"new_agent_init": "all_mean"},
    "random": {"new_agent_init": "random"},
    "team_mean": {"new_agent_init": "team_mean"},            # reads the team label
    "random_v03": {"new_agent_init": "random", **V03},
    "random_lr": {"new_agent_init": "random", "few_shot_actor_loss": "all"},
    "all_mean_lr": {"new_agent_init": "all_mean", "few_shot_actor_loss": "all"},
    "team_mean_lr": {"new_agent_init": "team_mean", "few_shot_actor_loss": "all"},
}


# ---------------------------------------------------------------------------- measures
def _adapted(seed, num_envs, **settings):
    """The seed's 2g2r RoMA model; ``settings``: dynamic_agents and training kwargs."""
    from rllib_roma.algorithms.roma.roma_settings import TRAINING_SETTINGS

    names = {s.name for s in TRAINING_SETTINGS}
    training = {k: settings.pop(k) for k in list(settings) if k in names}
    return pretrained("RoMA", seed, num_envs, settings, training)


def _join(algo, per_team):
    algo.add_agents("green", per_team)
    algo.add_agents("red", per_team)


def scores(algo, size, newcomers, episodes):
    return Measure(algo, size, newcomers)(episodes, EVAL_SEED)


def old_agent_level(seed, episodes):
    """The 2g2r model's own level on the newcomer measure (green_0 and red_0 switched)."""
    algo = _adapted(seed, 1)
    try:
        return scores(algo, "2g2r", OLD_PAIR, episodes)
    finally:
        algo.stop()


# ---------------------------------------------------------------------------- one run
def few_shot_run(variant, size, seed, args):
    algo = _adapted(seed, args.num_envs, adaptation_mode="few_shot",
                    few_shot_episodes=args.episodes, **VARIANTS[variant])
    before = frozen_digest(algo, ())
    members_before = algo.dynamic_agents.members
    _join(algo, SIZES[size])
    newcomers = [a for a in algo.dynamic_agents.members if a not in members_before]
    assert frozen_digest(algo, newcomers) == before
    start, curve, t0, next_eval = algo.dynamic_agents.episodes, [], time.perf_counter(), 0
    while True:
        done = algo.dynamic_agents.episodes - start
        if done >= next_eval:
            last = done >= args.episodes
            n_eval = args.final_eval_episodes if last else args.eval_episodes
            point = {"episodes": done, **scores(algo, size, newcomers, n_eval),
                     "eval_episodes": n_eval,
                     "seconds": round(time.perf_counter() - t0, 1)}
            curve.append(point)
            print(f"[{variant} {size} seed {seed}] episodes {done:5d} newcomer score "
                  f"{point['newcomer_score']:6.3f} team score {point['team_score']:6.3f}",
                  flush=True)
            next_eval += args.eval_every
            if last:
                break
        algo.train()
    events = [e for e in algo.dynamic_agents.events if e["event"] == "init_search"]
    old_at_new_size = scores(algo, size, OLD_PAIR, args.final_eval_episodes)
    out = {"curve": curve, "newcomers": newcomers, "selectors": selectors(algo),
           "search": ({"chosen": events[0]["chosen"], "returns": events[0]["returns"],
                       "episode": events[0]["episode"] - start} if events else None),
           "old_agents_at_new_size": old_at_new_size["newcomer_score"],
           "frozen_bitwise_unchanged": frozen_digest(algo, newcomers) == before,
           "seconds": round(time.perf_counter() - t0, 1)}
    algo.stop()
    return out


def worker(args):
    init_worker()
    if args.worker == "old_level":
        out = old_agent_level(args.worker_seed, args.final_eval_episodes)
    else:
        out = few_shot_run(args.worker, args.worker_size, args.worker_seed, args)
    Path(args.out).write_text(json.dumps(out))


# ---------------------------------------------------------------------------- summary
def score_at(curve, episodes):
    """Newcomer score at the evaluation nearest to ``episodes`` (evaluations fall at
    whole training iterations: 0, 128, 252, ... with 4 envs)."""
    return min(curve, key=lambda p: abs(p["episodes"] - episodes))["newcomer_score"]


def summarize(out, budget):
    table = {}
    for size, by_variant in out["runs"].items():
        for variant, by_seed in by_variant.items():
            rows = {}
            for seed, run in by_seed.items():
                level = out["old_agents"][seed]["newcomer_score"]
                target = 0.9 * level
                reached = next((p["episodes"] for p in run["curve"]
                                if p["newcomer_score"] >= target), None)
                rows[seed] = {
                    "old_agent_level": level, "target": target,
                    **{f"newcomer_score_at_{e}": score_at(run["curve"], e)
                       for e in (0, 250, 500, budget)},
                    "team_score_at_end": run["curve"][-1]["team_score"],
                    "old_agents_at_new_size": run["old_agents_at_new_size"],
                    "episodes_to_target": reached,
                    "final_at_target": run["curve"][-1]["newcomer_score"] >= target,
                    "frozen_bitwise_unchanged": run["frozen_bitwise_unchanged"],
                    "search_chose": run["search"]["chosen"] if run["search"] else None,
                    "selector_match": selector_match(run),
                    "old_selectors_by_type": old_selectors_by_type(run["selectors"],
                                                                   run["newcomers"]),
                }
            matches = [m for r in rows.values() for m in r["selector_match"].values()]
            table.setdefault(size, {})[variant] = {
                "per_seed": rows,
                "seeds_final_at_target": sum(r["final_at_target"] for r in rows.values()),
                "seeds": len(rows),
                "median_final_newcomer_score": float(np.median(
                    [r[f"newcomer_score_at_{budget}"] for r in rows.values()])),
                "selector_match_fraction": {
                    net: float(np.mean([m[net] for m in matches])) for net in ("policy", "value")}
                if matches else None,
            }
    return table


# ---------------------------------------------------------------------------- plots
def plot(out, stem="few_shot"):
    """``<stem>_<size>.png`` (newcomer score curves) and the selector scatter
    (``selectors.png`` for the main results, else ``<stem>_selectors.png``)."""
    plt = pyplot()
    for size, by_variant in out["runs"].items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for variant, by_seed in sorted(by_variant.items()):
            curves = list(by_seed.values())
            n = min(len(c["curve"]) for c in curves)
            x = [p["episodes"] for p in curves[0]["curve"][:n]]
            y = np.array([[p["newcomer_score"] for p in c["curve"][:n]] for c in curves])
            ax.plot(x, np.median(y, 0), label=f"{variant} ({len(curves)} seeds)")
            ax.fill_between(x, y.min(0), y.max(0), alpha=0.15)
        target = np.median([0.9 * v["newcomer_score"] for v in out["old_agents"].values()])
        ax.axhline(target, ls="--", c="gray", label="0.9 × old-agent level (median seed)")
        ax.set_xlabel("few-shot episodes since the join (shared weights frozen)")
        ax.set_ylabel("newcomer score")
        ax.set_title(f"2g2r → {size}: newcomers (median, min–max over seeds)")
        ax.legend(fontsize=7)
        save(fig, RESULTS / f"{stem}_{size}.png")

    # Fig. 7: every agent's selectors after softmax, coloured by true team.
    runs = [r for by_v in out["runs"].values() for v, by_s in by_v.items()
            if v == "search" for r in by_s.values()]
    if not runs:
        return
    name = "selectors.png" if stem == "few_shot" else f"{stem}_selectors.png"
    plot_selector_scatter(runs, "Selectors after softmax, 'search' start, all sizes and "
                          "seeds (jittered)", RESULTS / name)


def pretrained_selectors(tags, seeds):
    """Softmax selectors of the stage-1 models, per weights tag ("" = default training;
    "_sel" = `python -m benchmarks.reproduction.pretrain_2g2r --selector-lr 0.01 --tag
    _sel`), and whether the old
    agents' policy / value selectors separate by team (argmax)."""
    import pickle

    import torch

    out = {}
    for tag in tags:
        for seed in seeds:
            path = weights_path(seed, tag)
            if not path.exists():
                continue
            w = pickle.loads(path.read_bytes())
            sel = {a: {"policy": torch.softmax(torch.as_tensor(w[a]["policy_selector"]),
                                               -1).tolist(),
                       "value": torch.softmax(torch.as_tensor(w[a]["critic_selector"]),
                                              -1).tolist()}
                   for a in sorted(w) if a != "__shared__"}
            out.setdefault(tag or "default", {})[str(seed)] = {
                "selectors": sel, "separate_by_team": old_selectors_by_type(sel, ())}
    return out


# ---------------------------------------------------------------------------- main
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    p.add_argument("--variants", nargs="+", default=["search"], choices=list(VARIANTS))
    p.add_argument("--episodes", type=int, default=1000, help="few-shot budget")
    p.add_argument("--eval-every", type=int, default=125)
    p.add_argument("--eval-episodes", type=int, default=40)
    p.add_argument("--final-eval-episodes", type=int, default=200,
                   help="episodes of the final evaluation, the old agents at the new size "
                        "and the old-agent level (the numbers the target is judged on)")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--out", default=str(RESULTS / "few_shot.json"))
    p.add_argument("--summarize-only", action="store_true")
    p.add_argument("--pretrained-selectors", nargs="+", metavar="TAG",
                   help="only write the stage-1 models' selectors for these weight tags "
                        "('' = default) to results/selectors_pretrained.json")
    add_worker_args(p)
    args = p.parse_args(argv)
    set_env_defaults()
    if args.worker:
        return worker(args)
    if args.pretrained_selectors is not None:
        sel = {**base_metadata(), **pretrained_selectors(args.pretrained_selectors,
                                                         args.seeds)}
        (RESULTS / "selectors_pretrained.json").write_text(json.dumps(sel, indent=1))
        return print(json.dumps({k: {s: v["separate_by_team"] for s, v in by.items()}
                                 for k, by in sel.items() if isinstance(by, dict)
                                 and all("separate_by_team" in v for v in by.values())}))
    path = Path(args.out)
    out = json.loads(path.read_text()) if path.exists() else {}
    if args.summarize_only:
        return finish(out, path)
    require_models(args.seeds)
    for key, value in (("episodes", args.episodes),
                       ("final_eval_episodes", args.final_eval_episodes)):
        if out and out.get("settings", {}).get(key) != value:
            raise SystemExit(f"{path} holds runs with another {key} "
                             f"({out.get('settings', {}).get(key)}); use another --out")
    out.update({**base_metadata(),
                "settings": {"episodes": args.episodes, "eval_every": args.eval_every,
                             "eval_episodes": args.eval_episodes,
                             "final_eval_episodes": args.final_eval_episodes,
                             "num_envs": args.num_envs,
                             "variants": {v: VARIANTS[v] for v in VARIANTS},
                             "pretrain": FH_2G2R}})
    out.setdefault("old_agents", {})
    out.setdefault("runs", {})
    jobs = [("old_level", None, s) for s in args.seeds if str(s) not in out["old_agents"]]
    jobs += [(v, size, s) for size in args.sizes for v in args.variants for s in args.seeds
             if str(s) not in out["runs"].get(size, {}).get(v, {})]
    common = [str(x) for x in ("--episodes", args.episodes, "--eval-every", args.eval_every,
                               "--eval-episodes", args.eval_episodes,
                               "--final-eval-episodes", args.final_eval_episodes,
                               "--num-envs", args.num_envs)]

    def save():
        path.write_text(json.dumps(out, indent=1))

    def run(job):
        variant, size, seed = job
        result = run_worker(__spec__.name, "few_shot", variant, size, seed, common)
        if variant == "old_level":
            out["old_agents"][str(seed)] = result
        else:
            out["runs"].setdefault(size, {}).setdefault(variant, {})[str(seed)] = result
        save()

    save()
    old_jobs = [j for j in jobs if j[0] == "old_level"]
    with ThreadPoolExecutor(args.parallel) as pool:
        list(pool.map(run, old_jobs))               # targets first: runs are judged on them
        list(pool.map(run, [j for j in jobs if j[0] != "old_level"]))
    finish(out, path)


def finish(out, path):
    out["table"] = summarize(out, out["settings"]["episodes"])
    path.write_text(json.dumps(out, indent=1))
    plot(out, path.stem)
    for size, by_variant in out["table"].items():
        for variant, row in by_variant.items():
            print(f"{size} {variant:14s} final newcomer score median "
                  f"{row['median_final_newcomer_score']:.3f}, seeds at target "
                  f"{row['seeds_final_at_target']}/{row['seeds']}, selector match "
                  f"{row['selector_match_fraction']}")
            for seed, r in row["per_seed"].items():
                print(f"   seed {seed}: level {r['old_agent_level']:.3f} target "
                      f"{r['target']:.3f} | " + " ".join(
                          f"{k.rsplit('_', 1)[1]}:{r[k]:.3f}" for k in r
                          if k.startswith("newcomer_score_at_")) +
                      f" | reached at {r['episodes_to_target']} | team "
                      f"{r['team_score_at_end']:.3f} | old agents at {size} "
                      f"{r['old_agents_at_new_size']:.3f} | chose {r['search_chose']}")


if __name__ == "__main__":
    main()
