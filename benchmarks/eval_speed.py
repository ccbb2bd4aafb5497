"""Evaluation speed: a 200-episode newcomer score, per-env path vs batched path.

Why: every join in the reproduction is judged by `rllib_roma.evaluation.newcomer_score`
(three runs of the same fixed seeds: the newcomers on their module, random, scripted);
its cost was mostly stepping one Python env object per episode. Since issue 29 the three
runs play in one side-by-side pass, and Finding Home episodes whose roster cannot change
step together as arrays (`rllib_roma.envs.finding_home_batch`). This script times both
paths in one run and checks that they give the same returns:

* ``per_env``: one env object per (controller, episode), stepped side by side — the path
  `play_episodes` takes when the batch does not apply (forced here by making
  `finding_home_batch.why_not` give a reason);
* ``batched``: the default for Finding Home without schedule, dropout or arrivals.

Setup: an untrained RoMA module of the default size (torch seed 0, inference only; the
timing does not depend on the weights), Finding Home ``<n>g<n>r`` with capacity max(8, n),
newcomers ``green_<n-1>`` and ``red_<n-1>`` (one per team), ``--episodes`` episodes from
seed ``--seed``, torch on 1 thread. Each repeat times both paths back to back (alternating
which goes first); the median over ``--repeats`` is reported. Writes
benchmarks/results/eval_speed.json and eval_speed.png. Run from the repository root:

    python -m benchmarks.eval_speed
    python -m benchmarks.eval_speed --episodes 40 --repeats 1     # quicker
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from pathlib import Path
from unittest import mock

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save

PATHS = ("per_env", "batched")
#: Returns of the two paths may differ by float noise only; they are equal in practice.
TOLERANCE = 1e-9


def untrained_module(env_config: dict):
    """A RoMA module of the default size for ``env_config``'s roster (inference only)."""
    import torch

    from rllib_roma import RoMAConfig
    from rllib_roma.algorithms.roma.default_roma_rl_module import roma_module_spec

    cfg = RoMAConfig().environment("finding_home", env_config=env_config)
    probe = cfg.make_probe_env()
    first = probe.possible_agents[0]
    torch.manual_seed(0)
    spec = roma_module_spec(cfg.roma_model_config(probe), cfg.initial_agent_ids(probe),
                            probe.observation_spaces[first], probe.action_spaces[first],
                            True, classes=cfg.module_classes())
    return spec.build()


def timed_score(path: str, module, env_config: dict, newcomers, episodes: int, seed: int):
    """(seconds, newcomer_score result) of one call on ``path``."""
    from rllib_roma import evaluation

    force = mock.patch.object(evaluation, "why_not", lambda env: "per-env path forced") \
        if path == "per_env" else contextlib.nullcontext()
    with force:
        t = time.perf_counter()
        out = evaluation.newcomer_score(module, "finding_home", env_config, newcomers,
                                        episodes=episodes, seed=seed)
        return time.perf_counter() - t, out


def measure_size(n: int, args) -> dict:
    env_config = {"num_green": n, "num_red": n, "capacity": max(8, n)}
    newcomers = [f"green_{n - 1}", f"red_{n - 1}"]
    module = untrained_module(env_config)
    timed_score("batched", module, env_config, newcomers, 2, args.seed)       # warm-up
    seconds, results = {p: [] for p in PATHS}, {p: [] for p in PATHS}
    for rep in range(args.repeats):
        for path in (PATHS if rep % 2 == 0 else PATHS[::-1]):
            s, out = timed_score(path, module, env_config, newcomers, args.episodes, args.seed)
            seconds[path].append(s)
            results[path].append(out)
            print(f"[{n}g{n}r repeat {rep}] {path:8s} {s:7.2f} s  returns "
                  f"{ {k: round(v, 4) for k, v in out['returns'].items()} }", flush=True)
    diffs = [abs(a["returns"][k] - b["returns"][k])
             for a in results["per_env"] + results["batched"] for b in results["per_env"]
             for k in a["returns"]]
    diffs.append(abs(results["per_env"][0]["score"] - results["batched"][0]["score"]))
    med = {p: float(np.median(seconds[p])) for p in PATHS}
    return {
        "size": f"{n}g{n}r", "env_config": env_config, "newcomers": newcomers,
        "seconds": {p: {"median": med[p], "min": min(seconds[p]), "max": max(seconds[p]),
                        "repeats": seconds[p]} for p in PATHS},
        "speedup_median": med["per_env"] / med["batched"],
        "returns": {p: results[p][0]["returns"] for p in PATHS},
        "score": {p: results[p][0]["score"] for p in PATHS},
        "max_abs_difference": float(max(diffs)),
        "agree": bool(max(diffs) <= TOLERANCE),
    }


def plot(table: list[dict], path: Path, episodes: int) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = np.arange(len(table))
    for k, (p, colour) in enumerate([("per_env", "tab:orange"), ("batched", "tab:blue")]):
        med = np.array([r["seconds"][p]["median"] for r in table])
        lo = med - np.array([r["seconds"][p]["min"] for r in table])
        hi = np.array([r["seconds"][p]["max"] for r in table]) - med
        ax.bar(x + (k - 0.5) * 0.38, med, 0.38, yerr=[lo, hi], capsize=3, color=colour,
               label="per-env path (one env object per episode)" if p == "per_env"
               else "batched path (FindingHomeBatch)")
    for i, r in enumerate(table):
        top = r["seconds"]["per_env"]["max"]
        ax.text(i, top * 1.03, f"x{r['speedup_median']:.1f}", ha="center", fontsize=10)
    ax.set_xticks(x, [f"Finding Home {r['size']}" for r in table])
    ax.set_ylabel("seconds (median, bars: min-max)")
    ax.set_title(f"newcomer_score, {episodes} episodes x 3 controllers, 1 torch thread")
    ax.set_ylim(0, max(r["seconds"]["per_env"]["max"] for r in table) * 1.15)
    ax.legend(loc="upper left", fontsize=8)
    save(fig, path, dpi=120)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200, help="episodes per controller")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per path")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 8],
                        help="team sizes n (Finding Home ngnr)")
    parser.add_argument("--seed", type=int, default=10_000, help="first episode's seed")
    parser.add_argument("--out", type=Path, default=RESULTS / "eval_speed.json",
                        help="JSON output (the PNG goes beside it)")
    args = parser.parse_args(argv)
    for name in ("episodes", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} is {getattr(args, name)}; it must be >= 1")
    if any(n < 1 for n in args.sizes):
        parser.error(f"--sizes {args.sizes}: every size must be >= 1")

    import torch

    torch.set_num_threads(1)
    load_before = os.getloadavg()
    t_all = time.perf_counter()
    table = [measure_size(n, args) for n in args.sizes]
    meta = base_metadata()
    meta["versions"]["torch"] = torch.__version__
    meta["machine"].update(loadavg_before=list(load_before), loadavg_after=list(os.getloadavg()))
    doc = {
        **meta,
        "settings": {"episodes": args.episodes, "repeats": args.repeats, "seed": args.seed,
                     "torch_threads": 1, "module": "untrained RoMA, default size, torch seed 0",
                     "statistic": "median over repeats; the two paths alternate within each",
                     "tolerance": TOLERANCE},
        "elapsed_s": round(time.perf_counter() - t_all, 1),
        "table": table,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    png = args.out.with_suffix(".png")
    plot(table, png, args.episodes)

    print(f"\nnewcomer_score, {args.episodes} episodes, median of {args.repeats}")
    print(f"{'size':6s} {'per-env s':>10s} {'batched s':>10s} {'speed-up':>9s} {'max |diff|':>11s}")
    for r in table:
        print(f"{r['size']:6s} {r['seconds']['per_env']['median']:10.2f} "
              f"{r['seconds']['batched']['median']:10.2f} {r['speedup_median']:9.1f} "
              f"{r['max_abs_difference']:11.2e}")
    print(f"load average before/after: {load_before[0]:.2f} / {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} CPUs\nwrote {args.out} and {png} ({doc['elapsed_s']}s)")
    bad = [r["size"] for r in table if not r["agree"]]
    if bad:
        raise SystemExit(f"the two paths' returns differ by more than {TOLERANCE} at {bad}; "
                         f"see {args.out}")
    return doc


if __name__ == "__main__":
    main()
