"""Does bfloat16 change the direction of a newcomer's few-shot gradient? (issue 51, item 4)

    python -m benchmarks.studies.bf16_gradients --seeds 10 11 --size 3g3r

The hypothesis it tests (docs/results.md, "bfloat16 token encoders"): in a few-shot phase
only float32 parameters train, but their gradients pass through the bf16 token encoders,
and Adam at lr 1 steps each coordinate by about the lr whatever the gradient's size, so
the rounding of a small gradient could set the step's direction.

Per seed: the seed's pretrained 2g2r model under forced ``token_encoder_dtype="bfloat16"``
gets the size's newcomers (Few-Shot), and its start search runs to its decision. A
float32 twin of the same model and roster then loads every module's weights from it
(`RoMA.load_module_weights`), so the two learners hold bitwise the same parameters. On
``--batches`` joint batches drawn from the rows with a newcomer, each learner computes one
update's gradients (captured, not applied). Recorded per newcomer parameter: the median
cosine of float32's and bf16's gradient on the same batch, the median cosine of float32's
gradients on consecutive batches (how much the batch alone turns it: the noise floor),
the share of coordinates whose sign agrees, and the norms.

Writes ``benchmarks/results/bf16_gradients.json`` and ``bf16_gradients.png``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.evaluation import team_sizes
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import FH_2G2R, model_file, pretrained
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import init_worker, set_env_defaults
from benchmarks.reproduction.reproduce_runs import newcomers_of

OUT = RESULTS / "bf16_gradients.json"
FEW_SHOT = {"adaptation_mode": "few_shot", "few_shot_episodes": 100_000}


def _join(seed: int, size: str, dtype: str, search: bool = True):
    """The join; without the search its newcomers learn at once (the twin that loads the
    searched one's weights)."""
    dynamic = FEW_SHOT if search else {**FEW_SHOT, "init_search_total_episodes": 0}
    algo = pretrained("RoMA", seed, 4, dynamic, training={"token_encoder_dtype": dtype})
    g, r = team_sizes(size)
    algo.add_agents("green", g - FH_2G2R["num_green"])
    algo.add_agents("red", r - FH_2G2R["num_red"])
    return algo


def _gradients(algo, batches, newcomers) -> list[dict]:
    """One update's gradients of every newcomer parameter per batch, not applied."""
    from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

    from rllib_roma import SHARED_MODULE_ID

    learner = algo.learner_group.foreach_learner(lambda lrn: lrn).result_or_errors[0].get()
    names = {learner.get_param_ref(p): f"{a}/{n}" for a in newcomers
             for n, p in learner.module[a].named_parameters()}
    shared = learner.module[SHARED_MODULE_ID].unwrapped()
    out, captured = [], {}

    def capture(grads):                  # in place of `Learner.apply_gradients`: no step
        for ref, grad in grads.items():
            name = names.get(ref)
            if name is not None:
                captured[name] = grad.detach().double().clone()

    learner.apply_gradients = capture
    for batch in batches:
        captured.clear()
        shared.critic_update_count.fill_(1)         # every batch an actor step as well
        algo.learner_group.update(batch=MultiAgentBatch(
            {SHARED_MODULE_ID: SampleBatch(batch)}, env_steps=len(batch["actions"])))
        if not captured:
            raise RuntimeError(f"no newcomer gradient captured ({newcomers}, "
                               f"{len(names)} parameters)")
        out.append({n: g.clone() for n, g in captured.items()})
    del learner.apply_gradients
    return out


def _cos(a, b) -> float:
    return float((a.ravel() @ b.ravel()) / (a.norm() * b.norm() + 1e-300))


def compare(seed: int, size: str, num_batches: int) -> dict:
    bf16 = _join(seed, size, "bfloat16")
    try:
        while bf16.dynamic_agents.search is not None:
            bf16.train()
        newcomers = newcomers_of(bf16)
        weights = bf16.learner_group.get_state(
            components="learner/rl_module")["learner"]["rl_module"]
        rows = bf16.dynamic_agents.replay_rows(bf16.replay)
        batches = [bf16.replay.sample(bf16.config.train_batch_size_per_learner, rows)
                   for _ in range(num_batches)]
        g16 = _gradients(bf16, batches, newcomers)
        chosen = [e for e in bf16.dynamic_agents.events if e["event"] == "init_search"]
    finally:
        bf16.stop()
    f32 = _join(seed, size, "float32", search=False)
    try:
        f32.load_module_weights(weights)
        g32 = _gradients(f32, batches, newcomers)
    finally:
        f32.stop()
    per_parameter = {}
    for name in g32[0]:
        same = [_cos(g32[i][name], g16[i][name]) for i in range(num_batches)]
        nxt = [_cos(g32[i][name], g32[i + 1][name]) for i in range(num_batches - 1)]
        sign = [float((g32[i][name].sign() == g16[i][name].sign()).double().mean())
                for i in range(num_batches)]
        per_parameter[name] = {
            "cos_float32_bf16_same_batch": float(np.median(same)),
            "cos_float32_next_batch": float(np.median(nxt)),
            "sign_agreement": float(np.median(sign)),
            "norm_float32": float(np.median([g32[i][name].norm() for i in range(num_batches)])),
            "norm_difference": float(np.median([(g32[i][name] - g16[i][name]).norm()
                                                for i in range(num_batches)]))}
    return {"seed": seed, "size": size, "batches": num_batches,
            "pretrained_model": model_file("RoMA", seed),
            "search": [{k: e.get(k) for k in ("chosen",)} for e in chosen],
            "per_parameter": per_parameter}


def plot(doc, path) -> None:
    plt = pyplot()
    runs = doc["runs"]
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        names = sorted(run["per_parameter"])
        x = np.arange(len(names))
        same = [run["per_parameter"][n]["cos_float32_bf16_same_batch"] for n in names]
        nxt = [run["per_parameter"][n]["cos_float32_next_batch"] for n in names]
        ax.bar(x - 0.2, same, 0.4, label="float32 vs bf16, same batch")
        ax.bar(x + 0.2, nxt, 0.4, label="float32, next batch (noise floor)")
        ax.set_xticks(x, names, rotation=90, fontsize=6)
        ax.set_ylim(-1, 1.05)
        ax.set_title(f"{run['size']} seed {run['seed']}: gradient cosine")
        ax.legend(fontsize=7)
    save(fig, path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[10, 11])
    p.add_argument("--size", default="3g3r")
    p.add_argument("--batches", type=int, default=6)
    p.add_argument("--out", default=str(OUT))
    args = p.parse_args(argv)
    set_env_defaults()
    init_worker()
    runs = []
    for seed in args.seeds:
        runs.append(compare(seed, args.size, args.batches))
        print(json.dumps({k: runs[-1][k] for k in ("seed", "size", "search")}), flush=True)
        for name, v in runs[-1]["per_parameter"].items():
            print(f"  {name:32s} cos same batch {v['cos_float32_bf16_same_batch']:.4f}  "
                  f"next batch {v['cos_float32_next_batch']:.4f}  sign "
                  f"{v['sign_agreement']:.3f}", flush=True)
    doc = {**base_metadata(), "why": __doc__.splitlines()[0], "runs": runs}
    out = RESULTS / args.out if "/" not in args.out else args.out
    with open(out, "w") as f:
        json.dump(doc, f, indent=1)
    plot(doc, str(out).removesuffix(".json") + ".png")


if __name__ == "__main__":
    main()
