"""Summary of the baselines' parity sweep (`benchmarks/studies/sweep_baselines.sh`): one line per
point, episodes to a normalized score of 0.8 and the final score, and the chosen point
per algorithm (fewest episodes to 0.8; ties: higher final score). Writes
`benchmarks/results/sweep/summary.json` and `summary.png`.

Each point is read from its run's log (`results/sweep/<point>.log`: the evaluation lines
`benchmarks/learn_fixed_team.py` prints, one process per point). The first sweep's per-point JSON
files were overwritten by one another (their runs shared part-file names, fixed since),
so the logs are the record.

    python -m benchmarks.studies.sweep_summary
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from benchmarks.lib import RESULTS
from benchmarks.lib.plotting import pyplot, save

SWEEP = RESULTS / "sweep"


LINE = re.compile(r"\[(\S+) FH seed (\d+)\] episodes\s+(\d+)\s+train\s+(\d+)s\s+"
                  r"greedy team return\s+(\S+)\s+normalized\s+(\S+)")
POINT = re.compile(r"_(lr|tau)([0-9.e-]+)$")


def read_point(path: Path) -> dict:
    curve, algo = [], None
    for line in path.read_text().splitlines():
        m = LINE.search(line)
        if m:
            algo = m.group(1)
            curve.append((int(m.group(3)), float(m.group(6))))
    setting = POINT.search(path.stem)
    reached = next((e for e, score in curve if score >= 0.8), None)
    return {"point": path.stem, "algorithm": algo, setting.group(1): float(setting.group(2)),
            "episodes": curve[-1][0] if curve else 0, "episodes_to_0.8": reached,
            "final_normalized_score": curve[-1][1] if curve else None, "curve": curve}


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    points = [read_point(p) for p in sorted(SWEEP.glob("*.log"))]
    chosen = {}
    for p in points:
        key = (p["episodes_to_0.8"] if p["episodes_to_0.8"] is not None else float("inf"),
               -p["final_normalized_score"])
        best = chosen.get(p["algorithm"])
        if best is None or key < best[0]:
            chosen[p["algorithm"]] = (key, p["point"])
    out = {"points": [{k: v for k, v in p.items() if k != "curve"} for p in points],
           "chosen": {a: c[1] for a, c in chosen.items()},
           "rule": "fewest episodes to 0.8 (evaluated every 250), ties: higher final score"}
    (SWEEP / "summary.json").write_text(json.dumps(out, indent=1))
    for p in out["points"]:
        print(f"{p['point']:20s} {p['algorithm']:15s} lr {p.get('lr')}  tau {p.get('tau')}  "
              f"to 0.8: {p['episodes_to_0.8']}  final {p['final_normalized_score']:.3f}")
    print("chosen:", out["chosen"])

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, algo in zip(axes, ("MATD3Attention", "MAAC"), strict=True):
        for p in points:
            if p["algorithm"] == algo:
                xs, ys = zip(*p["curve"], strict=True)
                ax.plot(xs, ys, label=p["point"])
        ax.axhline(0.8, ls="--", c="gray")
        ax.set_title(f"{algo} sweep, Finding Home 2g2r, seed 0")
        ax.set_xlabel("training episodes")
        ax.legend()
    axes[0].set_ylabel("normalized score (greedy, 20 episodes)")
    save(fig, SWEEP / "summary.png")


if __name__ == "__main__":
    main()
