"""Where does a trained RoMA agent keep its type: in its ID embedding or its selectors?

    python -m benchmarks.studies.type_carrier --seeds 0 1 2     # after pretrain_2g2r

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

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import pretrained, require_models
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import init_worker, set_env_defaults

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
    plt = pyplot()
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
    save(fig, RESULTS / "type_carrier.png")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=40)
    args = p.parse_args(argv)
    set_env_defaults()
    require_models(args.seeds)
    import ray

    init_worker()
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
