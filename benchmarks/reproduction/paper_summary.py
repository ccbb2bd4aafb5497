"""The README's one-table summary of the paper's results, from the reproduction as it stands
(`current.current`: each experiment from the newest file where it is complete): one row per
experiment, the paper's claim in a few words (fixed text), our medians and ratios, the
verdict `reproduce_report` gave and the file it came from."""

from __future__ import annotations

from benchmarks.lib.markdown import num, table

#: experiment -> (row label, the paper's claim in short)
CLAIMS = {
    "fig4a_3g3r": ("Fig. 4a, 2g2r → 3g3r", "Few-Shot high at ~1k episodes; MAAC ~70k, MATD3 + "
                   "Attention longer: ≥ 70×"),
    "fig4a_4g4r": ("Fig. 4a, 2g2r → 4g4r", "as at 3g3r"),
    "fig4b": ("Fig. 4b, one red agent leaves", "RoMA high from the start; from scratch ~70k "
              "episodes"),
    "fig5": ("Fig. 5, 2g2r → 5g5r … 8g8r", "the gap to MATD3 + Attention grows with the team"),
    "fig6": ("Fig. 6, ablation", "No Embedding flat; No Ensemble Heads much slower"),
    "fig7": ("Fig. 7, selectors", "same-type agents' selectors cluster"),
    "table1": ("Table I, Predator-Prey 3v1 + 1 / 2 / 3 predators", "RoMA's predators vs "
               "scratch prey 10.11 / 8.89 / 2.35 touches at 10k, scratch's vs RoMA's prey "
               "0.05 / 0.05 / 0.31; the gap closes by 100k"),
}
LABELS = {"few_shot": "Few-Shot", "matd3_attention": "MATD3 + Attention",
          "matd3_attention_tuned": "MATD3 + Attention tuned", "maac": "MAAC",
          "maac_tuned": "MAAC tuned", "scratch": "from scratch"}


def ratio(r: dict | None) -> str:
    """A median ratio: "≤" an upper bound, "≥" a lower bound (capped runs), whole numbers
    from 10×."""
    if r is None or r["median"] is None:
        return "n/a"
    sign = "≤ " if r["median_is_upper_bound"] else "≥ " if r["any_lower_bound"] else ""
    return f"{sign}{num(r['median'], 0 if r['median'] >= 10 else 1)}×"


def episodes(row: dict) -> str:
    e = row["episodes_to_target_median"]["median"]
    return ("≥ " if row["median_is_lower_bound"] else "") + num(e, 0)


def _join(t: dict, first: bool) -> str:
    parts = []
    for m in LABELS:
        row = t["methods"].get(m)
        if row is None:  # v0.4's file has no tuned baselines
            continue
        if row["same_as"]:  # a tuned pick that is the paper-faithful setting: its runs
            parts.append(f"{LABELS[m]} = {LABELS[row['same_as'][0]]}")
            continue
        r = t["ratios"].get(f"{m}/few_shot")
        parts.append(f"{LABELS[m]} {episodes(row)}" + (f" ({ratio(r)})" if r else ""))
    return ("episodes to target: " if first else "") + ", ".join(parts)


def _leave(t: dict) -> str:
    roma, scratch = t["methods"]["roma"], t["methods"]["scratch"]
    eps = roma["episodes_to_target"]
    start = (f"RoMA reaches its target at the first evaluation on all {len(eps)} seeds"
             if all(e == 0 for e in eps.values()) else f"RoMA {episodes(roma)} episodes")
    return (f"{start}; from scratch at 2g1r {episodes(scratch)} episodes "
            f"({ratio(t['ratios'].get('scratch/roma'))})")


def _fig5(res: dict) -> str:
    sizes = sorted(res, key=lambda s: int(s.split("g")[0]))
    return "MATD3 + Attention / Few-Shot: " + ", ".join(
        f"{ratio(res[s]['ratios'].get('matd3_attention/few_shot'))} ({s})" for s in sizes)


def _fig6(res: dict) -> str:
    capped = [c for t in res.values()
              for c in t["methods"]["no_embedding"]["capped"].values()]
    emb = (f"never reaches the target (capped on all {len(capped)} runs)" if all(capped)
           else f"reaches the target on {capped.count(False)} of {len(capped)} runs")
    heads = " and ".join(f"{ratio(res[s]['ratios'].get('no_ensemble_heads/few_shot'))} ({s})"
                         for s in sorted(res))
    return f"No Embedding {emb}; No Ensemble Heads {heads} Few-Shot"


def _fig7(sel: dict) -> str:
    r = sel["type_recovered_fraction"]
    return (f"a newcomer's selector block tells the teams apart for {num(100 * r['policy'], 0)}"
            f" % (policy) / {num(100 * r['value'], 0)} % (value) of {sel['newcomers']} "
            "newcomers")


def _table1(res: dict) -> str:
    sizes = sorted(res, key=lambda s: int(s.split("v")[0]))
    stages = sorted(int(k) for k in res[sizes[0]])

    def side(st, key):
        return " / ".join(num(res[s][str(st)][key]["median"]) for s in sizes)

    def gap(st):
        return [res[s][str(st)]["ours_predators_vs_scratch_prey"]["median"]
                - res[s][str(st)]["scratch_predators_vs_ours_prey"]["median"] for s in sizes]

    a, b = "ours_predators_vs_scratch_prey", "scratch_predators_vs_ours_prey"
    first, last = stages[0], stages[-1]
    trend = ("the gap grows" if all(y > x for x, y in zip(gap(first), gap(last), strict=True))
             else "the gap closes" if all(y < x for x, y in zip(gap(first), gap(last),
                                                                 strict=True))
             else "the gap moves both ways")
    return (f"{side(first, a)} vs {side(first, b)} at {first} episodes; {side(last, a)} vs "
            f"{side(last, b)} at {last}: {trend}")


def ours(name: str, entry: dict) -> str:
    res = entry["results"]
    if name.startswith("fig4a"):
        size = entry["spec"]["sizes"][0]
        return _join(res[size], name == "fig4a_3g3r")
    return {"fig4b": lambda: _leave(res["2g1r"]), "fig5": lambda: _fig5(res),
            "fig6": lambda: _fig6(res), "fig7": lambda: _fig7(res),
            "table1": lambda: _table1(res)}[name]()


def paper_summary(doc: dict) -> str:
    rows = []
    for name, (label, claim) in CLAIMS.items():
        entry = doc["experiments"][name]
        verdict = (entry.get("verdict") or "—").replace("_", " ")
        if entry.get("status") != "complete":
            verdict += f" ({entry.get('status')})"
        rows.append([label, claim, ours(name, entry), verdict,
                     f"`{entry['source']}`" if "source" in entry else "—"])
    return table(["experiment", "the paper's claim", "ours", "verdict", "from"], rows)
