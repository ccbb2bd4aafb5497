"""Does a join keep what its start search found? The few-shot test's 3g1r join, per lever.

    python -m benchmarks.studies.join_fixture_probe --seeds 0 1 2 --dtype bfloat16 \
        --levers '{}' '{"few_shot_trust_radius": 0.25}' --points 3 10 30

The join of `tests/test_few_shot.py` (a red newcomer into a 3g1r team whose old agents
are behaviour-cloned from the scripted policy, `tests/roma_helpers.clone_scripted_policy`,
always in float32: cloned under bf16 the red policy comes out weaker, which is the
fixture, not the join). Per seed and lever (``dynamic_agents`` settings on top of the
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
LEARN_ENV = {"num_green": 3, "num_red": 1, "capacity": {"green": 3, "red": 2}}


def _config(dtype: str, seed: int, lever: dict):
    from roma_helpers import CLONABLE

    from rllib_roma import RoMAConfig

    return (RoMAConfig().environment("finding_home", env_config=LEARN_ENV)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
            .training(exploration_initial_epsilon=0.05, train_batch_size_per_learner=256,
                      num_steps_sampled_before_learning_starts=500,
                      token_encoder_dtype=dtype, **CLONABLE)
            .dynamic_agents(adaptation_mode="few_shot", few_shot_episodes=10_000,
                            init_search_total_episodes=60, **lever)
            .debugging(seed=seed))


def probe(seed: int, dtype: str, lever: dict, points) -> dict:
    from roma_helpers import clone_scripted_policy, local_learner

    import rllib_roma.evaluation as evaluation

    teacher = _config("float32", seed, lever).build_algo()
    try:
        clone_scripted_policy(teacher, LEARN_ENV)
        weights = teacher.learner_group.get_state(
            components="learner/rl_module")["learner"]["rl_module"]
    finally:
        teacher.stop()
    algo = _config(dtype, seed, lever).build_algo()
    try:
        algo.load_module_weights(weights)
        module = local_learner(algo).module
        (new,) = algo.add_agents("red")
        env_config = {**LEARN_ENV, "members": algo.dynamic_agents.members}

        def score():
            return evaluation.newcomer_score(module, "finding_home", env_config, [new],
                                             episodes=20)["score"]

        out = {"seed": seed, "dtype": dtype, "lever": lever, "at_join": score()}
        while algo.dynamic_agents.search is not None:
            algo.train()
        out["chosen"] = [e["chosen"] for e in algo.dynamic_agents.events
                         if e["event"] == "init_search"]
        out["start"], out["after"], done = score(), {}, 0
        for point in points:
            while done < point:
                algo.train()
                done += 1
            out["after"][str(point)] = score()
        return out
    finally:
        algo.stop()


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
