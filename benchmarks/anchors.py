"""Reference returns (anchors) of the scripted and random policies on both environments.

Why: a training benchmark reports a normalized score (R - R_random) / (R_scripted - R_random)
(see `rllib_roma.anchors.normalized_score`); this script measures R_random and R_scripted.

* Finding Home 2g2r, 3g3r, 4g4r, 8g8r: both teams scripted, and both teams random; the team
  return is the shared reward summed over the episode's 25 steps.
* Predator-Prey 3v1 and 6v1 (1 prey, 2 obstacles): predator policy x prey policy in
  {scripted, random}^2; predator return, prey return and touches per episode.

Episode i uses seed i (i = 0..N-1) for the env and the action spaces, so every run with the
same versions gives the same numbers. Writes rllib_roma/anchors.json (package data) and
benchmarks/results/anchors.png. Run from the repository root:

    python -m benchmarks.anchors                 # 200 episodes per configuration
    python -m benchmarks.anchors --episodes 500
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv
from rllib_roma.envs.policies import random_actions, run_episode, scripted_actions

from benchmarks.lib import REPO, RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save

POLICIES = {"scripted": scripted_actions, "random": random_actions}
FH_SIZES = {"2g2r": 2, "3g3r": 3, "4g4r": 4, "8g8r": 8}
PP_SIZES = {"3v1": 3, "6v1": 6}
PP_COMBOS = [(p, q) for p in ("scripted", "random") for q in ("scripted", "random")]


def run_metadata(seeds: list[int]) -> dict:
    return {
        **base_metadata(),
        "seeds": {"first": seeds[0], "last": seeds[-1], "count": len(seeds),
                  "note": "episode i: env.reset(seed=i), action spaces seeded from i"},
    }


# ---------------------------------------------------------------- statistics
def summarize(values) -> dict:
    """Mean, median, std (ddof=1) and a normal-approximation 95% CI of the mean."""
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    half = 1.96 * std / np.sqrt(n)
    return {"mean": mean, "median": float(np.median(x)), "std": std,
            "ci95": [mean - half, mean + half], "ci95_halfwidth": float(half), "n": n}


# ---------------------------------------------------------------- measurements
def finding_home(size: int, policy: str, seeds: list[int]) -> dict:
    env = FindingHomeEnv(num_green=size, num_red=size, capacity=8)
    fn = POLICIES[policy]
    returns = [run_episode(env, {"green": fn, "red": fn}, seed=s)["team_return"]["green"]
               for s in seeds]
    return summarize(returns)


def predator_prey(num_predators: int, pred: str, prey: str, seeds: list[int]) -> dict:
    env = PredatorPreyEnv(num_predators=num_predators, num_prey=1, num_obstacles=2, capacity=8)
    policies = {"predator": POLICIES[pred], "prey": POLICIES[prey]}
    eps = [run_episode(env, policies, seed=s) for s in seeds]
    return {
        "predator_return": summarize([e["team_return"]["predator"] for e in eps]),
        "prey_return": summarize([e["team_return"]["prey"] for e in eps]),
        "touches": summarize([e["touches"] for e in eps]),
    }


def _fmt(s: dict) -> str:
    return f"{s['mean']:9.2f} ± {s['ci95_halfwidth']:6.2f}"


# ---------------------------------------------------------------- plot
def plot(results: dict, path: Path) -> None:
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    fh = results["finding_home"]
    settings = list(fh)
    x = np.arange(len(settings))
    for k, (policy, colour) in enumerate([("scripted", "tab:green"), ("random", "tab:gray")]):
        means = [fh[s][policy]["mean"] for s in settings]
        errs = [fh[s][policy]["ci95_halfwidth"] for s in settings]
        ax1.bar(x + (k - 0.5) * 0.38, means, 0.38, yerr=errs, capsize=4, color=colour,
                label=f"{policy} (both teams)")
    ax1.set_xticks(x, settings)
    ax1.set_ylabel("team return per episode (25 steps)")
    ax1.set_title("Finding Home")
    ax1.axhline(0, color="black", lw=0.6)
    ax1.legend()

    pp = results["predator_prey"]
    combos = [f"predator={p},prey={q}" for p, q in PP_COMBOS]
    settings = list(pp)
    x = np.arange(len(combos))
    width = 0.8 / len(settings)
    for k, s in enumerate(settings):
        means = [pp[s][c]["predator_return"]["mean"] for c in combos]
        errs = [pp[s][c]["predator_return"]["ci95_halfwidth"] for c in combos]
        ax2.bar(x + (k - (len(settings) - 1) / 2) * width, means, width, yerr=errs, capsize=4,
                label=s)
    ax2.set_xticks(x, [c.replace(",", "\n") for c in combos], fontsize=8)
    ax2.set_ylabel("predator return per episode")
    ax2.set_title("Predator-Prey (1 prey, 2 obstacles)")
    ax2.axhline(0, color="black", lw=0.6)
    ax2.legend()
    n = next(iter(fh.values()))["scripted"]["n"]
    fig.suptitle(f"Reference policies: mean ± 95% CI of the mean over {n} episodes")
    save(fig, path, dpi=120)


# ---------------------------------------------------------------- main
def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200,
                        help="episodes per configuration, seeds 0..N-1 (default 200)")
    parser.add_argument("--out", type=Path, default=REPO / "rllib_roma" / "anchors.json",
                        help="JSON output (package data; the PNG goes to benchmarks/results)")
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes is {args.episodes}; it must be >= 2 (100+ recommended)")
    seeds = list(range(args.episodes))
    t_all = time.perf_counter()

    results: dict = {"finding_home": {}, "predator_prey": {}}
    for name, size in FH_SIZES.items():
        results["finding_home"][name] = {}
        for policy in ("scripted", "random"):
            t = time.perf_counter()
            r = finding_home(size, policy, seeds)
            results["finding_home"][name][policy] = r
            print(f"[finding_home {name:5s} {policy:8s}] team return {_fmt(r)}  "
                  f"({len(seeds)} eps, {time.perf_counter() - t:.1f}s)", flush=True)
    for name, n_pred in PP_SIZES.items():
        results["predator_prey"][name] = {}
        for pred, prey in PP_COMBOS:
            t = time.perf_counter()
            r = predator_prey(n_pred, pred, prey, seeds)
            key = f"predator={pred},prey={prey}"
            results["predator_prey"][name][key] = r
            print(f"[predator_prey {name} {key:34s}] predator {_fmt(r['predator_return'])}  "
                  f"prey {_fmt(r['prey_return'])}  touches {_fmt(r['touches'])}  "
                  f"({len(seeds)} eps, {time.perf_counter() - t:.1f}s)", flush=True)

    doc = {
        **run_metadata(seeds),
        "episodes": args.episodes,
        "configs": {
            "finding_home": {k: {"num_green": v, "num_red": v, "capacity": 8, "max_cycles": 25}
                             for k, v in FH_SIZES.items()},
            "predator_prey": {k: {"num_predators": v, "num_prey": 1, "num_obstacles": 2,
                                  "capacity": 8, "max_cycles": 25}
                              for k, v in PP_SIZES.items()},
        },
        "definitions": {
            "finding_home": "results[setting][policy]: the policy drives both teams; "
                            "stats of the team return (shared reward summed over the episode)",
            "predator_prey": "results[setting]['predator=P,prey=Q']: predator_return = shared "
                             "predator reward summed over the episode; prey_return = the "
                             "prey's reward summed; touches = overlapping predator-prey pairs "
                             "summed over steps",
            "stats": "mean, median, std (ddof=1), ci95 = mean ± 1.96 std/sqrt(n)",
            "normalized_score": "rllib_roma.anchors.normalized_score",
        },
        "elapsed_s": round(time.perf_counter() - t_all, 1),
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    png = RESULTS / "anchors.png"
    plot(results, png)

    print(f"\nMean ± 95% CI over {len(seeds)} episodes (seeds 0..{seeds[-1]})")
    print(f"{'Finding Home':12s} {'scripted':>18s} {'random':>18s}")
    for name, r in results["finding_home"].items():
        print(f"{name:12s} {_fmt(r['scripted']):>18s} {_fmt(r['random']):>18s}")
    print(f"\n{'Predator-Prey':8s} {'combo':34s} {'predator return':>18s} {'prey return':>18s} "
          f"{'touches':>18s}")
    for name, combos in results["predator_prey"].items():
        for key, r in combos.items():
            print(f"{name:8s} {key:34s} {_fmt(r['predator_return']):>18s} "
                  f"{_fmt(r['prey_return']):>18s} {_fmt(r['touches']):>18s}")
    print(f"\nwrote {args.out} and {png} ({doc['elapsed_s']}s)")
    return doc


if __name__ == "__main__":
    main()
