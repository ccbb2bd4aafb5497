"""Reproduce the paper's experiments against fixed, absolute targets (docs/reproduction.md).

    python -m benchmarks.reproduction.reproduce fig4a_3g3r         # one experiment
    python -m benchmarks.reproduction.reproduce --all              # every experiment, in order
    python -m benchmarks.reproduction.reproduce --summarize-only   # tables, verdicts, PNGs

Needs the 2g2r models (`python -m benchmarks.reproduction.pretrain_2g2r --algo A --seeds
...`: RoMA for every join, MATD3Attention / MAAC for their transfer runs, RoMANoEmbedding /
RoMANoEnsembleHeads for Fig. 6); it names the missing command otherwise.

Rules (the issue's, written out in docs/reproduction.md):
* joins are judged on the **newcomer score**; the target is 0.9 × the seed's old-agent
  level (its pretrained RoMA model, green_0 and red_0 switched, before the join), fixed per
  seed for every method; the leave on the team score at 2g1r, target 0.9 × the seed's
  team score at 2g2r before the leave;
* every method runs to its target (confirmed on other seeds) or to its cap: RoMA's own
  methods to ``--roma-cap``; the others to 10× the episodes that the seed's slowest RoMA
  method needed, and never less than ``--min-cap``; a capped figure is a lower bound;
* a crossing counts only if it holds (issue 51, `benchmarks.lib.hold_rule`): every point
  from it to ``--hold-after-join`` (1200) episodes after the join or ``--hold-episodes``
  (200) after it, whichever is later, >= 0.9 × the target, the last >= the target; every
  run trains to at least 1200; a file holds runs of one hold rule only;
* evaluation every ``--eval-every`` (≤ 50) episodes, greedy, fixed seeds;
* each finished run is written to ``benchmarks/results/reproduction.json`` at once; a run
  that is there is not run again (a stopped command continues where it ended).

Runs go in ``--parallel`` processes (one torch thread, one Ray CPU each).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchmarks.lib import REPO, RESULTS
from benchmarks.lib.hold_rule import AFTER_JOIN, HOLD_RULE
from benchmarks.lib.markdown import has_block, replace_block
from benchmarks.lib.metadata import base_metadata, git_info
from benchmarks.lib.models import TOKEN_ENCODER_DTYPES
from benchmarks.lib.workers import (
    add_worker_args,
    init_worker,
    run_worker,
    set_env_defaults,
    stop_workers,
)
from benchmarks.reproduction.reproduce_report import finish, markdown
from benchmarks.reproduction.run_checkpoint import INFLIGHT, STOPPED_RC, run_key
from benchmarks.reproduction.tuned_transfer import TUNED

OUT = RESULTS / "reproduction.json"
DOCS_BLOCK = "reproduction"           # the marker name of the tables in docs/reproduction.md

#: experiment -> what it runs. "roma": RoMA's methods (they set the cap); "others": the
#: methods held to the cap; "sizes": the team sizes after the change. The baselines run
#: twice: as the paper has them (a 1000-episode frozen phase; the paper's verdicts use
#: these) and with the levers the sweep on the tuning seeds picked ("_tuned"; issue 30's
#: targets use these).
EXPERIMENTS = {
    "fig4a_3g3r": {"kind": "join", "sizes": ["3g3r"],
                   "roma": ["few_shot", "few_shot_fine_tune"],
                   "others": ["matd3_attention_tuned", "maac_tuned", "matd3_attention",
                              "maac", "scratch"]},
    "fig4a_4g4r": {"kind": "join", "sizes": ["4g4r"],
                   "roma": ["few_shot", "few_shot_fine_tune"],
                   "others": ["matd3_attention_tuned", "maac_tuned", "matd3_attention",
                              "maac", "scratch"]},
    "fig4b": {"kind": "leave", "sizes": ["2g1r"], "roma": ["roma"], "others": ["scratch"]},
    "fig5": {"kind": "join", "sizes": ["5g5r", "6g6r", "7g7r", "8g8r"],
             "roma": ["few_shot"],
             # the paper's Fig. 5 has MATD3 + Attention only; MAAC's tuned transfer runs too,
             # since issue 30's targets compare Few-Shot with each tuned baseline at every size
             "others": ["matd3_attention_tuned", "matd3_attention", "maac_tuned"]},
    "fig6": {"kind": "join", "sizes": ["3g3r", "4g4r"], "roma": ["few_shot"],
             "others": ["no_embedding", "no_ensemble_heads"]},
    # Table I: Predator-Prey 3v1 -> +1, +2, +3 predators; "ours" and "scratch" train side by
    # side to the last stage, then play each other ("cross", both ways round).
    "table1": {"kind": "pp", "sizes": ["4v1", "5v1", "6v1"], "roma": ["ours"],
               "others": ["scratch"]},
    # Fig. 7 is read off the Few-Shot runs of Fig. 4a (their selectors after few-shot).
    "fig7": {"kind": "derived", "from": ["fig4a_3g3r", "fig4a_4g4r"]},
}


# ---------------------------------------------------------------------------- caps
def cap_for_others(entry: dict, size: str, seed: int, args) -> int | None:
    """≥ 10× the episodes that the seed's slowest RoMA method needed at ``size`` (a capped
    RoMA run counts with its cap), never below ``--min-cap``, rounded up to whole
    evaluation intervals; None while the seed's RoMA runs are missing. Per seed, so that
    every seed's ratio can show at least 10×."""
    spec = EXPERIMENTS[entry["name"]]
    needed = []
    for m in spec["roma"]:
        run = entry["runs"].get(size, {}).get(m, {}).get(str(seed))
        if run is None:
            return None
        needed.append(run["episodes_to_target"] if run["episodes_to_target"] is not None
                      else run["cap"])
    cap = max(10 * max(max(needed), args.eval_every), args.min_cap)
    return int(math.ceil(cap / args.eval_every) * args.eval_every)


def stopped_run_key(kind, method, size, seed, target, cap, args) -> str:
    """The checkpoint name the worker saved under: a join run's carries its settings."""
    from benchmarks.reproduction.reproduce_runs import join_run_key

    if kind == "join":
        return join_run_key(method, size, seed, target, cap, args)
    return run_key(kind, method, size, seed, target, cap)


def same_run_elsewhere(doc, name, size, method, seed) -> dict | None:
    """The same join run (size, method, seed, RoMA's cap) done for another experiment
    (Fig. 6's Few-Shot is Fig. 4a's): reused, not run twice."""
    for other, entry in doc["experiments"].items():
        run = entry.get("runs", {}).get(size, {}).get(method, {}).get(str(seed))
        if other != name and run and not run.get("same_as") \
                and EXPERIMENTS[other]["kind"] == "join" \
                and method in EXPERIMENTS[other]["roma"] and method in EXPERIMENTS[name]["roma"]:
            return {**run, "same_as": f"{other}/{method}"}
    return None


def transfer_twin(method: str, join_setting) -> str | None:
    """A tuned baseline's paper-faithful method (and the reverse) where the sweep picked
    the paper's own transfer (a 1000-episode phase at the default lr): the same model,
    seed and settings, so the same run. None for any other method or pick."""
    from benchmarks.reproduction.reproduce_runs import JOIN_METHODS, join_settings
    from benchmarks.reproduction.tuned_transfer import tuned_transfer

    other = {**TUNED, **{v: k for k, v in TUNED.items()}}.get(method)
    if other is None:
        return None
    tuned = method if method in TUNED else other

    def settings(m, extra):
        return {**JOIN_METHODS[m][1], **extra, **join_settings(m, join_setting)}

    same = settings(tuned, tuned_transfer(tuned)["settings"]) == settings(TUNED[tuned], {})
    return other if same else None


def same_transfer_run(entry, size, method, seed, join_setting) -> dict | None:
    """The `transfer_twin`'s run, where it is in: whichever of the two ran first is the
    other's too, not run twice."""
    other = transfer_twin(method, join_setting)
    run = None if other is None else entry["runs"].get(size, {}).get(other, {}).get(str(seed))
    if run is None or run.get("same_as"):
        return None
    return {**run, "same_as": other}


# ---------------------------------------------------------------------------- worker
def worker(args):
    from benchmarks.reproduction.reproduce_runs import (
        join_run,
        leave_run,
        old_agent_level,
        pp_cross,
        pp_run,
    )

    init_worker()
    code = git_info()         # the code this process loaded, not what the checkout is later
    kind, method = args.worker.split(":")
    if kind == "pp":
        out = pp_run(method, args.worker_size, args.worker_seed, args.pp_stages, args)
    elif kind == "cross":
        out = pp_cross(args.worker_size, args.worker_seed, args.pp_stages, args)
    elif kind == "level":
        out = old_agent_level(args.worker_seed, args)
    elif kind == "leave":
        out = leave_run(method, args.worker_seed, args.target, args.cap, args)
    else:
        out = join_run(method, args.worker_size, args.worker_seed, args.target, args.cap, args)
    out["git"] = code                            # the code each run measured
    Path(args.out).write_text(json.dumps(out))


# ---------------------------------------------------------------------------- driver
class Driver:
    """Runs an experiment's missing runs and keeps the JSON up to date."""

    def __init__(self, args, path: Path):
        self.args, self.path, self.lock = args, path, threading.RLock()
        self.stopping = False
        self.doc = json.loads(path.read_text()) if path.exists() else {}
        self.doc.setdefault("targets", {})
        self.doc.setdefault("experiments", {})
        self.common = [str(x) for x in (
            "--eval-every", args.eval_every, "--eval-episodes", args.eval_episodes,
            "--confirm-episodes", args.confirm_episodes, "--num-envs", args.num_envs,
            "--hold-episodes", args.hold_episodes,
            "--hold-after-join", getattr(args, "hold_after_join", AFTER_JOIN),
            "--token-encoder-dtype", getattr(args, "token_encoder_dtype", "float32"),
            "--leave-min-episodes", args.leave_min_episodes,
            "--checkpoint-minutes", args.checkpoint_minutes,
            "--pp-stages", *args.pp_stages,
            *(x for item in args.join_setting or () for x in ("--join-setting", item)))]
        self.settings = {k: getattr(args, k) for k in (
            "eval_every", "eval_episodes", "confirm_episodes", "hold_episodes", "num_envs",
            "roma_cap", "join_setting",
            "min_cap", "leave_min_episodes", "pp_stages")}
        self.settings.update(token_encoder_dtype=getattr(args, "token_encoder_dtype",
                                                         "float32"),
                             hold_rule=HOLD_RULE,
                             hold_after_join=getattr(args, "hold_after_join", AFTER_JOIN))
        old = self.doc.get("settings")
        if old and old.get("hold_rule") != HOLD_RULE:
            raise SystemExit(f"{path} holds runs measured under another hold rule "
                             f"({old.get('hold_rule') or 'before issue 51'}), not "
                             f"{HOLD_RULE} (docs/reproduction.md rule 3); write issue 51's "
                             "runs to another --out, e.g. "
                             "benchmarks/results/reproduction_hold.json")
        compared = ("eval_every", "eval_episodes", "confirm_episodes", "join_setting",
                    "hold_rule", "hold_after_join", "hold_episodes")
        if old and {k: old.get(k) or None for k in compared} != \
                {k: self.settings[k] or None for k in compared}:
            raise SystemExit(f"{path} holds runs measured with other settings ({old}); "
                             "use another --out")
        self.doc["settings"] = self.settings

    def save(self):
        """Writes the JSON (whole, then renamed: a kill never leaves half a file). Runs
        finish in pool threads: every change to ``doc`` and every save holds the lock."""
        with self.lock:
            tmp = self.path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(self.doc, indent=1))
            tmp.replace(self.path)

    def stop(self, signum=None, frame=None):
        """SIGTERM to the driver (a session's end): start no more runs and pass the stop on
        to the running workers, which save their runs; each goes into the ``stopped``
        record, and the same command continues it. Without this, a SIGTERM that reached
        the driver too (``pkill -f``) killed it before it could record them."""
        if not self.stopping:
            print(f"stopping: {stop_workers()} running run(s) save themselves; the same "
                  "command continues them", flush=True)
        self.stopping = True

    def pool_map(self, fn, jobs):
        with ThreadPoolExecutor(self.args.parallel) as pool:
            list(pool.map(fn, jobs))

    def run(self, kind, method, seed, size=None, target=None, cap=None) -> dict:
        extra = ["--target", repr(target), "--cap", str(cap)] if target is not None else []
        return run_worker(__spec__.name, "reproduce", f"{kind}:{method}", size, seed,
                          self.common + extra)

    def targets(self):
        """Per seed: the old-agent level of its pretrained RoMA model (join targets)."""
        todo = [s for s in self.args.seeds if str(s) not in self.doc["targets"]]

        def one(seed):
            level = self.run("level", "old", seed)
            with self.lock:
                self.doc["targets"][str(seed)] = {
                    "old_agent_level": level["eval"]["newcomer_score"],
                    "old_agent_level_confirm_seeds": level["confirm_seeds"]["newcomer_score"],
                    "join_target": 0.9 * level["eval"]["newcomer_score"],
                    "team_score_2g2r": level["eval"]["team_score"],
                    "leave_target": 0.9 * level["eval"]["team_score"], "measures": level}
                self.save()
        self.pool_map(one, todo)

    def jobs(self, name, stage) -> list[tuple]:
        """(name, size, method, seed, cap) of the runs of ``stage`` ("roma" or "others")
        that ``name`` still misses."""
        spec = EXPERIMENTS[name]
        entry = self.doc["experiments"].setdefault(name, {"name": name, "runs": {}})
        entry.update({"seeds": sorted(set(entry.get("seeds", [])) | set(self.args.seeds)),
                      "spec": spec})
        if spec["kind"] == "derived":
            return []
        if spec["kind"] == "pp":
            return [(name, size, method, seed, None) for size in spec["sizes"]
                    for method in spec[stage] for seed in self.args.seeds
                    if str(seed) not in entry["runs"].get(size, {}).get(method, {})]
        jobs = []
        for size in spec["sizes"]:
            for seed in self.args.seeds:
                cap = self.args.roma_cap if stage == "roma" else \
                    cap_for_others(entry, size, seed, self.args)
                if cap is None:
                    print(f"[{name}] {size} seed {seed}: RoMA runs missing, the others' cap "
                          "is not known yet", flush=True)
                    continue
                caps = entry.setdefault("caps", {}).setdefault(size, {})
                if not isinstance(caps.get(stage), dict):       # v1 of this file: one cap
                    caps[stage] = {}
                caps[stage][str(seed)] = cap
                jobs += [(name, size, method, seed, cap) for method in spec[stage]
                         if str(seed) not in entry["runs"].get(size, {}).get(method, {})
                         and self.wanted(method)]
        return jobs

    def wanted(self, method: str) -> bool:
        """``--methods``: only those methods run now (e.g. everything but the tuned
        baselines while their sweep is still running); the rest stay to run."""
        return not getattr(self.args, "methods", None) or method in self.args.methods

    def one(self, job):
        if self.stopping:
            return
        name, size, method, seed, cap = job
        entry = self.doc["experiments"][name]
        with self.lock:
            runs = entry["runs"].setdefault(size, {}).setdefault(method, {})
            same = None
            if EXPERIMENTS[name]["kind"] == "join":
                same = same_run_elsewhere(self.doc, name, size, method, seed) or \
                    same_transfer_run(entry, size, method, seed, self.args.join_setting)
        if same:
            result = same
        elif EXPERIMENTS[name]["kind"] == "pp":
            kind, what = method.split(":") if ":" in method else ("pp", method)
            result = self.run(kind, what, seed, size)
        else:
            targets = self.doc["targets"][str(seed)]
            kind = "leave" if EXPERIMENTS[name]["kind"] == "leave" else "join"
            try:
                result = self.run(kind, method, seed, size,
                                  targets[f"{kind}_target"], cap)
            except subprocess.CalledProcessError as e:
                if e.returncode != STOPPED_RC and self.stopping:  # stopped before it could
                    print(f"[{name}] {size} {method} seed {seed}: stopped (exit "   # save
                          f"{e.returncode}) before it saved; it starts again", flush=True)
                    return
                if e.returncode != STOPPED_RC:
                    raise
                print(f"[{name}] {size} {method} seed {seed}: stopped and saved; the same "
                      "command continues it", flush=True)
                self.record_stopped(entry, size, method, seed, cap, stopped_run_key(
                    kind, method, size, seed, targets[f"{kind}_target"], cap, self.args))
                return
        with self.lock:
            runs[str(seed)] = result if same else {**result,
                                                   "command": self.doc.get("command")}
            entry.get("stopped", {}).get(size, {}).get(method, {}).pop(str(seed), None)
            self.save()

    def record_stopped(self, entry, size, method, seed, cap, key):
        """A run stopped before its target or cap (the session ended) goes into the
        experiment's ``stopped`` record, not its ``runs``: it is still to run, and its
        episodes so far are a lower bound set by the stop, not by the rule. The record is
        read from the run's checkpoint (`run_checkpoint.py`), which a fresh checkout lacks;
        the record is what survives."""
        loop_file = INFLIGHT / key / "loop.json"
        if not loop_file.exists():
            return
        loop = json.loads(loop_file.read_text())
        with self.lock:
            entry.setdefault("stopped", {}).setdefault(size, {}).setdefault(method, {})[
                str(seed)] = {
                "episodes": loop["done"], "train_seconds": round(loop["train_seconds"], 1),
                "wall_seconds": round(loop["seconds"], 1), "cap": cap,
                "curve": loop["curve"], "reached": loop["reached"],
                "resumed_at_episodes": loop["resumed_at"],
                "stopped_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                "command": self.doc.get("command")}
            self.save()

    def experiments(self, names):
        """The targets, then every RoMA run of ``names`` (Few-Shot before Few-Shot +
        Fine-Tune, which may be its run), then the others (their cap needs RoMA's), the
        smallest cap first: a session that ends mid-experiment has the most runs in, and a
        seed whose RoMA run was capped (no ratio; cap 10× that cap) runs last."""
        if any(EXPERIMENTS[n]["kind"] in ("join", "leave") for n in names):
            self.targets()
        for stage in ("roma", "others"):
            jobs = [j for n in names for j in self.jobs(n, stage)]
            jobs.sort(key=lambda job: job[4] or 0)          # stable: Table I's keep order
            # A tuned baseline whose twin is its paper-faithful run waits for it (run in
            # parallel, the two would run the same run twice).
            later = [j for j in jobs if j[2] == "few_shot_fine_tune" or (
                j[2] in TUNED and transfer_twin(j[2], self.args.join_setting))]
            self.pool_map(self.one, [j for j in jobs if j not in later])
            self.pool_map(self.one, later)
            self.save()
        self.pool_map(self.one, [j for n in names for j in self.cross_jobs(n)])
        self.save()

    def cross_jobs(self, name) -> list[tuple]:
        """Table I's cross-play, for every size and seed whose two runs are in."""
        spec, entry = EXPERIMENTS[name], self.doc["experiments"].get(name, {})
        if spec["kind"] != "pp":
            return []
        return [(name, size, "cross:table1", seed, None) for size in spec["sizes"]
                for seed in self.args.seeds
                if all(str(seed) in entry["runs"].get(size, {}).get(m, {})
                       for m in spec["roma"] + spec["others"])
                and str(seed) not in entry["runs"][size].get("cross:table1", {})]


def write_docs(path: Path, tables: str) -> None:
    """The tables between the file's ``reproduction`` markers (`benchmarks.results_doc`
    checks that they stay what the JSON gives)."""
    if path.resolve() == (REPO / "docs" / "reproduction.md").resolve():
        raise SystemExit(f"{path} shows every results file at once (each experiment from "
                         "the newest file where it is complete, `current.py`); regenerate "
                         "it with `python -m benchmarks.results_doc`, not --docs")
    text = path.read_text()
    if not has_block(text, DOCS_BLOCK):
        raise SystemExit(f"{path} has no <!-- generated: {DOCS_BLOCK} --> ... <!-- /generated: "
                         f"{DOCS_BLOCK} --> lines to put the tables between")
    path.write_text(replace_block(text, DOCS_BLOCK, tables))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("experiments", nargs="*", metavar="EXPERIMENT",
                   help=f"one or more of {', '.join(EXPERIMENTS)}")
    p.add_argument("--all", action="store_true", help="every experiment, in order")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-every", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=200,
                   help="greedy episodes per evaluation point, on the fixed seeds the "
                        "old-agent level is measured on (40 before issue 30: too few to "
                        "tell a score at the target's edge, docs/reproduction.md rule 3)")
    p.add_argument("--confirm-episodes", type=int, default=200,
                   help="episodes (other fixed seeds) that confirm a crossing; also the "
                        "final measure and the old-agent level")
    p.add_argument("--hold-episodes", type=int, default=200,
                   help="the hold window runs at least this long after the first "
                        "confirmed crossing (docs/reproduction.md rule 3)")
    p.add_argument("--hold-after-join", type=int, default=AFTER_JOIN,
                   help="... and at least this long after the join (or the start, the "
                        "leave): every run trains to it, and the crossing counts only if "
                        "every point of the window is >= 0.9 x the target and its last "
                        ">= the target (issue 51)")
    p.add_argument("--join-setting", action="append", metavar="[METHOD:]KEY=VALUE",
                   help="a dynamic_agents setting on top of a join method's (repeatable; "
                        "without METHOD: every join method but scratch, which has no "
                        "join), e.g. "
                        "few_shot:newcomer_embedding_bound=old_agents_range or "
                        "matd3_attention:few_shot_episodes=250; runs with other join "
                        "settings go to another --out")
    p.add_argument("--roma-cap", type=int, default=3000,
                   help="cap of RoMA's own methods (their figure is a lower bound there)")
    p.add_argument("--min-cap", type=int, default=2000,
                   help="least cap of the other methods (scratch's ε schedule ends by half)")
    p.add_argument("--leave-min-episodes", type=int, default=500,
                   help="RoMA's leave run trains at least this long (its curve)")
    p.add_argument("--pp-stages", type=int, nargs="+", default=[200, 1000, 2000],
                   help="Table I's training stages, in episodes after the join (the "
                        "paper's 10k / 50k / 100k, scaled by our pretraining: 6000 vs 300k "
                        "episodes gives 200 / 1000 / 2000)")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--token-encoder-dtype", default="float32", choices=TOKEN_ENCODER_DTYPES,
                   help="the join runs' token encoders (MAAC has none; the targets are "
                        "always measured in float32)")
    p.add_argument("--checkpoint-minutes", type=float, default=30,
                   help="a join run saves itself this often (and on SIGTERM) and a later "
                        "command continues it (benchmarks/reproduction/run_checkpoint.py); "
                        "0: only on "
                        "SIGTERM")
    p.add_argument("--methods", nargs="+", metavar="METHOD",
                   help="run only these methods' runs now (the others stay to run; a "
                        "baseline's cap still needs the seed's RoMA runs)")
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--summarize-only", action="store_true")
    p.add_argument("--markdown", action="store_true",
                   help="with --summarize-only: also print the tables as markdown")
    p.add_argument("--docs", metavar="FILE.md",
                   help="with --summarize-only: put this file's markdown tables into "
                        "FILE.md, between its <!-- generated: reproduction --> markers "
                        "(not docs/reproduction.md: `python -m benchmarks.results_doc` "
                        "writes that one from every results file)")
    add_worker_args(p)
    p.add_argument("--target", type=float, help=argparse.SUPPRESS)
    p.add_argument("--cap", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    from benchmarks.reproduction.reproduce_runs import parse_join_settings

    try:
        parse_join_settings(args.join_setting)
    except ValueError as e:
        p.error(str(e))
    set_env_defaults()
    if args.worker:
        return worker(args)
    if args.eval_every > 50:
        p.error(f"--eval-every is {args.eval_every}; the rules allow at most 50")
    unknown = [n for n in args.experiments if n not in EXPERIMENTS]
    if unknown:
        p.error(f"experiment(s) {unknown} unknown; allowed: {', '.join(EXPERIMENTS)}")
    known = sorted({m for spec in EXPERIMENTS.values() for stage in ("roma", "others")
                    for m in spec.get(stage, [])})
    bad = [m for m in args.methods or [] if m not in known]
    if bad:
        p.error(f"--methods {bad} unknown; allowed: {', '.join(known)}")
    path = Path(args.out)
    if args.summarize_only:
        doc = json.loads(path.read_text())
        finish(doc, EXPERIMENTS, path)
        if args.docs:
            write_docs(Path(args.docs), markdown(doc))
        return print("\n" + markdown(doc)) if args.markdown else None
    names = list(EXPERIMENTS) if args.all else args.experiments
    if not names:
        p.error(f"name an experiment ({', '.join(EXPERIMENTS)}) or pass --all")
    driver = Driver(args, path)
    signal.signal(signal.SIGTERM, driver.stop)
    driver.doc.update(base_metadata())
    driver.experiments(names)
    finish(driver.doc, EXPERIMENTS, path)
    if driver.stopping:
        raise SystemExit(STOPPED_RC)


if __name__ == "__main__":
    main()
