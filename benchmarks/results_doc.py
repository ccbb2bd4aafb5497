"""Regenerates the tables of docs/results.md, docs/reproduction.md's results and the
README's summary of the paper's results, from the JSON in benchmarks/results/.

    python -m benchmarks.results_doc            # rewrite every generated block
    python -m benchmarks.results_doc --check    # exit 1 if one is stale (a test runs this)

Why: a table copied from a JSON by hand drifts from it; one written from it cannot. Only
the lines between ``<!-- generated: NAME -->`` and ``<!-- /generated: NAME -->`` are
rewritten; the prose around them is hand-written and names the files. Tables whose
numbers need judgement (the 2-thread throughput, the few-shot starts) stay hand-written.
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import numpy as np

from benchmarks.lib import REPO, RESULTS
from benchmarks.lib.markdown import has_block, num, replace_block, table
from benchmarks.reproduction.current import SOURCES, current
from benchmarks.reproduction.paper_summary import paper_summary
from benchmarks.reproduction.reproduce import DOCS_BLOCK
from benchmarks.reproduction.reproduce_report import markdown
from benchmarks.studies.hold_levers_table import block as hold_levers_block
from benchmarks.studies.hold_levers_table import shapes_block

RESULTS_MD = REPO / "docs" / "results.md"
REPRODUCTION_MD = REPO / "docs" / "reproduction.md"
README = REPO / "README.md"


def load(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


def median(values) -> float:
    return float(np.median(values))


def per_seed(values: list, digits: int, bold_median: bool = True) -> str:
    """"1000 / 1000 / 1252 (**1000**)": every seed, then the median."""
    med = num(median(values), digits)
    return " / ".join(num(v, digits) for v in values) + (f" (**{med}**)" if bold_median
                                                         else f" ({med})")


# ---------------------------------------------------------------------------- tables
def fixed_team() -> str:
    runs = load("learn_fixed_team.json")["finding_home"]
    seeds = sorted(runs, key=int)
    reached = [runs[s]["reached_0.8"] for s in seeds]
    final = [runs[s]["curve"][-1] for s in seeds]
    eps = {p["episodes"] for p in final}
    rows = [["episodes to normalized score 0.8", *[num(r["episodes"], 0) for r in reached],
             f"**{num(median([r['episodes'] for r in reached]), 0)}**"],
            ["training seconds to 0.8 (4 runs sharing 2 cores)",
             *[num(r["train_seconds"], 0) for r in reached],
             num(median([r["train_seconds"] for r in reached]), 0)],
            [f"normalized score after {'/'.join(map(str, sorted(eps)))} episodes",
             *[num(p["normalized_score"]) for p in final],
             f"**{num(median([p['normalized_score'] for p in final]))}**"]]
    return table(["Finding Home 2g2r, fixed team, paper settings",
                  *[f"seed {s}" for s in seeds], "median"], rows)


#: sweep setting -> a note beside its value in the header
SWEEP_NOTES = {("MAAC", 1e-3): " (MAAC's)"}


def sweep(algo: str, key: str, title: str) -> str:
    doc = load("sweep/summary.json")
    points = sorted((p for p in doc["points"] if p["algorithm"] == algo), key=lambda p: p[key])
    chosen = doc["chosen"][algo]

    def cell(p, text):
        return f"**{text}**" if p["point"] == chosen else text

    def setting(p):
        return re.search(r"_(?:lr|tau)([0-9.e-]+)$", p["point"]).group(1) + \
            SWEEP_NOTES.get((algo, p[key]), "")

    eps = {p["episodes"] for p in points}
    return table([title, *[cell(p, setting(p)) for p in points]],
                 [["episodes to 0.8", *[cell(p, str(p["episodes_to_0.8"])) for p in points]],
                  [f"normalized score at {'/'.join(map(str, sorted(eps)))} episodes",
                   *[cell(p, num(p["final_normalized_score"])) for p in points]]])


def baselines() -> str:
    doc = load("learn_fixed_team_baselines.json")
    rows = []
    for algo, res in doc["algorithms"].items():
        runs = [res["finding_home"][s] for s in sorted(res["finding_home"], key=int)]
        rows.append([algo, per_seed([r["reached_0.8"]["episodes"] for r in runs], 0),
                     per_seed([r["reached_0.8"]["train_seconds"] for r in runs], 0),
                     per_seed([r["curve"][-1]["normalized_score"] for r in runs], 2),
                     num(res["train_env_steps_per_s_parallel_median"], 0)])
    eps = {r["curve"][-1]["episodes"] for res in doc["algorithms"].values()
           for r in res["finding_home"].values()}
    seeds = " / ".join(sorted(next(iter(doc["algorithms"].values()))["finding_home"], key=int))
    return table([f"Finding Home 2g2r, seeds {seeds}", "episodes to 0.8", "training s to 0.8",
                  f"normalized score at {'/'.join(map(str, sorted(eps)))} episodes",
                  "env steps/s (per process)"], rows)


def new_envs() -> str:
    doc = load("learn_new_envs.json")
    runs, anchors = doc["runs"], doc["anchors"]

    def cell(group, value):
        keys = sorted((k for k in runs if k.rsplit("/", 1)[0] == group),
                      key=lambda k: int(k.rsplit("seed", 1)[1]))
        if not keys:
            return "—"
        vals = [value(runs[k]["curve"][-1]) for k in keys]
        return f"{num(median(vals))} ({' / '.join(num(v) for v in vals)})"

    def score(exp):
        a = anchors[exp]
        return lambda p: (p["return"] - a["random"]) / (a["scripted"] - a["random"])

    touches = anchors["box_predator_prey_touches"]
    rows = [[f"mpe2 simple_spread N={n}, normalized score"
             + (" (random 0, scripted 1)" if n == 3 else ""),
             *[cell(f"spread_N{n}/{a}", score(f"spread_N{n}")) for a in
               ("RoMA", "MATD3Attention")]] for n in (3, 6)]
    rows.append(["Finding Home 2g2r, Box actions, normalized score",
                 cell("box_finding_home/RoMA", score("box_finding_home")),
                 cell("box_finding_home/MATD3Attention", None)])
    rows.append(["Predator-Prey 3v1, Box actions: touches/episode vs scripted prey (random "
                 f"predators {num(touches['random_predators_vs_scripted_prey'])}, scripted "
                 f"{touches['scripted_predators_vs_scripted_prey']:g})",
                 cell("box_predator_prey/RoMA", lambda p: p["touches_vs_scripted_prey"]),
                 cell("box_predator_prey/MATD3Attention", None)])
    episodes = {p["curve"][-1]["episodes"] for p in runs.values()}
    seeds = {p["run"]["seed"] for p in runs.values()}
    return table([f"{'/'.join(map(str, sorted(episodes)))} episodes, {len(seeds)} seeds, "
                  f"greedy, {doc['invocations'][-1]['eval_episodes']} fixed-seed episodes",
                  "RoMA", "MATD3Attention"], rows)


def throughput() -> str:
    now = load("throughput.json")["sizes"]
    base = load("throughput_before_issue9.json")["sizes"]

    def rate(x):
        return num(x, 1 if x < 20 else 0)

    def arrow(size, key, fmt, bold=False):
        new = fmt(now[size][key])
        old = fmt(base[size][key]) if size in base else "—"
        return f"{old} → " + (f"**{new}**" if bold else new)

    rows = [[size,
             arrow(size, "full_training", rate, True)
             + f" ({rate(now[size]['full_training_in_driver'])})",
             arrow(size, "update_critic_ms", lambda x: num(x, 0)) + " / "
             + arrow(size, "update_actor_ms", lambda x: num(x, 0), True),
             num(now[size]["reference_actor_ms"], 0),
             arrow(size, "update_gflop", lambda x: num(x, 1)),
             f"{num(now[size]['roma_sampling'], 0)} / {num(now[size]['ppo_sampling'], 0)}"]
            for size in sorted(now, key=lambda s: now[s]["agents"])]
    return table(["Finding Home", "full training, env steps/s, v0.4 → now",
                  "one update, batch 1024, ms: critic / + actor, v0.4 → now",
                  "plain-torch floor, + actor, ms", "GFLOP per update (+ actor), v0.4 → now",
                  "sampling, RoMA / RLlib PPO, env steps/s"], rows)


def few_shot() -> str:
    doc = load("few_shot.json")
    budget = doc["settings"]["episodes"]
    rows = []
    for size, by_variant in doc["table"].items():
        seeds = by_variant["search"]["per_seed"]
        order = sorted(seeds, key=int)

        def col(key, seeds=seeds, order=order):
            return " / ".join(num(seeds[s][key]) for s in order)

        rows.append([size, col("newcomer_score_at_0"), col("newcomer_score_at_250"),
                     col("newcomer_score_at_500"), f"**{col(f'newcomer_score_at_{budget}')}**",
                     col("target"), col("old_agents_at_new_size")])
    seeds = " / ".join(sorted(next(iter(doc["table"].values()))["search"]["per_seed"], key=int))
    return table([f'default start (`"search"`), seeds {seeds}', "at the join", "250 ep.",
                  "500 ep.", f"{budget} ep.", "target", "old agents at the new size, end"], rows)


def _reproduction() -> dict:
    return current({name: load(name) for name in SOURCES})


#: file -> {block name: renderer}
BLOCKS = {
    RESULTS_MD: {
        "fixed-team": fixed_team,
        "sweep-matd3attention": lambda: sweep("MATD3Attention", "lr",
                                              "MATD3Attention, lr (actor = critic)"),
        "sweep-maac": lambda: sweep("MAAC", "tau", "MAAC, τ"),
        "baselines-fixed-team": baselines,
        "new-envs": new_envs,
        "throughput": throughput,
        "few-shot": few_shot,
        "join-hold-levers": hold_levers_block,
        "join-shapes": shapes_block,
    },
    REPRODUCTION_MD: {DOCS_BLOCK: lambda: markdown(_reproduction())},
    README: {"paper-summary": lambda: paper_summary(_reproduction())},
}


# ---------------------------------------------------------------------------- main
def render() -> tuple[dict, list[str]]:
    """{file: its text with every block regenerated}, and the blocks whose markers are
    missing (skipped)."""
    out, missing = {}, []
    for path, blocks in BLOCKS.items():
        text = path.read_text()
        for name, fn in blocks.items():
            if has_block(text, name):
                text = replace_block(text, name, fn())
            else:
                missing.append(f"{path.relative_to(REPO)}: {name}")
        out[path] = text
    return out, missing


def stale() -> list[str]:
    """The files whose generated blocks differ from what the JSON gives."""
    return [str(p.relative_to(REPO)) for p, text in render()[0].items()
            if p.read_text() != text]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if a generated block is stale")
    args = p.parse_args(argv)
    texts, missing = render()
    for m in missing:
        print(f"no markers for {m} (skipped)", file=sys.stderr)
    changed = [p for p, text in texts.items() if p.read_text() != text]
    if args.check:
        for p in changed:
            print(f"stale: {p.relative_to(REPO)} (run python -m benchmarks.results_doc)")
        return 1 if changed else 0
    for p in changed:
        p.write_text(texts[p])
        print(f"rewrote {p.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
