"""The baselines' tuned transfer: the levers the sweep picked, read from its results file.

Issue 30 asks for equal care: the baselines' transfer levers (the frozen phase's length, the
lr of the parts that train) are swept on the tuning seeds (`benchmarks.studies.join_probes
--variants sweep`, written to ``benchmarks/results/transfer_sweep.json``) and picked by one
rule for every method (`join_probes.pick_over_sizes`: every lever at 3g3r, each method's
three best there again at 8g8r, the one whose worse size is better). A ``<method>_tuned``
join run of the reproduction takes its settings from that pick, read here when the run
starts, so the rerun cannot drift from the sweep. The pick is recomputed from the file's
runs (not its stored picks), and only from a complete sweep: every variant of the method
on every tuning seed at 3g3r, and its finalists at 8g8r.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from benchmarks.lib import RESULTS

SWEEP_FILE = RESULTS / "transfer_sweep.json"
#: Its tuning seeds (never the report seeds 0/1/2).
TUNING_SEEDS = (10, 11)
#: ``<method>_tuned`` join method -> the sweep's method name.
TUNED = {"matd3_attention_tuned": "matd3_attention", "maac_tuned": "maac"}
CONTINUE = ("`python -m benchmarks.studies.join_probes --sizes 3g3r --seeds 10 11 "
            "--variants sweep --cap 1500 --out benchmarks/results/transfer_sweep.json`, then "
            "`python -m benchmarks.studies.join_probes --sizes 8g8r --seeds 10 11 "
            "--variants finalists --cap 1500 --out benchmarks/results/transfer_sweep.json`")


def tuned_transfer(method: str, path: Path | None = None) -> dict:
    """{"variant", "settings", "sweep_sha256"} of ``method``'s pick (a ``<method>_tuned``
    name) in ``path`` (default `SWEEP_FILE`); exits naming the commands that complete the
    sweep where it is incomplete."""
    from benchmarks.studies.join_probes import (
        SCALE_SIZE,
        SWEEP_SIZE,
        finalists,
        missing_sweep_runs,
        pick_over_sizes,
    )

    path = SWEEP_FILE if path is None else path

    if method not in TUNED:
        raise ValueError(f"{method!r} is not a tuned transfer; allowed: {sorted(TUNED)}")
    base = TUNED[method]
    if not path.exists():
        raise SystemExit(f"{method} needs the transfer sweep ({path}); run {CONTINUE}")
    raw = path.read_bytes()
    doc = json.loads(raw)
    missing = missing_sweep_runs(doc, base, TUNING_SEEDS)
    wanted = len(missing_sweep_runs({"runs": {}}, base, TUNING_SEEDS))
    if missing:
        raise SystemExit(f"{method} needs the complete transfer sweep of {base}; {path} lacks "
                         f"{len(missing)} of its {wanted} runs at {SWEEP_SIZE} (e.g. "
                         f"{missing[0][0]} seed {missing[0][1]}); run {CONTINUE}")
    have = {(r["variant"], r["seed"]) for r in doc["runs"].values() if r["size"] == SCALE_SIZE}
    missing = sorted({(v, s) for v in finalists(doc, base) for s in TUNING_SEEDS} - have)
    if missing:
        raise SystemExit(f"{method} needs its finalists at {SCALE_SIZE}; {path} lacks "
                         f"{len(missing)} (e.g. {missing[0][0]} seed {missing[0][1]}); "
                         f"run {CONTINUE}")
    # Levers compare only on one model per seed: a run continued on another machine starts
    # from a regenerated model that differs (docs/reproduction.md, rule 11).
    for seed in TUNING_SEEDS:
        models = {(r.get("pretrained_model") or {}).get("sha256") for r in doc["runs"].values()
                  if r["seed"] == seed and r.get("method") == base}
        if len(models) > 1:
            raise SystemExit(f"{method}: the sweep's {base} runs on seed {seed} started from "
                             f"{len(models)} different pretrained models ({path}); rerun them "
                             f"on one model (delete them from the file, then run {CONTINUE})")
    variant = pick_over_sizes(doc)[base]["pick"]
    # The settings as the 8g8r finalist ran them: where a setting only acts with many
    # newcomers (`join_probes.BASELINE_LR`), a 3g3r row from before it may lack it.
    settings = min((r for r in doc["runs"].values() if r["variant"] == variant),
                   key=lambda r: r["size"] != SCALE_SIZE)["settings"]
    return {"variant": variant, "settings": dict(settings),
            "sweep_sha256": hashlib.sha256(raw).hexdigest()}
