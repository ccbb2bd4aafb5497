"""Tables, verdicts and PNGs of `reproduce.py`'s runs (pure functions of its JSON).

A verdict is given only when an experiment has every run for every seed; until then its
``status`` says how many runs are in and its ``verdict`` is None.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmarks.lib.evaluation import median_range
from benchmarks.lib.evaluation import old_agents_drift as drift_since_join
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.probes import old_selectors_by_type, plot_selector_scatter, team_blocks

PAPER = {
    "fig4a": "Few-Shot and Few-Shot + Fine-Tune reach high rewards at around 1k episodes; "
             "MAAC needs around 70k episodes and MATD3 + Attention longer: RoMA is at "
             "least 70x faster (paper VI.C.1, Fig. 4a; 150k pretraining episodes).",
    "fig4b": "After one red agent drops, RoMA needs no adaptation and scores high from the "
             "start; training from scratch takes about 70k episodes to reach the same "
             "reward (Fig. 4b).",
    "fig5": "From 2g2r to 5g5r ... 8g8r, the gap between RoMA and MATD3 + Attention grows "
            "with the number of new agents; RoMA still trains them in a few shots (Fig. 5).",
    "fig6": "With only the independent parts training, No Embedding does not improve and "
            "No Ensemble Heads takes significantly longer than the full model (Fig. 6).",
    "table1": "Predators trained by RoMA after +1/+2/+3 predators join touch the prey "
              "trained from scratch often at 10k episodes (10.11 / 8.89 / 2.35), while "
              "predators trained from scratch barely touch RoMA's prey (0.05 / 0.05 / 0.31); "
              "the gap closes by 100k (Table I, 10 runs).",
    "fig7": "After few-shot training, agents of the same type have similar selectors in "
            "both networks: the selectors recover the agent's type (Fig. 7).",
}
LABELS = {"few_shot": "Few-Shot", "few_shot_fine_tune": "Few-Shot + Fine-Tune",
          "matd3_attention": "MATD3 + Attention (transfer)", "maac": "MAAC (transfer)",
          "matd3_attention_tuned": "MATD3 + Attention (tuned transfer)",
          "maac_tuned": "MAAC (tuned transfer)",
          "scratch": "from scratch", "roma": "RoMA (agent left)",
          "no_embedding": "No Embedding", "no_ensemble_heads": "No Ensemble Heads"}
COLOURS = {"few_shot": "C0", "few_shot_fine_tune": "C9", "matd3_attention": "C1",
           "maac": "C2", "matd3_attention_tuned": "C6", "maac_tuned": "C8", "scratch": "C3",
           "roma": "C0", "no_embedding": "C4", "no_ensemble_heads": "C5"}


# ---------------------------------------------------------------------------- numbers
def _episodes(run) -> tuple[float, bool]:
    """(episodes to target, is a lower bound): a capped run counts with its cap."""
    if run["episodes_to_target"] is None:
        return float(run["cap"]), True
    return float(run["episodes_to_target"]), False


def median_can_move(values, lower, upper) -> tuple[bool, bool]:
    """(can rise, can fall): whether the median of ``values`` moves when the lower bounds
    among them (``lower``: flags) go up without limit, or the upper bounds (``upper``; all
    values are >= 0) go down to 0. Exact for odd and even counts alike."""
    v = np.asarray(values, float)
    med = np.median(v)
    rise = np.median(np.where(lower, np.inf, v)) > med
    fall = np.median(np.where(upper, 0.0, v)) < med
    return bool(rise), bool(fall)


#: Methods whose old agents keep their weights frozen for the whole run (a few-shot phase).
FROZEN_OLD_AGENTS = ("few_shot", "no_embedding", "no_ensemble_heads")
#: A relative fall of the old agents' return with random newcomers that the notes report.
DRIFT_REPORTED = 0.05


def old_agents_drift(run) -> float | None:
    """The largest relative fall, below its value at the join, of the team return with the
    newcomers acting at random (the old agents on their greedy policy) over the run's
    curve; None without such a reference. With the old agents' weights bitwise frozen the
    reference can move only through their inputs: each newcomer's ID embedding sits on its
    token in every old agent's observation. So a fall says the newcomers' training changed
    how the frozen old agents act.

    A run that fixed its references before the join records its drift at every point
    (``old_agents_drift``, against the old agents as they were before it): that is what
    counts. A baseline's transfer re-initialises every agent's encoders at the join, so its
    first point already shows the fall; measured from that point it would look like none.
    Only runs from before fixed references (no such field) are measured from their first
    point. A run from scratch has no old agents, so no references (None) and no drift."""
    curve = run.get("curve", [])
    if "references" in run and run["references"] is None:
        return None
    if any("old_agents_drift" in p for p in curve):
        recorded = [p["old_agents_drift"] for p in curve + [run.get("final", {})]
                    if p.get("old_agents_drift") is not None]
        return max(0.0, max(recorded)) if recorded else None
    ref = [p["newcomer_returns"]["random"] for p in curve if "newcomer_returns" in p]
    if len(ref) < 2 or ref[0] == 0:
        return None
    return max(0.0, max(drift_since_join(ref[0], r) for r in ref))


def drift_note(methods: dict) -> str | None:
    """One line naming the frozen-old-agent runs whose reference fell by more than
    `DRIFT_REPORTED` (``methods``: `method_summary` per method), or None."""
    hits = [f"{LABELS.get(m, m)} seed {s} (−{d:.0%})" for m in FROZEN_OLD_AGENTS
            for s, d in sorted(methods.get(m, {}).get("old_agents_drift", {}).items())
            if d is not None and d > DRIFT_REPORTED]
    if not hits:
        return None
    return ("The old agents' return with random newcomers fell by more than "
            f"{DRIFT_REPORTED:.0%} below its value at the join in: " + ", ".join(hits)
            + ". Their weights are frozen there, so the newcomers' ID embeddings on their "
            "tokens changed how the old agents act.")


def hold_summary(runs: dict) -> dict:
    """What issue 51's hold rule adds to a method's row, from the runs it judged (those
    with ``hold_rule``; older runs add nothing, so older files' tables stay as they were):
    per seed the lowest point after the crossing (``min_after_crossing``, and × the
    target), why a crossing did not hold, and, for runs with a start search, episodes to
    target split into search + learning."""
    judged = {s: r for s, r in runs.items() if r.get("hold_rule")}
    if not judged:
        return {}

    def of_target(r):
        low, target = r.get("min_after_crossing"), r.get("target")
        return None if low is None or not target else low / target

    out = {"hold_rule": sorted({r["hold_rule"] for r in judged.values()}),
           "min_after_crossing": {s: r.get("min_after_crossing") for s, r in judged.items()},
           "min_after_crossing_of_target": {s: of_target(r) for s, r in judged.items()},
           "hold_failure": {s: r.get("hold_failure") for s, r in judged.items()
                            if r.get("crossed_at") is not None and not r.get("held")}}
    if any(r.get("search_episodes") is not None for r in judged.values()):
        out["search_episodes"] = {s: r.get("search_episodes") for s, r in judged.items()}
        out["learning_episodes"] = {s: r.get("learning_episodes") for s, r in judged.items()}
    return out


def method_summary(runs: dict) -> dict:
    eps = {s: _episodes(r) for s, r in runs.items()}
    secs = [r["train_seconds_to_target"] if r["train_seconds_to_target"] is not None
            else r["train_seconds"] for r in runs.values()]
    key = next(iter(runs.values()))["key"]
    return {**hold_summary(runs),
        "episodes_to_target": {s: e for s, (e, _) in eps.items()},
        "capped": {s: lb for s, (_, lb) in eps.items()},
        "episodes_to_target_median": median_range([e for e, _ in eps.values()]),
        # A capped value that could lift the median makes it a lower bound.
        "median_is_lower_bound": median_can_move([e for e, _ in eps.values()],
                                                 [lb for _, lb in eps.values()],
                                                 [False] * len(eps))[0],
        "train_seconds_to_target": median_range(secs),
        "final_" + key: median_range([r["final"][key] for r in runs.values()]),
        "final_team_score": median_range([r["final"]["team_score"] for r in runs.values()]),
        "same_as": sorted({r["same_as"] for r in runs.values() if r.get("same_as")}),
        "old_agents_drift": {s: old_agents_drift(r) for s, r in runs.items()},
        # Confirmed crossings whose final measure fell below the target: counted as capped.
        "crossed_not_held": {s: r["crossed_at"] for s, r in runs.items()
                             if r.get("crossed_at") is not None and not r.get("held", True)},
    }


def not_held_note(methods: dict) -> str | None:
    """One line naming the runs that crossed the target and did not hold it, or None:
    under issue 51's rule with the reason (`hold_rule.judge_hold`'s ``hold_failure``),
    under issue 30's as before (the final measure fell below the target)."""
    hits, judged = [], []
    for m, row in methods.items():
        why = row.get("hold_failure", {})
        for s, e in sorted(row.get("crossed_not_held", {}).items()):
            if s in why:
                judged.append(f"{LABELS.get(m, m)} seed {s} (crossed at {e}; {why[s]})")
            else:
                hits.append(f"{LABELS.get(m, m)} seed {s} (crossed at {e})")
    lines = []
    if hits:
        lines.append("Crossed the target (confirmed) and fell below it by the run's final "
                     "measure, so counted as not reached (capped): " + ", ".join(hits) + ".")
    if judged:
        lines.append("Crossed the target (confirmed) and did not hold it over the window "
                     "(issue 51: every point from the crossing to 1200 episodes after the "
                     "join, or 200 after the crossing, ≥ 0.9 × the target, the last ≥ the "
                     "target), so counted as not reached (capped): " + ", ".join(judged)
                     + ".")
    return " ".join(lines) or None


def stopped_note(entry: dict, size: str) -> str | None:
    """One line naming the runs the session's end stopped (the driver's ``stopped``
    record): still to run, their episodes so far a lower bound set by the stop."""
    rows = entry.get("stopped", {}).get(size, {})
    hits = [f"{LABELS.get(m, m)} seed {s} at episode {r['episodes']} of its cap {r['cap']}"
            + (f" (best newcomer score {max(p['newcomer_score'] for p in r['curve']):.2f})"
               if r["curve"] else "")
            for m, by_seed in rows.items() for s, r in sorted(by_seed.items())]
    if not hits:
        return None
    return ("Stopped by the end of a session before its target or cap, still to run: "
            + "; ".join(hits) + ". Each figure is a lower bound set by the session, not by "
            "the rule.")


def ratios(runs_by_method: dict, base: str, eval_every: int) -> dict:
    """method / base episodes to target, per seed. A lower bound where the method was
    capped or the base reached its target at the join (then the evaluation interval
    stands in for its episodes); an upper bound where the base was capped and the method
    reached its target (the base would have needed more than its cap); none where both
    were capped."""
    out = {}
    for m, runs in runs_by_method.items():
        if m == base:
            continue
        per_seed = {}
        for s, r in runs.items():
            if s not in runs_by_method.get(base, {}):
                continue
            e_m, lb_m = _episodes(r)
            e_b, lb_b = _episodes(runs_by_method[base][s])
            if lb_b and lb_m:
                per_seed[s] = {"ratio": None, "why": f"neither {m} nor {base} reached the "
                                                     "target"}
            elif lb_b:
                per_seed[s] = {"ratio": e_m / max(e_b, eval_every), "lower_bound": False,
                               "upper_bound": True,
                               "why": f"{base} did not reach the target in {e_b:.0f} "
                                      f"episodes, {m} did in {e_m:.0f}"}
            else:
                per_seed[s] = {"ratio": e_m / max(e_b, eval_every),
                               "lower_bound": lb_m or e_b == 0}
        known = [v for v in per_seed.values() if v["ratio"] is not None]
        med = float(np.median([v["ratio"] for v in known])) if known else None
        lower, upper = median_can_move(
            [v["ratio"] for v in known], [v["lower_bound"] for v in known],
            [v.get("upper_bound", False) for v in known]) if known else (False, False)
        out[f"{m}/{base}"] = {"per_seed": per_seed,
                              "median": None if lower and upper else med,
                              "median_is_lower_bound": lower and not upper,
                              "median_is_upper_bound": upper and not lower,
                              "any_lower_bound": any(v.get("lower_bound")
                                                     for v in per_seed.values())}
    return out


def completeness(entry: dict, spec: dict) -> tuple[int, int]:
    want = have = 0
    extra = ["cross:table1"] if spec["kind"] == "pp" else []
    for size in spec["sizes"]:
        for m in spec["roma"] + spec["others"] + extra:
            for s in entry["seeds"]:
                want += 1
                have += str(s) in entry["runs"].get(size, {}).get(m, {})
    return have, want


# ---------------------------------------------------------------------------- verdicts
def _fmt_ratio(r) -> str:
    """"≤": the median is an upper bound (capped base runs); "≥": a lower bound."""
    if r["median"] is None:
        return "n/a"
    if r["median_is_upper_bound"]:
        return f"≤ {r['median']:.1f}x"
    return ("≥ " if r["any_lower_bound"] else "") + f"{r['median']:.1f}x"


def verdict_fig4a(table: dict, size: str) -> tuple[str, str]:
    t = table[size]
    fs = t["methods"]["few_shot"]
    fs_reached = sum(not c for c in fs["capped"].values())
    n = len(fs["capped"])
    rs = {m: t["ratios"].get(f"{m}/few_shot") for m in ("matd3_attention", "maac")}
    txt = ", ".join(f"{m} / Few-Shot {_fmt_ratio(r)}" for m, r in rs.items() if r)
    # As in Fig. 5: an upper-bound median (Few-Shot capped where a baseline reached) does
    # not show Few-Shot faster.
    if fs_reached < n / 2 or any(r is None or r["median"] is None or r["median"] <= 1
                                 or r["median_is_upper_bound"] for r in rs.values()):
        return "not_reproduced", (f"Few-Shot reached the newcomer target on {fs_reached}/{n}"
                                  f" seeds; {txt} (median episodes to target).")
    if fs_reached == n and all(r["median"] >= 70 and not r["any_lower_bound"]
                               and not r["median_is_upper_bound"] for r in rs.values()):
        return "reproduced", f"Few-Shot reached the target on every seed; {txt}."
    return "partially", (f"Few-Shot reached the target on {fs_reached}/{n} seeds and is "
                         f"faster than both baselines, but not shown ≥ 70x: {txt}.")


#: Issue 30's targets for Few-Shot at every join size (not the paper's: ours, absolute).
JOIN_TARGETS = {"reached_on_every_seed": True, "median_episodes_at_most": 150,
                "moonshot_median_episodes_at_most": 100, "old_agents_drift_at_most": 0.10,
                "ratio_to_each_tuned_baseline_at_least": 5.0}


def join_targets(t: dict) -> dict:
    """Issue 30's targets for one size's table (``t``: `method_summary` per method and the
    ratios to Few-Shot): Few-Shot reached and held on every seed, a median of at most 150
    episodes, old-agent drift at most 0.10 on every seed, and at least 5x fewer episodes
    than each tuned baseline (the median of per-seed ratios; an upper bound, where Few-Shot
    was capped, or an unknown median fails). Each check says whether it is met and why."""
    fs = t["methods"]["few_shot"]
    n = len(fs["capped"])
    reached = sum(not c for c in fs["capped"].values())
    median = fs["episodes_to_target_median"]["median"]
    drifts = fs["old_agents_drift"]
    out = {
        "reached_on_every_seed": {"met": reached == n, "value": f"{reached}/{n}"},
        "median_episodes": {
            "met": reached == n and median <= JOIN_TARGETS["median_episodes_at_most"],
            "moonshot_met": reached == n
            and median <= JOIN_TARGETS["moonshot_median_episodes_at_most"],
            "value": median, "lower_bound": fs["median_is_lower_bound"]},
        "old_agents_drift": {
            "met": bool(drifts) and all(
                d is not None and d <= JOIN_TARGETS["old_agents_drift_at_most"]
                for d in drifts.values()),
            "value": max((d for d in drifts.values() if d is not None), default=None)},
    }
    for base in ("matd3_attention_tuned", "maac_tuned"):
        if base not in t["methods"]:            # a baseline not run is not a target met
            out[f"ratio_to_{base}"] = {"met": False, "value": None, "text": "not run"}
            continue
        r = t["ratios"].get(f"{base}/few_shot")
        out[f"ratio_to_{base}"] = {
            "met": r is not None and r["median"] is not None
            and not r["median_is_upper_bound"]
            and r["median"] >= JOIN_TARGETS["ratio_to_each_tuned_baseline_at_least"],
            "value": None if r is None else r["median"],
            "text": _fmt_ratio(r) if r else "n/a"}
    out["all_met"] = all(v["met"] for v in out.values())
    return out


def verdict_fig4b(table: dict, runs: dict) -> tuple[str, str]:
    t = table["2g1r"]["methods"]
    roma, scratch = t["roma"], t["scratch"]
    at_start = all(e == 0 for e in roma["episodes_to_target"].values())
    faster = not any(roma["capped"].values()) and all(
        roma["episodes_to_target"][s] < scratch["episodes_to_target"][s]
        for s in roma["episodes_to_target"] if s in scratch["episodes_to_target"])
    held = all(r["final"]["team_score"] >= r["target"] for r in runs["roma"].values())
    why = (f"RoMA episodes to its target at 2g1r: {roma['episodes_to_target']}" +
           (" (capped)" if any(roma["capped"].values()) else "") + ", final "
           f"team score min {roma['final_team_score']['min']:.2f}; scratch: "
           f"{scratch['episodes_to_target']}" + (" (capped)" if any(
               scratch["capped"].values()) else "") + ".")
    if at_start and faster and held:
        return "reproduced", why
    if faster:
        return "partially", why
    return "not_reproduced", why


def verdict_fig5(table: dict) -> tuple[str, str]:
    sizes = sorted(table, key=lambda s: int(s.split("g")[0]))
    rs = [table[s]["ratios"].get("matd3_attention/few_shot") for s in sizes]
    # An upper-bound median (Few-Shot capped where the baseline reached) does not show > 1.
    med = [None if r is None or r["median_is_upper_bound"] else r["median"] for r in rs]
    why = "MATD3 + Attention / Few-Shot (median of per-seed ratios): " + ", ".join(
        f"{s} {_fmt_ratio(r) if r else 'n/a'}" for s, r in zip(sizes, rs, strict=True)) + (
        "; ≤: Few-Shot did not reach the target where MATD3 + Attention did."
        if any(r and r["median_is_upper_bound"] for r in rs) else ".")
    reached = {s: sum(not c for c in table[s]["methods"]["few_shot"]["capped"].values())
               for s in sizes}
    short = [f"{s} ({reached[s]}/{len(table[s]['methods']['few_shot']['capped'])})"
             for s in sizes
             if reached[s] < len(table[s]["methods"]["few_shot"]["capped"]) / 2]
    if short:
        why += (" Few-Shot reached the target on fewer than half of the seeds at "
                + ", ".join(short) + ".")
    if short or any(m is None or m <= 1 for m in med):
        return "not_reproduced", why
    if all(b >= a for a, b in zip(med, med[1:], strict=False)):
        return "reproduced", why
    return "partially", why


def verdict_fig6(table: dict) -> tuple[str, str]:
    no_emb_flat = all(all(table[s]["methods"]["no_embedding"]["capped"].values())
                      for s in table)
    slower = all(table[s]["methods"]["no_ensemble_heads"]["episodes_to_target_median"]
                 ["median"] >= 2 * table[s]["methods"]["few_shot"]
                 ["episodes_to_target_median"]["median"] for s in table)
    why = "; ".join(
        f"{s}: episodes to target " + ", ".join(
            f"{m} {table[s]['methods'][m]['episodes_to_target_median']['median']:.0f}"
            + ("+" if table[s]["methods"][m]["median_is_lower_bound"] else "")
            for m in ("few_shot", "no_embedding", "no_ensemble_heads"))
        for s in table) + " (+: capped, a lower bound)."
    if no_emb_flat and slower:
        return "reproduced", why
    if no_emb_flat or slower:
        return "partially", why
    return "not_reproduced", why


# ---------------------------------------------------------------------------- Table I
CROSS = ("ours_predators_vs_scratch_prey", "scratch_predators_vs_ours_prey")


def table1_summary(entry: dict) -> dict:
    """Per size and stage: touches per episode, median (min–max) over seeds, both ways
    round, and each side against the scripted opponents."""
    out = {}
    for size, by in entry["runs"].items():
        cross = by.get("cross:table1", {})
        stages = sorted({int(k) for r in cross.values() for k in r["stages"]})
        out[size] = {}
        for st in stages:
            row = {k: median_range([r["stages"][str(st)][k] for r in cross.values()])
                   for k in CROSS}
            for m in ("ours", "scratch"):
                for k in ("touches_vs_scripted_prey", "touches_vs_scripted_predator"):
                    vals = [r["stages"][str(st)][k] for r in by.get(m, {}).values()]
                    if vals:
                        row[f"{m}_{k}"] = median_range(vals)
            row["seeds"] = len(cross)
            out[size][str(st)] = row
    return out


def verdict_table1(t: dict) -> tuple[str, str]:
    """The paper's two claims: at the first stage RoMA's side wins by a large margin both
    ways round, and by the last stage the margin has closed (Table I: RoMA's predators on
    scratch prey 10.11 / 8.89 / 2.35 touches at 10k, 0.97 / 1.00 / 1.35 at 100k, against
    0.05 / 0.05 / 0.31 and 0.31 / 0.42 / 0.32 the other way round). "reproduced" needs
    both; the early margin alone is "partially"."""
    sizes = sorted(t)
    stages = sorted(int(k) for k in t[sizes[0]])
    first, last = str(stages[0]), str(stages[-1])

    def gap(st):
        return ([t[s][st][CROSS[0]]["median"] for s in sizes],
                [t[s][st][CROSS[1]]["median"] for s in sizes])

    (a, b), (a_end, b_end) = gap(first), gap(last)
    fmt = " / ".join
    why = (f"at {first} episodes after the join ({', '.join(sizes)}): RoMA's predators vs "
           f"scratch prey {fmt(f'{x:.2f}' for x in a)} touches, scratch predators vs "
           f"RoMA's prey {fmt(f'{x:.2f}' for x in b)} (paper at 10k: 10.11 / 8.89 / "
           f"2.35 vs 0.05 / 0.05 / 0.31); at {last}: {fmt(f'{x:.2f}' for x in a_end)} vs "
           f"{fmt(f'{x:.2f}' for x in b_end)} (paper at 100k: 0.97 / 1.00 / 1.35 vs "
           "0.31 / 0.42 / 0.32).")
    early = all(x >= 2 * y and x >= y + 0.5 for x, y in zip(a, b, strict=True))
    closes = all(x_end - y_end <= 0.5 * (x - y) for x, y, x_end, y_end
                 in zip(a, b, a_end, b_end, strict=True))
    if early and closes:
        return "reproduced", why
    if early:
        return "partially", why + " The early margin holds; the gap does not close."
    if all(x > y for x, y in zip(a, b, strict=True)):
        return "partially", why + " RoMA's side wins early, by less than 2x."
    return "not_reproduced", why


def plot_table1(t: dict, out_dir: Path) -> None:
    plt = pyplot()
    sizes = sorted(t)
    fig, axes = plt.subplots(1, len(sizes), figsize=(5 * len(sizes), 4), squeeze=False)
    for ax, size in zip(axes[0], sizes, strict=True):
        stages = sorted(int(k) for k in t[size])
        for k, label, c in ((CROSS[0], "RoMA's predators vs scratch prey", "C0"),
                            (CROSS[1], "scratch predators vs RoMA's prey", "C3")):
            v = [t[size][str(st)][k] for st in stages]
            ax.errorbar(stages, [x["median"] for x in v],
                        yerr=[[x["median"] - x["min"] for x in v],
                              [x["max"] - x["median"] for x in v]],
                        marker="o", capsize=3, c=c, label=label)
        ax.set_xlabel("training episodes after the join")
        ax.set_ylabel("prey touches per episode (median, min–max)")
        ax.set_title(f"Predator-Prey 3v1 → {size}")
        ax.legend(fontsize=7)
    save(fig, out_dir / "table1.png")


# ---------------------------------------------------------------------------- fig 7
def selector_matches(doc: dict, sources) -> dict:
    """Per newcomer of every Few-Shot run and per network: does the argmax of its selector
    equal its old teammates' block (``match``), and is that block also not the other
    team's (``type_recovered``: only then do the selectors tell the types apart)? And do
    the old agents themselves separate by type?"""
    nets = ("policy", "value")
    match, recovered, old_sep = ({n: [] for n in nets} for _ in range(3))
    n_runs = 0
    for name in sources:
        for by_method in doc["experiments"].get(name, {}).get("runs", {}).values():
            for run in by_method.get("few_shot", {}).values():
                n_runs += 1
                sel, new = run["selectors"], run["newcomers"]
                old = {t: [a for a in sel if a.startswith(t + "_") and a not in new]
                       for t in ("green", "red")}
                for net in nets:
                    blocks = {t: team_blocks(sel, agents, net) for t, agents in old.items()}
                    for a in new:
                        team = a.rsplit("_", 1)[0]
                        other = "red" if team == "green" else "green"
                        hit = int(np.argmax(sel[a][net])) == blocks[team]
                        match[net].append(hit)
                        recovered[net].append(hit and blocks[team] != blocks[other])
                    old_sep[net].append(old_selectors_by_type(sel, new)[net])

    def frac(d):
        return {k: float(np.mean(v)) if v else None for k, v in d.items()}

    return {"runs": n_runs, "newcomers": len(match["policy"]), "match_fraction": frac(match),
            "type_recovered_fraction": frac(recovered),
            "old_agents_separate_fraction": frac(old_sep)}


def verdict_fig7(sel: dict) -> tuple[str, str]:
    m, r = sel["match_fraction"], sel["type_recovered_fraction"]
    o = sel["old_agents_separate_fraction"]
    why = (f"of {sel['newcomers']} newcomers, the selector's argmax is its team's block in "
           f"{m['policy']:.0%} (policy) / {m['value']:.0%} (value), and a block that tells "
           f"the teams apart in {r['policy']:.0%} / {r['value']:.0%}; the old agents' "
           f"selectors separate by team in {o['policy']:.0%} / {o['value']:.0%} of "
           f"{sel['runs']} runs.")
    if min(r.values()) >= 0.9:
        return "reproduced", why
    if max(r.values()) >= 0.75:
        return "partially", why
    return "not_reproduced", why


# ---------------------------------------------------------------------------- plots
def plot_curves(entry: dict, key: str, name: str, ylabel: str, out_dir: Path) -> None:
    plt = pyplot()
    sizes = list(entry["runs"])
    fig, axes = plt.subplots(1, len(sizes), figsize=(7 * len(sizes), 4.2), squeeze=False)
    for ax, size in zip(axes[0], sizes, strict=True):
        for m, runs in entry["runs"][size].items():
            for i, (_, r) in enumerate(sorted(runs.items())):
                if r.get("same_as") == "few_shot":      # Few-Shot + Fine-Tune = Few-Shot's
                    continue
                x = [p["episodes"] for p in r["curve"]]
                y = [p[key] for p in r["curve"]]
                ax.plot(x, y, c=COLOURS[m], lw=1, alpha=0.8,
                        label=LABELS[m] if i == 0 else None)
                if r["episodes_to_target"] is not None:
                    ax.plot([r["episodes_to_target"]], [y[-1]], "o", c=COLOURS[m], ms=4)
        targets = [r["target"] for runs in entry["runs"][size].values()
                   for r in runs.values()]
        ax.axhline(float(np.median(targets)), ls="--", c="gray", label="target (median seed)")
        ax.set_xscale("symlog", linthresh=1000)   # linear to 1000, then log
        ax.set_xlabel("episodes since the change (linear to 1000, then log); dot: target reached")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{name}: {size}, one line per seed")
        ax.legend(fontsize=7)
    save(fig, out_dir / f"{name}.png")


def plot_fig5(table: dict, out_dir: Path) -> None:
    plt = pyplot()
    sizes = sorted(table, key=lambda s: int(s.split("g")[0]))
    fig, ax = plt.subplots(figsize=(6, 4))
    # MAAC's tuned transfer is issue 30's second tuned baseline (v0.4's file has none).
    for m in ("few_shot", "matd3_attention", "maac_tuned"):
        have = [s for s in sizes if m in table[s]["methods"]]
        if not have:
            continue
        x = [int(s.split("g")[0]) for s in have]
        rows = [table[s]["methods"][m] for s in have]
        st = [row["episodes_to_target_median"] for row in rows]
        ax.errorbar(x, [v["median"] for v in st],
                    yerr=[[v["median"] - v["min"] for v in st],
                          [v["max"] - v["median"] for v in st]],
                    marker="o", capsize=3, c=COLOURS[m], label=LABELS[m])
        for xi, row in zip(x, rows, strict=True):
            seeds = len(row["episodes_to_target"])
            if row["median_is_lower_bound"]:      # a capped run sets the median
                ax.plot(xi, row["episodes_to_target_median"]["median"], marker="^",
                        ms=11, mfc="none", c=COLOURS[m])
            if seeds < max(len(r["episodes_to_target"]) for r in rows):
                ax.annotate(f"{seeds} seed{'s' if seeds > 1 else ''}",
                            (xi, row["episodes_to_target_median"]["median"]),
                            textcoords="offset points", xytext=(6, -12), fontsize=7,
                            c=COLOURS[m])
    ax.set_title("△: a lower bound (capped runs set the median)", fontsize=8)
    ax.set_xlabel("agents per team after the join (from 2g2r)")
    ax.set_ylabel("episodes to the newcomer target (median, min–max)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    save(fig, out_dir / "fig5.png")


def plot_fig7(doc: dict, sources, out_dir: Path) -> None:
    runs = [run for name in sources
            for by_method in doc["experiments"].get(name, {}).get("runs", {}).values()
            for run in by_method.get("few_shot", {}).values()]
    plot_selector_scatter(runs, "Selectors after softmax at the end of Few-Shot (Fig. 4a "
                          "runs, jittered; colour = true team)", out_dir / "fig7.png")


# ---------------------------------------------------------------------------- finish
def summarize(doc: dict, experiments: dict, out_dir: Path) -> None:
    """Tables and verdicts into ``doc``; the PNGs into ``out_dir``."""
    eval_every = doc["settings"]["eval_every"]
    for name, spec in experiments.items():            # Fig. 7 comes with its sources
        if spec["kind"] == "derived" and any(s in doc["experiments"] for s in spec["from"]):
            doc["experiments"].setdefault(name, {"name": name, "runs": {}, "spec": spec,
                                                 "seeds": []})
    for name, entry in doc["experiments"].items():
        spec = experiments[name]
        paper_key = name.split("_")[0]
        entry["run_seconds_total"] = round(sum(
            r.get("wall_seconds", 0) for by_m in entry.get("runs", {}).values()
            for runs in by_m.values() for r in runs.values() if not r.get("same_as")), 1)
        entry["paper_claim"] = PAPER[paper_key]
        if spec["kind"] == "derived":
            sel = selector_matches(doc, spec["from"])
            entry["results"] = sel
            if sel["newcomers"]:
                entry["verdict"], entry["why"] = verdict_fig7(sel)
                entry["status"] = "complete" if all(
                    len(doc["experiments"][s]["runs"].get(size, {}).get("few_shot", {}))
                    == len(doc["experiments"][s]["seeds"])
                    for s in spec["from"] if s in doc["experiments"]
                    for size in experiments[s]["sizes"]) and all(
                    s in doc["experiments"] for s in spec["from"]) \
                    else "partial: from the Few-Shot runs so far"
                plot_fig7(doc, spec["from"], out_dir)
            continue
        if spec["kind"] == "pp":
            have, want = completeness(entry, spec)
            entry["status"] = "complete" if have == want else f"incomplete: {have}/{want} runs"
            entry["results"] = table1_summary(entry)
            entry["target"] = "the paper's own measure: prey touches per episode"
            entry["verdict"], entry["why"] = (verdict_table1(entry["results"])
                                              if have == want else (None, None))
            if any(entry["results"].values()):
                plot_table1({k: v for k, v in entry["results"].items() if v}, out_dir)
            continue
        base = spec["roma"][0]
        table = {}
        for size, by_method in entry["runs"].items():
            table[size] = {"methods": {m: method_summary(r) for m, r in by_method.items()
                                       if r},
                           "ratios": ratios(by_method, base, eval_every),
                           "caps": entry.get("caps", {}).get(size)}
        entry["results"] = table
        entry["target"] = ({s: doc["targets"][str(s)]["join_target"] for s in entry["seeds"]
                            if str(s) in doc["targets"]}
                           if spec["kind"] == "join" else
                           {s: doc["targets"][str(s)]["leave_target"] for s in entry["seeds"]
                            if str(s) in doc["targets"]})
        have, want = completeness(entry, spec)
        entry["status"] = "complete" if have == want else f"incomplete: {have}/{want} runs"
        entry["verdict"], entry["why"] = None, None
        if have == want and spec["kind"] == "join" and spec["roma"][0] == "few_shot" \
                and paper_key in ("fig4a", "fig5"):
            entry["join_targets"] = {size: join_targets(t) for size, t in table.items()}
        if have == want:
            entry["verdict"], entry["why"] = (
                verdict_fig4a(table, spec["sizes"][0]) if paper_key == "fig4a"
                else verdict_fig4b(table, entry["runs"]["2g1r"]) if paper_key == "fig4b"
                else {"fig5": verdict_fig5, "fig6": verdict_fig6}[paper_key](table))
        if entry["runs"]:
            key = "team_score" if spec["kind"] == "leave" else "newcomer_score"
            plot_curves(entry, key, name, key.replace("_", " "), out_dir)
            if name == "fig5":
                plot_fig5(table, out_dir)


def plots_dir(path: Path) -> Path:
    """Where a results file's PNGs go: beside ``reproduction.json`` (the docs show them),
    in a folder named after any other file (a rerun must not overwrite them)."""
    return path.parent if path.name == "reproduction.json" else path.parent / path.stem


def finish(doc: dict, experiments: dict, path: Path) -> None:
    out_dir = plots_dir(path)
    out_dir.mkdir(parents=True, exist_ok=True)
    summarize(doc, experiments, out_dir)
    path.write_text(json.dumps(doc, indent=1))
    for name, entry in doc["experiments"].items():
        print(f"\n== {name}: {entry.get('status')} — verdict {entry.get('verdict')}")
        if entry.get("why"):
            print("   " + entry["why"])
        for size, t in (entry.get("results") or {}).items():
            if entry["spec"]["kind"] == "pp":
                for st, row in t.items():
                    print(f"   {size} stage {st}: " + ", ".join(
                        f"{k} {row[k]['median']:.2f}" for k in CROSS))
                continue
            if not isinstance(t, dict) or "methods" not in t:
                continue
            for m, row in t["methods"].items():
                e = row["episodes_to_target_median"]
                print(f"   {size} {m:20s} episodes to target {row['episodes_to_target']} "
                      f"median {e['median']:.0f}{'+' if row['median_is_lower_bound'] else ''}"
                      f" | train s {row['train_seconds_to_target']['median']:.0f} | final "
                      f"team {row['final_team_score']['median']:.2f}"
                      + (f" | min after crossing (x target) "
                         f"{row['min_after_crossing_of_target']}"
                         if "min_after_crossing_of_target" in row else ""))
            for k, r in t["ratios"].items():
                print(f"   {size} {k}: {_fmt_ratio(r)} per seed "
                      f"{ {s: v['ratio'] for s, v in r['per_seed'].items()} }")


# ---------------------------------------------------------------------------- markdown
def _same_as_label(same_as: list[str]) -> str:
    """" (= Few-Shot)" for Few-Shot + Fine-Tune, " (= fig4a_3g3r's run)" for a reused run."""
    if not same_as:
        return ""
    return " (" + ", ".join("= Few-Shot" if s == "few_shot" else f"= {LABELS[s]}"
                            if s in LABELS else f"= {s.split('/')[0]}'s run"
                            for s in same_as) + ")"


def _eps(row, s) -> str:
    e = row["episodes_to_target"][s]
    return ("≥ " if row["capped"][s] else "") + f"{e:.0f}"


def _per_seed_ratio(r, seeds) -> str:
    """Per-seed ratios, "≥" a lower bound (a cap), "≤" an upper bound, "n/a" both capped."""
    if not r:
        return "—"

    def one(v):
        if v["ratio"] is None:
            return "n/a"
        return (("≤ " if v.get("upper_bound") else "≥ " if v.get("lower_bound") else "")
                + f"{v['ratio']:.1f}")
    return " / ".join(one(r["per_seed"][s]) for s in seeds if s in r["per_seed"])


def _per_seed_min_after_crossing(row, seeds) -> str:
    """The lowest point after the crossing, × the target, per seed ("—": no crossing)."""
    v = row.get("min_after_crossing_of_target", {})
    return " / ".join("—" if v.get(s) is None else f"{v[s]:.2f}" for s in seeds
                      if s in row["capped"])


def _per_seed_search_learning(row, seeds) -> str:
    """Episodes to target as the start search's + the learning's, per seed ("—": no
    search; "+ —": not reached)."""
    search, learning = row.get("search_episodes", {}), row.get("learning_episodes", {})
    return " / ".join("—" if search.get(s) is None else f"{search[s]} + " + (
        "—" if learning.get(s) is None else f"{learning[s]}") for s in seeds
        if s in row["capped"])


def _per_seed_drift(row, seeds) -> str:
    d = row.get("old_agents_drift", {})
    return " / ".join("—" if d.get(s) is None else f"{d[s]:.2f}" for s in seeds if s in d)


def targets_line(size: str, t: dict) -> str:
    """Issue 30's targets at one size (`join_targets`), each met or not, in one line."""
    def mark(ok):
        return "met" if ok else "**not met**"
    med = t["median_episodes"]
    parts = [f"reached and held on {t['reached_on_every_seed']['value']} seeds "
             f"({mark(t['reached_on_every_seed']['met'])})",
             f"median {'≥ ' if med['lower_bound'] else ''}{med['value']:.0f} episodes "
             f"(≤ 150 {mark(med['met'])}; ≤ 100 {mark(med['moonshot_met'])})",
             "worst old-agent drift " + ("—" if t["old_agents_drift"]["value"] is None else
                                         f"{t['old_agents_drift']['value']:.3f}")
             + f" (≤ 0.10 {mark(t['old_agents_drift']['met'])})"]
    parts += [f"{LABELS[k.removeprefix('ratio_to_')]} / Few-Shot {v['text']} "
              f"(≥ 5× {mark(v['met'])})" for k, v in t.items() if k.startswith("ratio_to_")]
    return (f"Issue 30's targets at {size}: " + "; ".join(parts)
            + (". All met." if t["all_met"] else "."))


def markdown(doc: dict) -> str:
    """The verdict table and one table per experiment, for docs/reproduction.md."""
    # a doc merged from several files (`current.current`) names each entry's file
    sourced = any("source" in e for e in doc["experiments"].values())
    lines = ["| experiment | status | verdict | why | run time (sum of its runs) |"
             + (" from |" if sourced else ""), "|---|---|---|---|---|" + ("---|" * sourced)]
    for name, entry in doc["experiments"].items():
        lines.append(f"| {name} | {entry.get('status')} | {entry.get('verdict') or '—'} | "
                     f"{entry.get('why') or '—'} | "
                     f"{entry.get('run_seconds_total', 0) / 3600:.1f} h |"
                     + (f" `{entry.get('source', '—')}` |" if sourced else ""))
    for name, entry in doc["experiments"].items():
        res = entry.get("results") or {}
        if entry["spec"]["kind"] in ("join", "leave"):
            key = "final_team_score" if entry["spec"]["kind"] == "leave" else \
                "final_newcomer_score"
            for size, t in res.items():
                seeds = sorted({s for row in t["methods"].values()
                                for s in row["episodes_to_target"]})
                # issue 51's columns, only where its rule judged a run (older files: none)
                held = any("min_after_crossing" in row for row in t["methods"].values())
                split = any("search_episodes" in row for row in t["methods"].values())
                extra = (" min after crossing (× target) per seed |" * held
                         + " search + learning episodes per seed |" * split)
                lines += ["", f"**{name}, {size}** (episodes to target per seed "
                          f"{' / '.join(seeds)}; ≥: capped, a lower bound)", "",
                          "| method | episodes to target | median |" + extra
                          + " training s to target "
                          "(median) | final score (median) | final team score (median) | "
                          "ratio to " + entry["spec"]["roma"][0] + " (median) | ratio per "
                          "seed | old agents' worst drift per seed |",
                          "|---|---|---|---|---|---|---|---|---|" + "---|" * (held + split)]
                for m, row in t["methods"].items():
                    r = t["ratios"].get(f"{m}/{entry['spec']['roma'][0]}")
                    cells = ((f" {_per_seed_min_after_crossing(row, seeds)} |" if held else "")
                             + (f" {_per_seed_search_learning(row, seeds)} |" if split
                                else ""))
                    lines.append(
                        f"| {LABELS.get(m, m)}{_same_as_label(row['same_as'])} | "
                        + " / ".join(_eps(row, s) for s in seeds if s in row["capped"])
                        + f" | {'≥ ' if row['median_is_lower_bound'] else ''}"
                        f"{row['episodes_to_target_median']['median']:.0f} |{cells} "
                        f"{row['train_seconds_to_target']['median']:.0f} | "
                        f"{row[key]['median']:.2f} | {row['final_team_score']['median']:.2f} | "
                        f"{_fmt_ratio(r) if r else '—'} | {_per_seed_ratio(r, seeds)} | "
                        f"{_per_seed_drift(row, seeds)} |")
                if size in entry.get("join_targets", {}):
                    lines += ["", targets_line(size, entry["join_targets"][size])]
                for note in (drift_note(t["methods"]), not_held_note(t["methods"]),
                             stopped_note(entry, size)):
                    if note:
                        lines += ["", note]
        elif entry["spec"]["kind"] == "pp":
            for size, t in res.items():
                for st, row in t.items():
                    lines.append(f"- {size}, {st} episodes: RoMA's predators vs scratch prey "
                                 f"{row[CROSS[0]]['median']:.2f}, scratch predators vs "
                                 f"RoMA's prey {row[CROSS[1]]['median']:.2f} touches")
    return "\n".join(lines)
