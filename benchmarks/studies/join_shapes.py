"""Issue 51 item 5: joins of shapes the defaults were not tuned on, with RoMA's defaults
(Few-Shot: the old weights stay frozen) and the reproduction's measure and hold rule.

    python -m benchmarks.studies.join_shapes --shapes one_team second_join_in_search \
        leave_in_search --seeds 3 4 5

Every shape starts from the seed's pretrained 2g2r model and plays its steps (joins and
leaves, each at an episode count of the run); the measure starts at its last step, with
its references (R_rand, R_scripted) fixed there, and scores every agent that joined. The
target is the seed's old-agent level × 0.9, as in `reproduce.py`. Each run trains to 1200
episodes after the last step and is judged by `hold_rule.judge_hold`, as every join run.
Rows are merged into ``join_shapes.json`` (resumable: a finished (shape, seed, dtype) is
skipped); ``join_shapes.png`` shows the curves.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks.lib import RESULTS
from benchmarks.lib.evaluation import CONFIRM_SEED, EVAL_SEED, Measure
from benchmarks.lib.hold_rule import AFTER_JOIN
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import TOKEN_ENCODER_DTYPES, dtype_training, pretrained
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import add_worker_args, init_worker, run_worker, set_env_defaults
from benchmarks.studies.join_probes import merge, seed_target, summarize, worker_options

OUT = RESULTS / "join_shapes.json"
#: shape -> the measured roster's size and its steps: (at episode, "join", team, count) or
#: (at episode, "leave", agent). 52 episodes is inside the start search (it decides at 100).
SHAPES = {
    "one_team": ("5g2r", [(0, "join", "green", 3)]),
    "second_join_in_search": ("4g4r", [(0, "join", "green", 1), (0, "join", "red", 1),
                                       (52, "join", "green", 1), (52, "join", "red", 1)]),
    "leave_in_search": ("2g3r", [(0, "join", "green", 1), (0, "join", "red", 1),
                                 (52, "leave", "green_0")]),
}


def play_steps(algo, steps) -> None:
    """Each step once the run has played its episodes."""
    for at, kind, *what in steps:
        while algo.dynamic_agents.episodes < at:
            algo.train()
        if kind == "join":
            algo.add_agents(what[0], what[1])
        else:
            algo.remove_agents([what[0]], mid_episode=False)


def shape_run(shape: str, seed: int, target: float, cap: int, args) -> dict:
    from benchmarks.reproduction.reproduce_runs import hold_args, run_to_target

    size, steps = SHAPES[shape]
    algo = pretrained("RoMA", seed, args.num_envs,
                      {"adaptation_mode": "few_shot", "few_shot_episodes": cap},
                      training=dtype_training("RoMA", args.token_encoder_dtype))
    try:
        old = list(algo.dynamic_agents.members)
        play_steps(algo, steps)
        newcomers = [a for a in algo.dynamic_agents.members if a not in old]
        start = algo.dynamic_agents.episodes
        measure = Measure(algo, size, newcomers)
        measure.fix_references((args.eval_episodes, EVAL_SEED),
                               (args.confirm_episodes, CONFIRM_SEED))
        out = run_to_target(algo, measure, "newcomer_score", target, cap, args,
                            f"{shape} seed {seed}", min_episodes=AFTER_JOIN,
                            **hold_args(args))
        out.update(newcomers=newcomers, measure_start_episode=start,
                   members=list(algo.dynamic_agents.members),
                   events=json.loads(json.dumps(algo.dynamic_agents.events, default=str)))
        return out
    finally:
        algo.stop()


def worker(args) -> None:
    from benchmarks.reproduction.reproduce_runs import old_agent_level

    init_worker()
    code = base_metadata()["rllib_roma_under_test"]
    kind, _, shape = args.worker.partition(":")
    out = old_agent_level(args.worker_seed, args) if kind == "level" else \
        shape_run(shape, args.worker_seed, args.target, args.cap, args)
    out["code"] = code
    Path(args.out).write_text(json.dumps(out, default=str))


def plot(doc: dict, path: Path) -> None:
    plt = pyplot()
    shapes = sorted({r["shape"] for r in doc["runs"].values()})
    fig, axes = plt.subplots(1, max(1, len(shapes)), figsize=(5 * max(1, len(shapes)), 3.6),
                             squeeze=False)
    for ax, shape in zip(axes[0], shapes, strict=False):
        for i, r in enumerate(sorted((r for r in doc["runs"].values() if r["shape"] == shape),
                                     key=lambda r: (r["seed"], r["token_encoder_dtype"]))):
            ax.plot([p["episodes"] for p in r["curve"]],
                    [p["newcomer_score"] for p in r["curve"]], color=f"C{i}",
                    label=f"seed {r['seed']} {r['token_encoder_dtype']}")
            ax.axhline(r["target"], color=f"C{i}", lw=0.8, ls=":")
        ax.set_title(f"{shape} ({SHAPES[shape][0]}): newcomer score (dotted: target)",
                     fontsize=9)
        ax.set_xlabel("episodes since the shape's last step")
        ax.legend(fontsize=7)
    save(fig, path.with_suffix(".png"), dpi=72)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shapes", nargs="+", default=list(SHAPES), choices=list(SHAPES))
    p.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5])
    p.add_argument("--cap", type=int, default=1200)
    p.add_argument("--eval-every", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--confirm-episodes", type=int, default=200)
    p.add_argument("--hold-episodes", type=int, default=200)
    p.add_argument("--hold-after-join", type=int, default=AFTER_JOIN)
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--token-encoder-dtype", default="float32", choices=TOKEN_ENCODER_DTYPES)
    p.add_argument("--out", default=str(OUT))
    add_worker_args(p)
    p.add_argument("--target", type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    set_env_defaults()
    if args.worker:
        return worker(args)
    common = worker_options(args)
    out = Path(args.out)
    for seed in args.seeds:
        target = seed_target(__spec__.name, "shape", out, seed, common)
        for shape in args.shapes:
            key = f"{shape}/{seed}/{args.token_encoder_dtype}"
            if key in merge(out, lambda d: None)["runs"]:
                continue
            run = run_worker(__spec__.name, "shape", f"shape:{shape}", None, seed,
                             [*common, "--target", repr(target)])
            row = {"shape": shape, "size": SHAPES[shape][0], "steps": SHAPES[shape][1],
                   "seed": seed, "token_encoder_dtype": args.token_encoder_dtype,
                   "newcomers": run["newcomers"],
                   "measure_start_episode": run["measure_start_episode"],
                   "members": run["members"], **summarize(run),
                   "curve": [{k: pt.get(k) for k in ("episodes", "newcomer_score",
                                                     "team_score", "old_agents_drift")}
                             for pt in run["curve"]]}
            merge(out, lambda d, _k=key, _r=row: d["runs"].__setitem__(_k, _r))
            print(f"[shape {key}] {json.dumps({k: row[k] for k in row if k != 'curve'})}",
                  flush=True)
    plot(merge(out, lambda d: None), out)


if __name__ == "__main__":
    main()
