"""Whole updates with the target networks' encoders compiled, against eager (issue 29).

    python -m benchmarks.studies.compile_targets            # sizes 2 8, 2 torch threads

Why: `benchmarks/compile_parts.py` found inductor slower than eager for forward + backward
of every part, and 1.25-1.7x faster for a no-grad forward. The only no-grad passes of an
update are the target networks' (TD targets: the target policy's and the target critic's
token encoders). This measures what compiling exactly those (``nn.Module.compile``, in
place) gives a whole ``learner_group.update`` and the plain-torch reference update, on the
same replay batch, at README defaults; and what the compile costs (the first updates).
Writes ``benchmarks/results/compile_targets.json``.
"""

from __future__ import annotations

import argparse
import json
import time

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.workers import set_env_defaults
from benchmarks.throughput import learner_costs, learner_update, roma_config


def warm_up(algo):
    """Two updates (critic only, then with the actor) outside any dispatch mode: dynamo
    skips a frame first met under `FlopCounterMode` (as in `learner_costs`) for good."""
    for _ in range(algo.config.policy_delay):
        learner_update(algo, algo.replay.sample(algo.config.train_batch_size_per_learner))


def measure(n, repeats):
    from rllib_roma import SHARED_MODULE_ID

    algo = roma_config(n, 4).training(num_steps_sampled_before_learning_starts=1024).build_algo()
    try:
        while len(algo.replay) < 1024:
            algo.train()
        algo.finish_in_flight_sampling()
        eager = learner_costs(algo, repeats)
        shared = algo.learner_group._learner.module[SHARED_MODULE_ID]
        t = time.perf_counter()
        shared.target_policy.encoder.compile()
        shared.target_critic_encoder.compile()
        warm_up(algo)                                    # compiles
        compile_s = time.perf_counter() - t
        compiled = learner_costs(algo, repeats)
        from torch._dynamo.utils import counters

        dynamo = {"unique_graphs": counters["stats"]["unique_graphs"],
                  "graph_breaks": sum(counters["graph_break"].values()),
                  "frames_ok": counters["frames"]["ok"]}
    finally:
        algo.stop()
    keys = ("update_critic_ms", "update_actor_ms", "reference_critic_ms", "reference_actor_ms")
    row = {"eager": {k: eager[k] for k in keys}, "compiled_targets": {k: compiled[k] for k in keys},
           "compile_and_first_updates_s": compile_s, "dynamo": dynamo,
           "speedup": {k: eager[k] / compiled[k] for k in keys}}
    print(f"{n}g{n}r: {json.dumps(row)}", flush=True)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2, 8])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--torch-threads", type=int, default=2)
    p.add_argument("--out", default=str(RESULTS / "compile_targets.json"))
    args = p.parse_args(argv)
    set_env_defaults()
    import ray
    import torch

    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(args.torch_threads)
    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    out = {**base_metadata(), "settings": vars(args), "torch": torch.__version__, "sizes": {}}
    for n in args.sizes:
        out["sizes"][f"{n}g{n}r"] = measure(n, args.repeats)
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    ray.shutdown()


if __name__ == "__main__":
    main()
