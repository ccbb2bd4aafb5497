"""Environment step speed: joint steps/s of our envs beside mpe2's closest counterparts.

Why: the training benchmarks' wall-clock budget depends on how fast the envs step; this
shows our dynamic-team envs cost about what mpe2's own scenarios cost at the same agent
counts, and that the observation capacity (padding slots) adds little.

A joint step is one ``env.step(actions)`` for the whole team; actions are uniform random
(one ``numpy.random.Generator`` per env, fixed seed), and the env is reset when
``env.agents`` is empty (every 25 steps), reset time included. Each row's two envs are timed
alternately, ``--repeats`` times ``--steps`` steps each after ``--warmup`` steps, and the
median rate is reported. Writes benchmarks/results/env_speed.json and env_speed.png. Run
from the repository root:

    python -m benchmarks.env_speed
    python -m benchmarks.env_speed --steps 1000 --repeats 3     # quicker
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from mpe2 import simple_spread_v4, simple_tag_v4
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import command, git_info, machine, versions
from benchmarks.lib.plotting import pyplot, save

DIFFERENCES = [
    "simple_spread N=k has k landmarks (one per agent); Finding Home has 2 homes, whatever "
    "the number of agents. simple_spread agents have radius 0.15 (ours 0.05).",
    "mpe2 computes its soft-contact forces in a Python double loop over entity pairs; ours "
    "(envs/physics.py) does the same formula in numpy, all pairs at once.",
    "mpe2's parallel_env wraps an AEC env (agents stepped one at a time, physics once per "
    "cycle); ours is a native ParallelEnv.",
    "Observations: mpe2 builds one flat vector per agent (simple_spread N=16: 96 floats); "
    "ours builds a token matrix over every slot up to capacity plus landmarks, with a mask "
    "(8g8r, capacity 8: 18 x 9; capacity 32: 66 x 9).",
    "simple_tag's default reward is unshaped (shape=False); our Predator-Prey adds the 0.1 "
    "distance shaping. Bodies and obstacles are the same.",
    "Our envs also carry the dynamic-team bookkeeping (roster, schedule, dropout checks).",
]


# ---------------------------------------------------------------- rows
def rows() -> list[dict]:
    """Each row: (label, factory) for ours and for the reference it is compared with."""
    def fh(n, cap=8):
        return lambda: FindingHomeEnv(num_green=n, num_red=n, capacity=cap)

    def spread(n):
        return lambda: simple_spread_v4.parallel_env(N=n)

    return [
        {"row": "FH 2g2r vs simple_spread N=4", "agents": 4,
         "ours": ("finding_home 2g2r cap8", fh(2)), "ref": ("simple_spread N=4", spread(4))},
        {"row": "FH 4g4r vs simple_spread N=8", "agents": 8,
         "ours": ("finding_home 4g4r cap8", fh(4)), "ref": ("simple_spread N=8", spread(8))},
        {"row": "FH 8g8r vs simple_spread N=16", "agents": 16,
         "ours": ("finding_home 8g8r cap8", fh(8)), "ref": ("simple_spread N=16", spread(16))},
        {"row": "PP 3v1 vs simple_tag 3v1", "agents": 4,
         "ours": ("predator_prey 3v1 2obs cap8",
                  lambda: PredatorPreyEnv(num_predators=3, num_prey=1, num_obstacles=2)),
         "ref": ("simple_tag 3adv 1good 2obs",
                 lambda: simple_tag_v4.parallel_env(num_adversaries=3, num_good=1,
                                                    num_obstacles=2))},
        {"row": "FH 8g8r capacity 32 vs capacity 8", "agents": 16, "capacity_check": True,
         "ours": ("finding_home 8g8r cap32", fh(8, 32)), "ref": ("finding_home 8g8r cap8", fh(8))},
    ]


class Runner:
    """One env stepped with uniform random discrete actions, auto-reset when done."""

    def __init__(self, factory, seed: int):
        self.env = factory()
        self.env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        agent = self.env.agents[0]
        self.n_actions = int(self.env.action_space(agent).n)
        space = self.env.observation_space(agent)
        self.obs_shape = ({k: list(v.shape) for k, v in space.spaces.items()}
                          if hasattr(space, "spaces") else list(space.shape))

    def run(self, steps: int) -> float:
        """Steps ``steps`` joint steps; returns the rate in joint steps per second."""
        env, rng, n = self.env, self.rng, self.n_actions
        t = time.perf_counter()
        for _ in range(steps):
            if not env.agents:
                env.reset()
            agents = env.agents
            env.step(dict(zip(agents, rng.integers(0, n, len(agents)).tolist(), strict=True)))
        return steps / (time.perf_counter() - t)


def measure_row(row: dict, args) -> dict:
    ours, ref = Runner(row["ours"][1], args.seed), Runner(row["ref"][1], args.seed)
    ours.run(args.warmup)
    ref.run(args.warmup)
    rates = {"ours": [], "ref": []}
    for _ in range(args.repeats):       # alternate, so background load hits both alike
        rates["ours"].append(ours.run(args.steps))
        rates["ref"].append(ref.run(args.steps))
    out = {"row": row["row"], "agents": row["agents"],
           "capacity_check": row.get("capacity_check", False)}
    for side, runner in (("ours", ours), ("ref", ref)):
        r = rates[side]
        out[side] = {"env": row[side][0], "median_steps_per_s": float(np.median(r)),
                     "min": float(min(r)), "max": float(max(r)), "repeats": r,
                     "obs_shape": runner.obs_shape}
    out["ratio_ours_over_ref"] = out["ours"]["median_steps_per_s"] / \
        out["ref"]["median_steps_per_s"]
    # Median of the per-repeat ratios (each pair timed back to back): less load-sensitive.
    out["ratio_paired_median"] = float(np.median(np.divide(rates["ours"], rates["ref"])))
    return out


# ---------------------------------------------------------------- plot
def plot(table: list[dict], path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11, 4.8))
    x = np.arange(len(table))
    for k, (side, colour) in enumerate([("ours", "tab:blue"), ("ref", "tab:orange")]):
        med = np.array([r[side]["median_steps_per_s"] for r in table])
        lo = med - np.array([r[side]["min"] for r in table])
        hi = np.array([r[side]["max"] for r in table]) - med
        ax.bar(x + (k - 0.5) * 0.38, med, 0.38, yerr=[lo, hi], capsize=3, color=colour,
               label="ours" if side == "ours" else "reference (mpe2; last row: capacity 8)")
    for i, r in enumerate(table):
        top = max(r["ours"]["max"], r["ref"]["max"])
        ax.text(i, top * 1.02, f"x{r['ratio_ours_over_ref']:.2f}", ha="center", fontsize=9)
    ax.set_xticks(x, [f"{r['ours']['env']}\nvs {r['ref']['env']}" for r in table], fontsize=7)
    ax.set_ylabel("joint steps / s (median, bars: min-max)")
    ax.set_title("Env speed, random actions, auto-reset (ratio = ours / reference)")
    ax.legend(loc="upper right", fontsize=8)
    save(fig, path, dpi=120)


# ---------------------------------------------------------------- main
def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="joint steps per repeat")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per env")
    parser.add_argument("--warmup", type=int, default=500, help="untimed steps first")
    parser.add_argument("--seed", type=int, default=0, help="env reset and action seed")
    parser.add_argument("--out", type=Path, default=RESULTS / "env_speed.json",
                        help="JSON output (the PNG goes beside it)")
    args = parser.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} is {getattr(args, name)}; it must be >= 1")
    if args.warmup < 0:
        parser.error(f"--warmup is {args.warmup}; it must be >= 0")

    load_before = os.getloadavg()
    t_all = time.perf_counter()
    table = []
    for row in rows():
        r = measure_row(row, args)
        table.append(r)
        print(f"[{r['row']:34s}] {r['ours']['env']:27s} {r['ours']['median_steps_per_s']:8.0f}"
              f"/s   {r['ref']['env']:27s} {r['ref']['median_steps_per_s']:8.0f}/s   "
              f"ratio {r['ratio_ours_over_ref']:.2f}", flush=True)

    doc = {
        "command": command(),
        "argv": sys.argv,
        "python_executable": sys.executable,
        "seeds": {"env_reset": args.seed, "actions": f"numpy.random.default_rng({args.seed})",
                  "note": "reset(seed) once, then reset() with no seed on each auto-reset"},
        "settings": {"steps": args.steps, "repeats": args.repeats, "warmup": args.warmup,
                     "actions": "uniform random discrete", "max_cycles": 25,
                     "statistic": "median over repeats; the two envs of a row alternate"},
        "versions": versions(),
        "machine": {**machine(), "loadavg_before": list(load_before),
                    "loadavg_after": list(os.getloadavg())},
        "git": git_info(),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "elapsed_s": round(time.perf_counter() - t_all, 1),
        "differences_from_mpe2": DIFFERENCES,
        "table": table,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    png = args.out.with_suffix(".png")
    plot(table, png)

    print(f"\nJoint steps/s, median of {args.repeats} x {args.steps} steps "
          f"(warm-up {args.warmup}), seed {args.seed}")
    print(f"{'row':34s} {'ours':>10s} {'reference':>10s} {'ratio':>6s} {'paired':>7s}")
    for r in table:
        print(f"{r['row']:34s} {r['ours']['median_steps_per_s']:10.0f} "
              f"{r['ref']['median_steps_per_s']:10.0f} {r['ratio_ours_over_ref']:6.2f} "
              f"{r['ratio_paired_median']:7.2f}")
    print("ratio = ours median / reference median; paired = median of per-repeat ratios; "
          "last row: capacity 32 / capacity 8")
    print("\nHow the mpe2 comparison differs:")
    for d in DIFFERENCES:
        print(f"  - {d}")
    print(f"\nload average before/after: {load_before[0]:.2f} / {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    print(f"wrote {args.out} and {png} ({doc['elapsed_s']}s)")
    return doc


if __name__ == "__main__":
    main()
