"""Where does a trained RoMA agent keep its type: in its ID embedding or its selectors?

    python benchmarks/type_carrier.py --seeds 0 1 2          # after pretrain_2g2r.py

The paper's Fig. 7 shows the selectors settling on an agent's type. Here (issue 8) the
selectors of the 2g2r models stay near uniform, so this checks directly what makes an
agent go to its own home: on each seed's 2g2r model, green_0 (and then red_0) gets the
*other* team's agent's policy embedding, or its policy selector, or both, and its newcomer
score (`rllib_roma.evaluation.newcomer_score`, that agent switched, 40 fixed seeds) is
measured. A score near its own level = the swapped part does not carry the type; near or
below 0 = it does (the agent heads for the other team's home). Nothing trains.

Writes ``benchmarks/results/type_carrier.json`` and ``type_carrier.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pretrain_2g2r import weights_path  # noqa: E402
from reproduce_runs import pretrained  # noqa: E402
from run_metadata import base_metadata  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PAIRS = (("green_0", "red_0"), ("red_0", "green_0"))
#: swap -> the agent parameters taken from the other team's agent
SWAPS = {"none": (), "embedding": ("policy_embedding",), "selector": ("policy_selector",),
         "both": ("policy_embedding", "policy_selector")}


def measure(seed, episodes):
    import torch

    from rllib_roma.evaluation import newcomer_score

    algo = pretrained("RoMA", seed, 1, {})
    try:
        m = algo.learner_group._learner.module
        env_config = {**algo.config.env_config, "members": algo.dynamic_agents.members}
        out = {}
        for agent, other in PAIRS:
            own = {n: getattr(m[agent], n).detach().clone() for s in SWAPS.values() for n in s}
            out[agent] = {}
            for swap, names in SWAPS.items():
                with torch.no_grad():
                    for n in names:
                        getattr(m[agent], n).copy_(getattr(m[other], n))
                out[agent][swap] = newcomer_score(m, "finding_home", env_config, [agent],
                                                  episodes=episodes)["score"]
                with torch.no_grad():
                    for n, t in own.items():
                        getattr(m[agent], n).copy_(t)
                print(f"seed {seed} {agent} with {other}'s {swap:9s}: newcomer score "
                      f"{out[agent][swap]:6.3f}", flush=True)
        return out
    finally:
        algo.stop()


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    seeds = sorted(out["seeds"])
    width = 0.8 / len(SWAPS)
    for i, swap in enumerate(SWAPS):
        vals = [[out["seeds"][s][a][swap] for a, _ in PAIRS] for s in seeds]
        x = np.arange(len(seeds) * len(PAIRS)) + i * width
        ax.bar(x, np.ravel(vals), width, label=f"other team's {swap}" if swap != "none"
               else "own parameters")
    ax.set_xticks(np.arange(len(seeds) * len(PAIRS)) + 0.4 - width / 2)
    ax.set_xticklabels([f"seed {s}\n{a}" for s in seeds for a, _ in PAIRS], fontsize=8)
    ax.axhline(0, c="gray", lw=0.8)
    ax.set_ylabel("newcomer score of that agent")
    ax.set_title("2g2r models: which part of an agent carries its type")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "type_carrier.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=40)
    args = p.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    missing = [s for s in args.seeds if not weights_path(s).exists()]
    if missing:
        raise SystemExit(f"no 2g2r model for seeds {missing}; run `python benchmarks/"
                         f"pretrain_2g2r.py --seeds {' '.join(map(str, missing))}`")
    import ray
    import torch

    import rllib_roma  # noqa: F401
    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(1)
    init_ray(num_cpus=1, logging_level="ERROR", log_to_driver=False)
    out = {**base_metadata(), "settings": {"episodes": args.episodes, "swaps": SWAPS},
           "seeds": {str(s): measure(s, args.episodes) for s in args.seeds}}
    out["median"] = {swap: float(np.median([out["seeds"][s][a][swap]
                                            for s in out["seeds"] for a, _ in PAIRS]))
                     for swap in SWAPS}
    print("median over seeds and agents:", json.dumps(out["median"]))
    (RESULTS / "type_carrier.json").write_text(json.dumps(out, indent=1))
    plot(out)
    ray.shutdown()


if __name__ == "__main__":
    main()
