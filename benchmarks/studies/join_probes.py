"""Issue 30's probes and sweeps of the join levers, on the tuning seeds (never the report seeds).

    python -m benchmarks.studies.join_probes --sizes 3g3r 8g8r --seeds 10 \
        --variants parallel parallel_bound --cap 600
    python -m benchmarks.studies.join_probes --sizes 3g3r --seeds 10 11 --cap 1500 \
        --variants sweep --out benchmarks/results/transfer_sweep.json
    python -m benchmarks.studies.join_probes --sizes 8g8r --seeds 10 11 --cap 1500 \
        --variants finalists --out benchmarks/results/transfer_sweep.json

Each probe is one join run of the reproduction harness (`reproduce_runs.join_run`:
the same pretrained 2g2r model, the same measure with references fixed at the join, the
same hold rule: issue 51's, `benchmarks.lib.hold_rule.judge_hold`, every point from the
crossing to 1200 episodes after the join or 200 after the crossing >= 0.9 × the target,
the last >= the target) with a variant's `dynamic_agents` settings on top. The target is
the seed's old-agent level × 0.9, as in `reproduce.py`. Per run it records episodes to
target (reached and held), the lowest point after the crossing, why a crossing did not
hold, episodes to target split into the start search's and the learning's, the worst
old-agent drift over the curve, the final scores and the start search's decisions. A
file holds rows of one hold rule: rows measured before issue 51 (``transfer_sweep.json``,
``join_probes.json``, ``fine_tune_reveal.json``) take no new ones. ``chosen_own_team``
is a *diagnostic* that reads the team labels (which the method never does): the share of
newcomers whose chosen option is an old agent of their own team. Results are merged run
by run into ``--out`` (resumable: a finished (variant, size, seed) is skipped; a stopped
run continues from its run checkpoint).
"""

from __future__ import annotations

import argparse
import fcntl
import json
from pathlib import Path

from benchmarks.lib import RESULTS
from benchmarks.lib.hold_rule import AFTER_JOIN, HOLD_RULE, search_split
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.models import TOKEN_ENCODER_DTYPES
from benchmarks.lib.workers import add_worker_args, init_worker, run_worker, set_env_defaults

HIDDEN = {"hide_newcomer_embedding": True}
LR1_FULL2 = {"few_shot_lr": 1.0, "few_shot_lr_full_up_to": 2}   # today's phase lr
#: variant -> (join method, its `dynamic_agents` settings on top, as --join-setting).
VARIANTS = {
    "parallel": ("few_shot", {}),
    "sequential": ("few_shot", {"init_search_design": "sequential"}),
    "parallel_bound": ("few_shot", {"newcomer_embedding_bound": "old_agents_range"}),
    "sequential_bound": ("few_shot", {"init_search_design": "sequential",
                                      "newcomer_embedding_bound": "old_agents_range"}),
    "parallel_lr3e-3": ("few_shot", {"few_shot_lr": 3e-3}),
    "parallel_bound_lr3e-3": ("few_shot", {"newcomer_embedding_bound": "old_agents_range",
                                           "few_shot_lr": 3e-3}),
    "parallel_lr1e-3": ("few_shot", {"few_shot_lr": 1e-3}),
    "parallel_lr3e-2": ("few_shot", {"few_shot_lr": 3e-2}),
    "parallel_lr1e-1": ("few_shot", {"few_shot_lr": 1e-1}),
    # 1e-1, then 3e-1 reached first on seed 10 of today's models: the grid's edge gets the
    # next point
    "parallel_lr3e-1": ("few_shot", {"few_shot_lr": 3e-1}),
    "parallel_lr1": ("few_shot", {"few_shot_lr": 1.0}),
    "parallel_lr3": ("few_shot", {"few_shot_lr": 3.0}),      # lr 1: 152 / 152, the edge
    # The search decides at episode 100, so the first point after any phase step is 152:
    # no run can reach ≤ 150 unless its start alone crosses. A 50-episode search is the
    # one way under it (at 8g8r 48 own episodes chose 8/12 right on the old models,
    # start_signal_crn_greedy_seed*.json), at the two best lrs.
    "parallel_lr1_search50": ("few_shot", {"few_shot_lr": 1.0,
                                           "init_search_total_episodes": 50}),
    "parallel_lr3e-1_search50": ("few_shot", {"few_shot_lr": 3e-1,
                                              "init_search_total_episodes": 50}),
    # lr 1 held at 3g3r (2 newcomers) and blew up at 8g8r (12): its lr shared out among
    # more than 2 learning agents (1/6 each at 8g8r); at 3g3r the same run as lr 1
    "parallel_lr1_full2": ("few_shot", {"few_shot_lr": 1.0, "few_shot_lr_full_up_to": 2}),
    # lr 1's first steps after the 50-episode search sent seed 10's newcomers to -0.02
    # (drift 0.148) before they recovered: the lr warmed up over 24 updates (the first 6
    # of the 12 iterations between the search's end and the evaluation at 100)
    "parallel_lr1_full2_search50_warmup24": ("few_shot", {
        "few_shot_lr": 1.0, "few_shot_lr_full_up_to": 2, "init_search_total_episodes": 50,
        "few_shot_lr_warmup_updates": 24}),
    "parallel_lr1_full2_warmup24": ("few_shot", {
        "few_shot_lr": 1.0, "few_shot_lr_full_up_to": 2, "few_shot_lr_warmup_updates": 24}),
    # lr 1 shared out moved the old agents only where 2 newcomers take the full lr (3g3r:
    # 0.083 on tuning seed 10; added after report seed 0 showed 0.186 there, while 4 to 8
    # newcomers at 1/2 to 1/6 each stayed within 0.016): 0.5 each up to 4 learning
    # agents, bitwise lr 1 shared out above 2 from 4 newcomers on (4g4r-8g8r).
    "parallel_lr5e-1_full4": ("few_shot", {"few_shot_lr": 0.5, "few_shot_lr_full_up_to": 4}),
    # The other protection of the old agents: a learning newcomer's trained policy
    # embedding kept out of the others' inputs until its phase ends (they see its start);
    # with the default lr 1 shared out above 2 (which moved them by 0.083 on tuning seed 10,
    # 0.186 on report seed 0 at 3g3r) and with the 50-episode search (the way under the
    # 100-episode search's 152 floor; 0.148 there). A Few-Shot run never reveals it (the
    # old agents stay frozen, the newcomers learn on, hidden), so its window is every
    # run's; with fine-tuning it would train on past the reveal
    # (`reproduce_runs.fine_tune_episodes`).
    "parallel_lr1_full2_hidden": ("few_shot", {**HIDDEN, "few_shot_lr": 1.0,
                                               "few_shot_lr_full_up_to": 2}),
    "parallel_lr1_full2_search50_hidden": ("few_shot", {
        **HIDDEN, "few_shot_lr": 1.0, "few_shot_lr_full_up_to": 2,
        "init_search_total_episodes": 50}),
    # Few-Shot + Fine-Tune (the paper's 1000-episode phase, then everything trains): the
    # reveal at the phase's end, measured past it (report seed 1 at 3g3r fell to −4.0 at
    # the reveal, its newcomer's embedding 54 from its start against the old agents'
    # spread of 2). Diagnostics (`--out benchmarks/results/fine_tune_reveal.json`), not
    # sweep variants.
    "reveal_hidden": ("few_shot_fine_tune", {**HIDDEN, **LR1_FULL2}),
    "reveal_never": ("few_shot_fine_tune", {**HIDDEN, **LR1_FULL2,
                                            "reveal_newcomer_embedding": False}),
    "reveal_unhidden": ("few_shot_fine_tune", {**LR1_FULL2,
                                               "hide_newcomer_embedding": False}),
    # the newcomers' own policies decay in a long phase (8g8r tuning seed 11, hidden or
    # not: 1.60 at 400 -> -1.21 at 952 hidden, 1.54 -> -0.85 unhidden, where the old
    # agents' drift rose to 0.16 with it): the phase lr halved every h of a newcomer's
    # updates (`few_shot_lr_half_life_updates`; about one update per episode), on
    # Fine-Tune's pick of the reveal lever (unhidden). Defined before any run of them.
    **{f"reveal_unhidden_hl{_h}": ("few_shot_fine_tune", {
        **LR1_FULL2, "hide_newcomer_embedding": False,
        "few_shot_lr_half_life_updates": _h}) for _h in (100, 300)},
    # the bound where the old agents first moved (lr 1: worst drift 0.083 on seed 10)
    "parallel_bound_lr3e-1": ("few_shot", {"newcomer_embedding_bound": "old_agents_range",
                                           "few_shot_lr": 3e-1}),
    "parallel_bound_lr1": ("few_shot", {"newcomer_embedding_bound": "old_agents_range",
                                        "few_shot_lr": 1.0}),
    "parallel_bound_lr3e-2": ("few_shot", {"newcomer_embedding_bound": "old_agents_range",
                                           "few_shot_lr": 3e-2}),
    "parallel_bound_lr1e-3": ("few_shot", {"newcomer_embedding_bound": "old_agents_range",
                                           "few_shot_lr": 1e-3}),
    # Issue 51's levers that keep the start (item 3), judged by its hold rule to 1200
    # episodes after the join, on today's search and hidden embeddings: the phase lr
    # (today's 1, and smaller: Adam steps each coordinate by about the lr, the old agents'
    # embeddings sit ~2 apart), its decay, and a trust region around the start.
    **{f"hold_lr{_n}_full2": ("few_shot", {**HIDDEN, "few_shot_lr": _lr,
                                           "few_shot_lr_full_up_to": 2})
       for _n, _lr in (("1", 1.0), ("1e-1", 0.1), ("3e-2", 0.03), ("1e-2", 0.01))},
    "hold_lr1_full2_hl100": ("few_shot", {**HIDDEN, **LR1_FULL2,
                                          "few_shot_lr_half_life_updates": 100}),
    **{f"hold_lr1_full2_trust{_r}": ("few_shot", {**HIDDEN, **LR1_FULL2,
                                                  "few_shot_trust_radius": _r})
       for _r in (0.25, 0.1)},
    # at lr 1 a trust region is bang-bang: Adam's first step puts every coordinate on the
    # box's edge (the 3g1r probes sat on a corner from the 3rd iteration on); an lr about
    # a tenth of the radius follows the gradient inside it. Defined after the probes and
    # the first 3g3r seed-10 runs of the variants above, before any run of these.
    **{f"hold_lr{_n}_full2_trust{_r}": ("few_shot", {
        **HIDDEN, "few_shot_lr": _lr, "few_shot_lr_full_up_to": 2,
        "few_shot_trust_radius": _r}) for _n, _lr, _r in (("3e-2", 0.03, 0.25),
                                                          ("1e-1", 0.1, 0.5))},
    # half-life 100 held on seed 10 but left the 3g1r fixture's start (0.96 -> 0.60 at
    # 30 iterations); with a radius of 1 there it went 0.96 -> 1.06 / 1.07 / 1.03. Room
    # to improve (radius 0.5 was too tight on seed 10), and the decay, in one. Defined
    # after those runs, before any run of it.
    "hold_lr1_full2_hl100_trust1": ("few_shot", {**HIDDEN, **LR1_FULL2,
                                                 "few_shot_lr_half_life_updates": 100,
                                                 "few_shot_trust_radius": 1.0}),
    # keep the best by the newcomers' own greedy returns on fixed check seeds, restore
    # (lr halved) when a check falls below it (`few_shot_check_episodes`): on the 3g1r
    # fixture under bf16 it kept seeds 0 / 1 / 2 at 0.96 / 1.20 / 1.03 from starts of
    # 0.96 / 1.04 / 1.02 to 40 iterations. Defined after those probes, before any run.
    "hold_lr1_full2_check4": ("few_shot", {**HIDDEN, **LR1_FULL2,  # 0.5: as it ran
                                           "few_shot_check_episodes": 4,
                                           "few_shot_restore_lr_factor": 0.5}),
    # ... at 3g3r seed 10 the halving froze it at 0.649 / confirm 0.620 (target 0.638)
    # from about 250 episodes on: the same restores without the lr cut. Defined then.
    "hold_lr1_full2_check4_keeplr": ("few_shot", {**HIDDEN, **LR1_FULL2,
                                                  "few_shot_check_episodes": 4,
                                                  "few_shot_restore_lr_factor": 1.0}),
    "hold_lr1_full2_hl100_check4_keeplr": ("few_shot", {
        **HIDDEN, **LR1_FULL2, "few_shot_lr_half_life_updates": 100,
        "few_shot_check_episodes": 4, "few_shot_restore_lr_factor": 1.0}),
    # The lead of those (both tuning seeds held at 3g3r) under Few-Shot + Fine-Tune, the
    # default mode: unhidden (its mode's default), checked only in its frozen phase.
    "hold_ft_lr1_full2_hl100_check4_keeplr": ("few_shot_fine_tune", {
        **LR1_FULL2, "few_shot_lr_half_life_updates": 100,
        "few_shot_check_episodes": 4, "few_shot_restore_lr_factor": 1.0}),
    # What sets the episodes to target (item 3): the search's budget, on the lead lever.
    **{f"hold_lr1_full2_hl100_check4_keeplr_search{_n}": ("few_shot", {
        **HIDDEN, **LR1_FULL2, "few_shot_lr_half_life_updates": 100,
        "few_shot_check_episodes": 4, "few_shot_restore_lr_factor": 1.0,
        "init_search_total_episodes": _n}) for _n in (50, 200)},
    "hold_lr1_full2_hl100_check4": ("few_shot", {**HIDDEN, **LR1_FULL2,
                                                 "few_shot_lr_half_life_updates": 100,
                                                 "few_shot_check_episodes": 4,
                                                 "few_shot_restore_lr_factor": 0.5}),
}
#: RoMA's variants ran on v0.4's phase lr where they name none (1e-2, not shared out);
#: pinned, since the sweep moved those defaults.
V04_PHASE_LR = {"few_shot_lr": 1e-2, "few_shot_lr_full_up_to": None}
for _method, _settings in VARIANTS.values():
    for _key, _value in V04_PHASE_LR.items():
        _settings.setdefault(_key, _value)
#: ... and the old agents saw the newcomers' trained embeddings where they name no hiding
#: (the default before the sweep picked it), as they ran.
for _method, _settings in VARIANTS.values():
    _settings.setdefault("hide_newcomer_embedding", False)
#: ... and none decayed its lr or checked its newcomers where it names neither (the
#: defaults before issue 51's lever), as they ran.
for _method, _settings in VARIANTS.values():
    _settings.setdefault("few_shot_lr_half_life_updates", 0)
    _settings.setdefault("few_shot_check_episodes", 0)
#: The baselines' transfer levers (issue 30): the frozen phase's length, and the lr of the
#: parts that train in it: their own actor_lr / critic_lr (None; the paper-faithful row)
#: or about 3x it. MATD3Attention's own is 3e-3 (its parity sweep), so its higher lr is
#: 1e-2; few_shot_lr=3e-3 gave it bitwise the run of None (one fresh process each).
#: MAAC's own is RoMA's 1e-3.
#: A named lr is that lr for every learning agent at every size: RoMA's default
#: `few_shot_lr_full_up_to=2` (its own lever, picked for RoMA) would share a baseline's
#: 1e-2 out to 1.7e-3 among 8g8r's 12 newcomers, under its own 3e-3. At 3g3r (2 newcomers)
#: the pin changes nothing: the rows that ran before it ran the same.
BASELINE_LR = {"few_shot_lr_full_up_to": None}


def transfer_at_lr(method: str, phase: int, lr: float) -> tuple[str, dict]:
    return method, {"few_shot_episodes": phase, "few_shot_lr": lr, **BASELINE_LR}


HIGHER_LR = {"matd3_attention": ("1e-2", 1e-2), "maac": ("3e-3", 3e-3)}
for _method, (_name, _lr) in HIGHER_LR.items():
    for _phase in (100, 250, 500, 1000):
        VARIANTS[f"{_method}_phase{_phase}"] = (_method, {"few_shot_episodes": _phase})
        VARIANTS[f"{_method}_phase{_phase}_lr{_name}"] = transfer_at_lr(_method, _phase, _lr)
#: The lr axis goes on where a method's best 3g3r variant so far sits at an end of it (a
#: line search, ×3 a step, at that variant's phase), as RoMA's went on from 1e-2 to 1 and
#: down to 1e-3. MATD3Attention: phase 250 at 1e-2 (median 1302, against 1426 at its own
#: 3e-3 and ≥ 1400 at phase 500 at 1e-2) → 3e-2; then phase 500 at its own 3e-3 (1226)
#: → 1e-3. MAAC (nothing reached in its 16 runs; ranked by the final newcomer score):
#: phase 1000 at 3e-3 (median 0.325, against 0.32 at phase 500 at 3e-3) → 1e-2. Each
#: added before any run of it.
EDGE_LR = {"matd3_attention": [(250, "3e-2", 3e-2), (500, "1e-3", 1e-3)],
           "maac": [(1000, "1e-2", 1e-2)]}
for _method, _points in EDGE_LR.items():
    for _phase, _name, _lr in _points:
        VARIANTS[f"{_method}_phase{_phase}_lr{_name}"] = transfer_at_lr(_method, _phase, _lr)
#: ``--variants sweep``: every lever of every method, on the same seeds, one pick rule.
#: The baselines first (their transfer was never tuned), the paper-faithful rows first.
SWEEP = [*sorted((v for v in VARIANTS if v.startswith(("matd3_attention_", "maac_"))),
                 key=lambda v: ("phase1000" not in v, v)),
         # RoMA's levers: the parallel search's lr and bound (the sequential one is v0.4's)
         *(v for v in VARIANTS if v.startswith("parallel"))]
#: The paper-faithful transfer (a 1000-episode frozen phase at the default lr).
PAPER_FAITHFUL = {"matd3_attention": "matd3_attention_phase1000", "maac": "maac_phase1000"}
#: One setting must serve every size: every lever runs at `SWEEP_SIZE`, and each method's
#: `FINALISTS` best there (`picks`'s order) run again at `SCALE_SIZE` on the same seeds
#: (``--variants finalists``); the pick is the finalist whose worst size is best
#: (`pick_over_sizes`). A 3g3r-only pick did not carry to 8g8r: RoMA's bound at lr 3e-2 was
#: the 3g3r pick and collapsed at 8g8r (join_probes.json). The same for every method.
#: Three, not two: RoMA's two best at 3g3r were both lr 1 (with a 100- and a 50-episode
#: search) and both fell at 8g8r, so two finalists left one lr to choose from. Raised for
#: every method before any baseline finalist ran.
SWEEP_SIZE, SCALE_SIZE, FINALISTS = "3g3r", "8g8r", 3
OUT = RESULTS / "join_probes.json"


def team_of(agent_id: str) -> str:
    return agent_id.rsplit("_", 1)[0]


def summarize(run: dict) -> dict:
    drifts = [p["old_agents_drift"] for p in run["curve"] if "old_agents_drift" in p]
    (search, *_) = [e for e in run["events"] if e.get("event") == "init_search"] or [None]
    out = {k: run[k] for k in ("episodes_to_target", "crossed_at", "held", "capped", "cap",
                               "episodes", "target", "wall_seconds")}
    out.update({"final_newcomer_score": run["final"]["newcomer_score"],
                "final_team_score": run["final"]["team_score"],
                "final_old_agents_drift": run["final"].get("old_agents_drift"),
                "max_old_agents_drift": max(drifts) if drifts else None,
                # What the run started from and ran on: the weights file's hash (models are
                # regenerated on fresh machines) and the commit its worker loaded (the
                # checkout may move while it runs; `worker`).
                "pretrained_model": run.get("pretrained_model"),
                "code": run["code"],
                "search": None})
    # a run stopped and continued: where, and the code of each stretch (`run_to_target`)
    out.update({k: run[k] for k in ("resumed_at_episodes", "code_per_stretch") if k in run})
    # Issue 51's verdict as `run_to_target` took it (`hold_rule.judge_hold`; None for a
    # run from before it), and episodes to target as search + learning (`search_split`).
    out.update({k: run.get(k) for k in ("hold_rule", "min_after_crossing", "hold_failure",
                                        "hold_window")})
    out.update(search_split(run.get("events"), run["episodes_to_target"]))
    if run.get("min_episodes"):                  # trained on past the reveal (hidden variants)
        out["min_episodes"] = run["min_episodes"]
    if search is not None:
        chosen = search["chosen"]
        own = [team_of(o) == team_of(a) for a, o in chosen.items() if o != "mean"]
        out["search"] = {"decided_at_episode": search["episode"],
                         "design": search.get("design", "sequential"),
                         "options": search.get("options"), "chosen": chosen,
                         "chosen_own_team": sum(own) / len(chosen) if chosen else None}
    return out


def picks(doc: dict) -> dict:
    """One rule for every method, per size: the variant with the smallest median over its
    seeds of episodes to target (reached and held; a run that did not reach counts at its
    cap, and the median is then a lower bound). Ties: reached before a lower bound; among
    lower bounds, the higher median final newcomer score (how close it came: where nothing
    reaches, as for MAAC, every variant ties at the cap, and the drift, set by the
    transfer's re-initialised encoders before the phase can matter, is the same for every
    phase at one lr); then the smaller median worst drift. Only variants run on every
    seed any variant of that size ran on compete."""
    import numpy as np

    rows: dict = {}
    for run in doc["runs"].values():
        rows.setdefault((run["size"], run.get("method", "few_shot")), {}).setdefault(
            run["variant"], []).append(run)
    out: dict = {}
    for (size, method), by_variant in sorted(rows.items()):
        seeds = set().union(*({r["seed"] for r in runs} for runs in by_variant.values()))
        table = {}
        for variant, runs in by_variant.items():
            if {r["seed"] for r in runs} != seeds:
                continue
            eps = [r["episodes_to_target"] if r["episodes_to_target"] is not None
                   else r["cap"] for r in runs]
            drift = [r["max_old_agents_drift"] for r in runs
                     if r["max_old_agents_drift"] is not None]
            table[variant] = {
                "median_episodes_to_target": float(np.median(eps)),
                "lower_bound": any(r["episodes_to_target"] is None for r in runs),
                "reached_held": sum(r["episodes_to_target"] is not None for r in runs),
                "seeds": sorted(seeds),
                "median_final_newcomer_score": float(np.median(
                    [r["final_newcomer_score"] for r in runs])),
                "median_max_old_agents_drift": float(np.median(drift)) if drift else None}
        if not table:
            continue
        ranked = sorted(table, key=lambda v: rank_key(
            table[v]["median_episodes_to_target"], table[v]["lower_bound"],
            table[v]["median_final_newcomer_score"], table[v]["median_max_old_agents_drift"],
            v))
        out.setdefault(size, {})[method] = {"pick": ranked[0], "ranked": ranked,
                                            "variants": table,
                                            "paper_faithful": PAPER_FAITHFUL.get(method)}
    return out


def rank_key(episodes: float, lower_bound: bool, final_score: float, drift: float | None,
             variant: str) -> tuple:
    """`picks`' and `pick_over_sizes`' order: fewer episodes; at equal episodes reached
    first, and a lower bound by its higher final score; then less drift; then the name."""
    return (episodes, lower_bound, -final_score if lower_bound else 0.0, drift or 0.0,
            variant)


def finalists(doc: dict, method: str) -> list[str]:
    """``method``'s `FINALISTS` best variants at `SWEEP_SIZE` (those `pick_over_sizes`
    chooses from), once every one of its sweep variants ran there on every seed."""
    missing = missing_sweep_runs(doc, method)
    if missing:
        raise SystemExit(f"{method}'s finalists need its whole {SWEEP_SIZE} sweep; "
                         f"{len(missing)} runs missing (e.g. {missing[0][0]} seed "
                         f"{missing[0][1]})")
    return picks(doc)[SWEEP_SIZE][method]["ranked"][:FINALISTS]


def missing_sweep_runs(doc: dict, method: str, seeds=None) -> list[tuple[str, int]]:
    """(variant, seed) of ``method``'s sweep that ``doc`` lacks at `SWEEP_SIZE`."""
    seeds = seeds or sorted({r["seed"] for r in doc["runs"].values()}) or [None]
    have = {(r["variant"], r["seed"]) for r in doc["runs"].values()
            if r["size"] == SWEEP_SIZE}
    return sorted({(v, s) for v in SWEEP if VARIANTS[v][0] == method for s in seeds} - have)


def pick_over_sizes(doc: dict) -> dict:
    """Per method, the one setting for every size: among its finalists that ran on every
    seed at both `SWEEP_SIZE` and `SCALE_SIZE`, the smallest worst-size median of episodes
    to target (not reached: at the cap, a lower bound), ties as in `picks` (`rank_key`;
    the worse size's final score, the worse size's drift). Methods without their
    finalists' `SCALE_SIZE` runs are left out."""
    by_size = picks(doc)
    out = {}
    for method in sorted({r["method"] for r in doc["runs"].values()}):
        sweep, scale = (by_size.get(s, {}).get(method) for s in (SWEEP_SIZE, SCALE_SIZE))
        if sweep is None or scale is None or missing_sweep_runs(doc, method):
            continue
        candidates = [v for v in sweep["ranked"][:FINALISTS] if v in scale["variants"]
                      and scale["variants"][v]["seeds"] == sweep["variants"][v]["seeds"]]
        if len(candidates) < FINALISTS:
            continue
        table = {v: {"worst_median_episodes_to_target": max(
                        t["variants"][v]["median_episodes_to_target"] for t in (sweep, scale)),
                     "lower_bound": any(t["variants"][v]["lower_bound"]
                                        for t in (sweep, scale)),
                     "worst_median_final_newcomer_score": min(
                        t["variants"][v]["median_final_newcomer_score"]
                        for t in (sweep, scale)),
                     "worst_median_max_old_agents_drift": max(
                        t["variants"][v]["median_max_old_agents_drift"] or 0.0
                        for t in (sweep, scale))}
                 for v in candidates}
        best = min(table, key=lambda v: rank_key(
            table[v]["worst_median_episodes_to_target"], table[v]["lower_bound"],
            table[v]["worst_median_final_newcomer_score"],
            table[v]["worst_median_max_old_agents_drift"], v))
        out[method] = {"pick": best, "finalists": table, "sizes": [SWEEP_SIZE, SCALE_SIZE],
                       "paper_faithful": PAPER_FAITHFUL.get(method)}
    return out


def plot(doc: dict, path: Path) -> None:
    """Per size: each variant's episodes to target on each seed (hollow: not reached, at
    its cap, a lower bound), grouped by method, the picks marked."""
    from benchmarks.lib.plotting import pyplot, save

    plt = pyplot()
    sizes = sorted({r["size"] for r in doc["runs"].values()})
    if not sizes:
        return
    fig, axes = plt.subplots(len(sizes), 1, figsize=(11, 4.2 * len(sizes)), squeeze=False)
    chosen = {v["pick"] for v in doc.get("pick_over_sizes", {}).values()}
    best_at = {size: {v["pick"] for v in by_m.values()}
               for size, by_m in doc.get("picks", {}).items()}
    for ax, size in zip(axes[:, 0], sizes, strict=True):
        runs = [r for r in doc["runs"].values() if r["size"] == size]
        method_of = {r["variant"]: r["method"] for r in runs}
        variants = sorted(method_of, key=lambda v: (method_of[v], v))
        for x, variant in enumerate(variants):
            for r in (r for r in runs if r["variant"] == variant):
                reached = r["episodes_to_target"] is not None
                y = r["episodes_to_target"] if reached else r["cap"]
                colour = {"few_shot": "C0", "matd3_attention": "C1", "maac": "C2",
                          "few_shot_fine_tune": "C3"}[
                    method_of[variant]]
                ax.scatter(x + (0.12 if r["seed"] % 2 else -0.12), y, s=40,
                           facecolors=colour if reached else "none", edgecolors=colour)
        ax.set_xlim(-0.6, len(variants) - 0.4)
        ax.set_xticks(range(len(variants)))
        ax.set_xticklabels([("* " if v in chosen else "")
                            + ("+ " if v in best_at.get(size, ()) else "") + v
                            for v in variants],
                           rotation=60, ha="right", fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("episodes to target (held)")
        ax.set_title(f"{size}: transfer sweep on tuning seeds "
                     f"{sorted({r['seed'] for r in runs})} (hollow: not reached by the cap, "
                     "a lower bound; +: best at this size; *: picked over sizes)", fontsize=9)
    save(fig, path.with_suffix(".png"))


def plot_curves(doc: dict, path: Path) -> None:
    """Per size and method: each run's newcomer score (against its seed's target) and
    old-agent drift over episodes, so what a phase's end does (e.g. a Fine-Tune run's
    reveal) shows as a curve, not only as a count. Written beside ``path`` as
    ``<stem>_curves.png``."""
    from benchmarks.lib.plotting import pyplot, save

    plt = pyplot()
    runs = list(doc["runs"].values())
    sizes = sorted({r["size"] for r in runs})
    methods = sorted({r["method"] for r in runs})
    if not runs:
        return
    fig, axes = plt.subplots(2 * len(sizes), len(methods), squeeze=False, sharex=True,
                             figsize=(6.5 * len(methods), 3.4 * 2 * len(sizes)))
    for i, size in enumerate(sizes):
        for j, method in enumerate(methods):
            score_ax, drift_ax = axes[2 * i, j], axes[2 * i + 1, j]
            mine = [r for r in runs if r["size"] == size and r["method"] == method]
            if not mine:                   # e.g. a method whose finalists have not run
                score_ax.set_axis_off()
                drift_ax.set_axis_off()
                continue
            variants = sorted({r["variant"] for r in mine})
            for r in mine:
                colour = f"C{variants.index(r['variant']) % 10}"
                style = "-" if r["seed"] % 2 == 0 else "--"
                x = [pt["episodes"] for pt in r["curve"]]
                label = f"{r['variant']} seed {r['seed']}"
                score_ax.plot(x, [pt["newcomer_score"] for pt in r["curve"]], style,
                              color=colour, lw=1.2, label=label)
                drift = [pt.get("old_agents_drift") for pt in r["curve"]]
                drift_ax.plot(x, [float("nan") if d is None else d for d in drift],  # gap
                              style, color=colour, lw=1.2, label=label)
            for seed in sorted({r["seed"] for r in mine}):
                target = doc["targets"][str(seed)]["join_target"]
                score_ax.axhline(target, color="grey", lw=0.8,
                                 ls="-" if seed % 2 == 0 else "--")
            drift_ax.axhline(0.10, color="red", lw=0.8, ls=":")
            score_ax.set_ylim(bottom=max(-2.0, score_ax.get_ylim()[0]))
            score_ax.set_title(f"{size} {method}: newcomer score (grey: target; "
                               "solid seed 10, dashed seed 11)", fontsize=9)
            drift_ax.set_title(f"{size} {method}: old-agent drift (red: the 0.10 target)",
                               fontsize=9)
            drift_ax.set_xlabel("episodes since the join")
            score_ax.legend(fontsize=6, ncol=2)
    save(fig, path.with_name(path.stem + "_curves.png"), dpi=72)


def other_rule_rows(path: Path) -> list[str]:
    """The keys of ``path``'s rows judged under another hold rule than `HOLD_RULE` (or
    before any was recorded): a file holds one rule's rows, so its picks never compare
    runs judged differently."""
    if not path.exists():
        return []
    runs = json.loads(path.read_text()).get("runs", {})
    return sorted(k for k, row in runs.items() if row.get("hold_rule") != HOLD_RULE)


def merge(path: Path, update) -> dict:
    """Read-merge-write under a lock (two probe processes may share ``path``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        doc = json.loads(path.read_text()) if path.exists() else {"targets": {}, "runs": {}}
        update(doc)
        doc.update(base_metadata())
        path.write_text(json.dumps(doc, indent=1))
        return doc


#: Seeds a probe never runs on: the report seeds, and the fresh ones issue 51's rerun
#: reports on because its lever came after the report seeds' runs.
REPORT_SEEDS = (0, 1, 2, 3, 4, 5)
#: The options of the reproduction's measure that a study passes on to its workers.
HARNESS_OPTIONS = ("cap", "eval_every", "eval_episodes", "confirm_episodes",
                   "hold_episodes", "hold_after_join", "num_envs", "token_encoder_dtype")


def worker_options(args, names=HARNESS_OPTIONS) -> list[str]:
    """``--name value`` of each option in ``names``, for a worker's command line."""
    return [x for n in names for x in (f"--{n.replace('_', '-')}", str(getattr(args, n)))]


def seed_target(module: str, prefix: str, out: Path, seed: int, common) -> float:
    """The seed's join target in ``out`` (its old-agent level × 0.9), measured first in a
    worker of ``module`` (``--worker level:old``) if the file has none yet."""
    doc = merge(out, lambda d: None)
    if str(seed) not in doc["targets"]:
        level = run_worker(module, prefix, "level:old", None, seed,
                           common)["eval"]["newcomer_score"]
        doc = merge(out, lambda d: d["targets"].__setitem__(
            str(seed), {"old_agent_level": level, "join_target": 0.9 * level}))
    return doc["targets"][str(seed)]["join_target"]


def worker(args) -> None:
    """One run in a process of its own (``--worker join:VARIANT`` or ``level:old``), as
    `reproduce.py` does: a run that followed others in one process differed from the same
    run in a fresh one (the env adapters numbered their copies per process; fixed since,
    `envs.rllib_adapter.copy_index`), and a fresh process keeps anything of that kind out."""
    from benchmarks.reproduction.reproduce_runs import join_run, old_agent_level

    init_worker()
    code = base_metadata()["rllib_roma_under_test"]   # the code this process loaded
    kind, _, variant = args.worker.partition(":")
    if kind == "level":
        out = old_agent_level(args.worker_seed, args)
    else:
        method, settings = VARIANTS[variant]
        args.join_setting = [f"{method}:{k}={v if isinstance(v, str) else json.dumps(v)}"
                             for k, v in settings.items()]
        out = join_run(method, args.worker_size, args.worker_seed, args.target, args.cap,
                       args)
    out["code"] = code
    Path(args.out).write_text(json.dumps(out, default=str))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["3g3r", "8g8r"])
    p.add_argument("--seeds", type=int, nargs="+", default=[10])
    p.add_argument("--variants", nargs="+", default=["parallel", "parallel_bound"],
                   choices=[*VARIANTS, "sweep", "finalists"],
                   help="sweep: every lever of every method; finalists: each method's "
                        f"{FINALISTS} best at {SWEEP_SIZE} (run them at {SCALE_SIZE})")
    p.add_argument("--cap", type=int, default=600)
    p.add_argument("--eval-every", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200,
                   help="greedy episodes per evaluation point, on the fixed seeds the "
                        "old-agent level is measured on (40 before issue 30: too few to "
                        "tell a score at the target's edge, docs/reproduction.md rule 3)")
    p.add_argument("--confirm-episodes", type=int, default=200)
    p.add_argument("--hold-episodes", type=int, default=200,
                   help="the hold window runs at least this long after the crossing")
    p.add_argument("--hold-after-join", type=int, default=AFTER_JOIN,
                   help="... and at least this long after the join; every run trains to "
                        "it (issue 51, docs/reproduction.md rule 3)")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--token-encoder-dtype", default="float32", choices=TOKEN_ENCODER_DTYPES,
                   help="the join runs' token encoders (the targets are always measured "
                        "in float32)")
    p.add_argument("--checkpoint-minutes", type=float, default=10)
    p.add_argument("--min-episodes", type=int, default=0,
                   help="every run trains at least this long, reached or not (a "
                        "diagnostic of what comes after a crossing, e.g. a fine-tuning "
                        "phase's end; the sweep leaves it at 0)")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--plot-only", action="store_true",
                   help="only recompute the picks and write the PNGs beside --out")
    add_worker_args(p)
    p.add_argument("--target", type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.plot_only:                     # reads the file, writes only the PNGs
        doc = json.loads(Path(args.out).read_text())
        plot({**doc, "picks": picks(doc), "pick_over_sizes": pick_over_sizes(doc)},
             Path(args.out))
        return plot_curves(doc, Path(args.out))
    older = [] if args.worker else other_rule_rows(Path(args.out))
    if older:                              # before any read-merge-write of the file
        p.error(f"{args.out} holds {len(older)} rows measured under another hold rule than "
                f"{HOLD_RULE} (e.g. {older[0]}); write issue 51's runs to another --out")
    if "sweep" in args.variants:
        args.variants = [v for v in args.variants if v != "sweep"] + SWEEP
    if "finalists" in args.variants:       # of the methods whose SWEEP_SIZE sweep is whole
        doc = merge(Path(args.out), lambda d: None)
        methods = list(dict.fromkeys(VARIANTS[v][0] for v in SWEEP))
        ready = [m for m in methods if not missing_sweep_runs(doc, m)]
        for method in sorted(set(methods) - set(ready)):
            print(f"[probe] {method}: no finalists yet, its {SWEEP_SIZE} sweep lacks "
                  f"{len(missing_sweep_runs(doc, method))} runs", flush=True)
        args.variants = [v for v in args.variants if v != "finalists"] + [
            v for method in ready for v in finalists(doc, method)]
    if any(s in REPORT_SEEDS for s in args.seeds):
        p.error(f"seeds {REPORT_SEEDS} are the report seeds (3-5: fresh ones, issue 51 "
                "item 7); probe on tuning seeds (10, 11)")
    set_env_defaults()
    if args.worker:
        return worker(args)
    common = worker_options(args, (*HARNESS_OPTIONS, "checkpoint_minutes", "min_episodes"))
    out = Path(args.out)
    for seed in args.seeds:
        target = seed_target(__spec__.name, "probe", out, seed, common)
        for size in args.sizes:
            for variant in args.variants:
                key = f"{variant}/{size}/{seed}" + (
                    "" if args.token_encoder_dtype == "float32"
                    else f"/{args.token_encoder_dtype}")
                if key in merge(out, lambda d: None)["runs"]:
                    continue
                method, settings = VARIANTS[variant]
                run = run_worker(__spec__.name, "probe", f"join:{variant}", size, seed,
                                 [*common, "--target", repr(target)])
                row = {"variant": variant, "method": method, "settings": settings,
                       "size": size, "token_encoder_dtype": run.get(
                           "token_encoder_dtype_resolved"),
                       "seed": seed, **summarize(run),
                       "curve": [{k: pt.get(k) for k in ("episodes", "newcomer_score",
                                                         "team_score", "old_agents_drift")}
                                 for pt in run["curve"]]}
                merge(out, lambda d, _k=key, _r=row: (d["runs"].__setitem__(_k, _r),
                                                       d.update(picks=picks(d),
                                                                pick_over_sizes=
                                                                pick_over_sizes(d))))
                print(f"[probe {key}] {json.dumps({k: row[k] for k in row if k != 'curve'})}",
                      flush=True)
    doc = merge(out, lambda d: None)
    plot(doc, out)
    plot_curves(doc, out)


if __name__ == "__main__":
    main()
