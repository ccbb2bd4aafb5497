"""What one join costs on a cluster (issue 31): the calls, the bytes, the seconds.

    python -m benchmarks.join_cost                      # 2g2r and 8g8r, 1 and 2 learners

Per join of one agent (`RoMA.add_agents`, few-shot start ``all_mean``: no start search),
counted on the driver around `roster_sync`: learner calls (one `foreach_learner`, run by
every learner), runner calls (one per env runner), and the bytes each carries, as Ray
pickles them (the call's closure out; the learner's answer back: the multi-module spec and
every module's inference-only weights). With several learners, also the bytes each
learner broadcasts so that all start from the first one's weights
(`RoMATorchLearner.bytes_broadcast`), and, per update, the bytes of the gradient
all-reduce (every trainable parameter once, float32, plus one flag per parameter: in a
few-shot phase the newcomers' own, in normal training all). The
seconds are the join's wall time (median of ``--repeats`` joins, one algorithm per
(size, learners)). Writes ``benchmarks/results/join_cost.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import set_env_defaults


def measure(n: int, num_learners: int, repeats: int) -> dict:
    from ray import cloudpickle

    from rllib_roma import RoMAConfig
    from rllib_roma.algorithms.roma import roma as roma_module

    calls = {"learner_calls": 0, "runner_calls": 0, "bytes_to_learners": 0,
             "bytes_from_learners": 0, "bytes_to_runners": 0}
    real_learners, real_runners = roma_module.apply_to_learners, roma_module.apply_to_runners

    def apply_to_learners(learner_group, change, specs, lr, configs):
        calls["learner_calls"] += 1
        calls["bytes_to_learners"] += len(cloudpickle.dumps((specs, change, lr))) * max(
            1, num_learners)
        weights = real_learners(learner_group, change, specs, lr, configs)
        spec = configs[0].rl_module_spec if specs else None
        calls["bytes_from_learners"] += len(cloudpickle.dumps((spec, weights)))
        return weights

    def apply_to_runners(groups, module_specs, weights, members, *args, **kwargs):
        runners = sum(g.num_remote_workers() or 1 for g in groups)
        calls["runner_calls"] += runners
        calls["bytes_to_runners"] += runners * len(
            cloudpickle.dumps((module_specs, weights, members)))
        return real_runners(groups, module_specs, weights, members, *args, **kwargs)

    roma_module.apply_to_learners, roma_module.apply_to_runners = \
        apply_to_learners, apply_to_runners
    cfg = (RoMAConfig()
           .environment("finding_home", env_config={"num_green": n, "num_red": n,
                                                    "capacity": n + repeats})
           .env_runners(num_env_runners=1, num_envs_per_env_runner=2,
                        num_cpus_per_env_runner=0.5)
           .learners(num_learners=num_learners,
                     num_cpus_per_learner=0.5 if num_learners > 1 else "auto")
           .dynamic_agents(new_agent_init="all_mean"))
    algo = cfg.build_algo()
    try:
        def broadcast(lrn):
            return getattr(lrn, "bytes_broadcast", 0)

        def all_reduce_bytes(lrn):
            """(in the few-shot phase: the newcomers' parameters; in normal training:
            every optimizer parameter)."""
            phase = lrn._named_trainable()
            every = [p for m in lrn.module.keys() for _, p in lrn._optimizer_params(m)]
            return (4 * (sum(p.numel() for _, p in phase) + len(phase)),
                    4 * (sum(p.numel() for p in every) + len(every)))

        def total_broadcast():
            return sum(r.get() for r in
                       algo.learner_group.foreach_learner(broadcast).result_or_errors)

        seconds, per_join = [], []
        for _ in range(repeats):
            before, b0 = dict(calls), total_broadcast()
            t = time.perf_counter()
            algo.add_agents("green")
            seconds.append(time.perf_counter() - t)
            row = {k: calls[k] - before[k] for k in calls}
            row["bytes_broadcast_per_learner"] = (total_broadcast() - b0) // max(
                1, num_learners) if num_learners > 1 else 0
            per_join.append(row)
        reduce = algo.learner_group.foreach_learner(all_reduce_bytes).result_or_errors
        out = {k: int(np.median([r[k] for r in per_join])) for k in per_join[0]}
        out.update({"size": f"{n}g{n}r", "num_learners": num_learners,
                    "join_seconds_median": float(np.median(seconds)),
                    "join_seconds": seconds,
                    "all_reduce_bytes_per_update_in_phase": reduce[0].get()[0]
                    if num_learners > 1 else 0,
                    "all_reduce_bytes_per_update_training": reduce[0].get()[1]
                    if num_learners > 1 else 0})
        return out
    finally:
        algo.stop()
        roma_module.apply_to_learners, roma_module.apply_to_runners = \
            real_learners, real_runners


def plot(rows, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    keys = ["bytes_to_learners", "bytes_from_learners", "bytes_to_runners",
            "bytes_broadcast_per_learner"]
    labels = [f"{r['size']}\n{r['num_learners'] or 1} learner(s)" for r in rows]
    x = np.arange(len(rows))
    for i, k in enumerate(keys):
        ax.bar(x + (i - 1.5) * 0.2, [r[k] / 1024 for r in rows], 0.2, label=k)
    ax.set_xticks(x, labels)
    ax.set_ylabel("KiB per join")
    ax.set_title("What one join sends (1 remote env runner)")
    ax.legend(fontsize=7)
    save(fig, path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2, 8])
    p.add_argument("--learners", type=int, nargs="+", default=[0, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(RESULTS / "join_cost.json"))
    args = p.parse_args(argv)
    set_env_defaults()
    import torch

    from rllib_roma.ray_setup import init_ray
    torch.set_num_threads(1)
    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    rows = []
    for n in args.sizes:
        for learners in args.learners:
            rows.append(measure(n, learners, args.repeats))
            print(f"[join_cost] {rows[-1]}", flush=True)
    out = {**base_metadata(), "args": vars(args), "rows": rows}
    path = Path(args.out)
    path.write_text(json.dumps(out, indent=1))
    plot(rows, path.with_suffix(".png"))
    print(f"[join_cost] -> {path}")


if __name__ == "__main__":
    main()
