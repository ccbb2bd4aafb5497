"""Does a join keep what its start search found? The few-shot test's 3g1r join, per lever.

    python -m benchmarks.studies.join_fixture_probe --seeds 0 1 2 --dtype bfloat16 \
        --levers '{}' '{"few_shot_trust_radius": 0.25}' --points 3 10 30

The join of `tests/test_few_shot.py` (`tests/roma_helpers.red_join`: a red newcomer into
a 3g1r team whose old agents are behaviour-cloned from the scripted policy, always in
float32: cloned under bf16 the red policy comes out weaker, which is the fixture, not the
join). Per seed and lever (``dynamic_agents`` settings on top of the
test's): the newcomer score (20 fixed-seed episodes) at the join, after the start search,
and after each of ``--points`` learning iterations. Seconds a run, not hours: a lever's
first look before the join runs of `join_probes.py`.

Writes ``benchmarks/results/join_fixture_probe.json`` (runs merged by seed, dtype and
lever) and ``join_fixture_probe.png``.
"""

from __future__ import annotations

import argparse
import json
import sys

from benchmarks.lib import REPO, RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import init_worker, set_env_defaults

OUT = RESULTS / "join_fixture_probe.json"


def probe(seed: int, dtype: str, lever: dict, points) -> dict:
    from roma_helpers import red_join

    run = red_join(dtype, seed, points, **lever)
    return {"seed": seed, "dtype": dtype, "lever": lever, "at_join": run["at_join"],
            "chosen": run["chosen"], "start": run["decided"],
            "after": {str(k): v for k, v in run["after"].items()},
            "frozen_unchanged": run["frozen_unchanged"]}


def run_key(run: dict) -> str:
    return f"{run['dtype']}/{json.dumps(run['lever'], sort_keys=True)}/{run['seed']}"


def plot(doc, path) -> None:
    plt = pyplot()
    levers = sorted({json.dumps(r["lever"], sort_keys=True) for r in doc["runs"].values()})
    fig, axes = plt.subplots(1, len(levers), figsize=(4 * len(levers), 3.2), squeeze=False,
                             sharey=True)
    for ax, lever in zip(axes[0], levers, strict=True):
        for r in doc["runs"].values():
            if json.dumps(r["lever"], sort_keys=True) != lever:
                continue
            xs = [0, *map(int, r["after"])]
            ys = [r["start"], *r["after"].values()]
            ax.plot(xs, ys, marker="o", label=f"{r['dtype']} seed {r['seed']}")
        ax.set_title(lever if lever != "{}" else "defaults", fontsize=8)
        ax.set_xlabel("learning iterations after the search")
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("newcomer score")
    save(fig, path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--dtype", default="bfloat16", choices=["float32", "bfloat16"])
    p.add_argument("--levers", nargs="+", default=["{}"],
                   help="each a JSON dict of dynamic_agents settings")
    p.add_argument("--points", type=int, nargs="+", default=[3, 10, 30])
    p.add_argument("--out", default=str(OUT))
    args = p.parse_args(argv)
    sys.path.insert(0, str(REPO / "tests"))      # the test's fixture: roma_helpers
    set_env_defaults()
    init_worker()
    out = RESULTS / args.out if "/" not in args.out else args.out
    for lever in map(json.loads, args.levers):
        for seed in args.seeds:
            run = probe(seed, args.dtype, lever, args.points)
            print(json.dumps(run), flush=True)
            try:
                with open(out) as f:
                    doc = json.load(f)
            except FileNotFoundError:
                doc = {"runs": {}}
            doc.update(base_metadata())
            doc["runs"][run_key(run)] = run
            with open(out, "w") as f:
                json.dump(doc, f, indent=1)
    plot(doc, str(out).removesuffix(".json") + ".png")


if __name__ == "__main__":
    main()
