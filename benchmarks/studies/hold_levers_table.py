"""The table of issue 51's lever runs (`join_probes` into ``join_hold_levers*.json``):
docs/results.md's generated block ``join-hold-levers`` (`benchmarks.results_doc`
rewrites it, and a test keeps it current), so that the table is the files' and no hand's.

    python -m benchmarks.studies.hold_levers_table   # prints the table

"start" is the newcomer score at the start search's decision, before any gradient step;
"lowest after start − start" is the lowest later point minus it (issue 51's "never 0.1
below the start").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks.lib import RESULTS

FILES = ("join_hold_levers.json", "join_hold_levers_bf16.json")
HEADER = ("| variant | size | dtype | seed | target | start | crossed | min after crossing "
          "| lowest after start − start | at 1200 | reached and held |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")


def start_and_lowest(run: dict) -> tuple[float | None, float | None]:
    """The score at the search's decision and the lowest point after it."""
    decided = (run.get("search") or {}).get("decided_at_episode")
    curve = run.get("curve") or []
    if decided is None or not curve:
        return None, None
    at = [p for p in curve if p["episodes"] >= decided]
    if not at:
        return None, None
    start = at[0]["newcomer_score"]
    return start, min(p["newcomer_score"] for p in at[1:]) if len(at) > 1 else None


def at_episode(run: dict, episodes: int) -> float | None:
    points = [p for p in run.get("curve") or [] if p["episodes"] <= episodes]
    return points[-1]["newcomer_score"] if points else None


def row(run: dict) -> str:
    start, lowest = start_and_lowest(run)

    def num(v, fmt="{:.2f}"):
        return "—" if v is None else fmt.format(v)

    held = str(run["episodes_to_target"]) if run.get("held") else \
        f"no: {run.get('hold_failure')}"
    return " | ".join([
        f"| {run['variant']}", run["size"], run.get("token_encoder_dtype", "float32"),
        str(run["seed"]), num(run["target"], "{:.3f}"),
        f"{num(start)} (at {(run.get('search') or {}).get('decided_at_episode')})",
        num(run.get("crossed_at"), "{}"), num(run.get("min_after_crossing")),
        num(None if lowest is None else lowest - start, "{:+.2f}"),
        num(at_episode(run, 1200)), held]) + " |"


def table(results: Path = RESULTS) -> str:
    runs = []
    for name in FILES:
        path = results / name
        if path.exists():
            runs += json.loads(path.read_text())["runs"].values()
    runs.sort(key=lambda r: (r["size"], r["variant"], r.get("token_encoder_dtype",
                                                             "float32"), r["seed"]))
    return "\n".join([HEADER, *map(row, runs)])


def block() -> str:
    return f"{table()}\n\nCurves: `benchmarks/results/join_hold_levers_curves.png`."


#: join_shapes' shapes, as the table names them (the study's own SHAPES has the steps).
SHAPE_LABELS = {
    "one_team": "one team only: 3 green join 2g2r (5g2r)",
    "second_join_in_search": "a second join (1 green, 1 red) at 52, inside the first's "
                             "search (4g4r)",
    "leave_in_search": "green_0 leaves at 52, inside the search of a 3g3r join (2g3r)",
}


def shapes_block(results: Path = RESULTS) -> str:
    """docs/results.md's ``join-shapes`` block from ``join_shapes.json``: per shape and
    seed, episodes to target under the hold rule (or why not) and the score at 1000."""
    path = results / "join_shapes.json"
    runs = json.loads(path.read_text())["runs"].values() if path.exists() else []
    seeds = sorted({r["seed"] for r in runs})
    lines = ["| shape | " + " | ".join(f"seed {s}" for s in seeds)
             + " | at or above target by 1000 |", "|---|" + "---|" * (len(seeds) + 1)]
    for shape, label in SHAPE_LABELS.items():
        mine = {r["seed"]: r for r in runs if r["shape"] == shape}
        if not mine:
            continue
        cells, ok = [], 0
        for s in seeds:
            r = mine.get(s)
            if r is None:
                cells.append("not run")
                continue
            at = at_episode(r, 1000)
            ok += at is not None and at >= r["target"]
            held = f"{r['episodes_to_target']}, lowest after {r['min_after_crossing']:.2f}" \
                if r["held"] else f"not held: {r['hold_failure']}"
            cells.append(f"{held}; {at:.2f} at 1000 (target {r['target']:.3f})")
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {ok} of {len(mine)} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    print(table())


if __name__ == "__main__":
    main()
