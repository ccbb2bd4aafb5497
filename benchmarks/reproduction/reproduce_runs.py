"""One run of a reproduction experiment — what `reproduce.py` starts in a worker process.

A **join run** (Fig. 4a, 5, 6) starts from a seed's 2g2r model of the method's kind, adds
the newcomers and trains on; scratch trains a fresh RoMA model at the new size. A **leave
run** (Fig. 4b) removes red_1 from the 2g2r model, or trains a fresh 2g1r model.

Every run, every ``eval_every`` episodes, plays ``eval_episodes`` greedy episodes on fixed
seeds (`EVAL_SEED` …) and records the newcomer score and the team score. When a point
reaches the target it is confirmed by ``confirm_episodes`` more episodes on other fixed
seeds (`CONFIRM_SEED` …) at the same weights: the run's first confirmed crossing. The run
trains to the end of issue 51's window (`benchmarks.lib.hold_rule.window_end`: 1200
episodes after the join, 200 after the crossing, or ``min_episodes``, whichever is latest;
without a crossing its cap, and never less than 1200) and measures its final figure on the
confirming seeds. It **reaches** the target only if the crossing holds over that window
(`benchmarks.lib.hold_rule.judge_hold`: every point >= 0.9 x the target, the last point
and the final figure >= the target): then its "episodes to target" is the crossing; a
crossing that does not hold counts as capped (``crossed_at`` keeps it, ``hold_failure``
says why).

A join run from a pretrained model fixes the newcomer score's references (R_rand,
R_scripted) at the join, before any training (`Measure.fix_references`), and every point
reports the old agents' drift against them. Scratch keeps per-point references: its old
agents are trained by the run itself, there is no join state to fix them to.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import time

import numpy as np

from benchmarks.lib.evaluation import (
    CONFIRM_SEED,
    EPISODE_STEPS,
    EVAL_SEED,
    Measure,
    fh_config,
    team_sizes,
)
from benchmarks.lib.hold_rule import (
    AFTER_CROSSING,
    AFTER_JOIN,
    FLOOR,
    HOLD_RULE,
    judge_hold,
    search_split,
    window_end,
)
from benchmarks.lib.metadata import git_info
from benchmarks.lib.models import (
    FH_2G2R,
    PP_3V1,
    PRETRAINED,
    dtype_training,
    model_config,
    model_file,
    pretrained,
)
from benchmarks.lib.probes import frozen_digest, selectors
from benchmarks.reproduction.run_checkpoint import STOPPED_RC, RunCheckpoint, run_key
from benchmarks.reproduction.tuned_transfer import TUNED, tuned_transfer

FINE_TUNE_AFTER = 1000                  # paper: few-shot for 1k episodes, then fine-tune
SCRATCH_EXPLORATION_STEPS = 50_000      # RoMAConfig's default ε schedule: 2000 episodes

#: join method -> the pretrained model it starts from (`benchmarks.lib.models.MODELS`; None: a
#: fresh model at the new size) and its `dynamic_agents` settings. "few_shot": the old
#: weights stay frozen for the whole run (its budget is set to the run's cap).
JOIN_METHODS = {
    "few_shot": ("RoMA", {"adaptation_mode": "few_shot"}),
    "few_shot_fine_tune": ("RoMA", {"adaptation_mode": "few_shot_fine_tune",
                                    "few_shot_episodes": FINE_TUNE_AFTER}),
    # The paper's transfer variant of the baselines (VI.C.1): new encoders for every agent,
    # the shared attention and the old heads reused and frozen, then everything trains.
    "matd3_attention": ("MATD3Attention", {"adaptation_mode": "few_shot_fine_tune",
                                           "few_shot_episodes": FINE_TUNE_AFTER}),
    "maac": ("MAAC", {"adaptation_mode": "few_shot_fine_tune",
                      "few_shot_episodes": FINE_TUNE_AFTER}),
    # The same transfer with the levers the sweep on the tuning seeds picked (issue 30's
    # equal care; `tuned_transfer.py`): the phase's length and the lr of what trains in it.
    "matd3_attention_tuned": ("MATD3Attention", {"adaptation_mode": "few_shot_fine_tune",
                                                 "few_shot_episodes": FINE_TUNE_AFTER}),
    "maac_tuned": ("MAAC", {"adaptation_mode": "few_shot_fine_tune",
                            "few_shot_episodes": FINE_TUNE_AFTER}),
    # Fig. 6: only the independent parts train (the paper's protocol), like few_shot.
    "no_embedding": ("RoMANoEmbedding", {"adaptation_mode": "few_shot"}),
    "no_ensemble_heads": ("RoMANoEnsembleHeads", {"adaptation_mode": "few_shot"}),
    "scratch": (None, {}),
}
LEAVE_METHODS = ("roma", "scratch")


def parse_join_settings(items) -> dict:
    """``--join-setting [METHOD:]KEY=VALUE`` (repeatable) → {method or "*": {key: value}}:
    `dynamic_agents` settings on top of `JOIN_METHODS` for one join method or all of them
    (the levers the issue-30 sweeps turn). VALUE is JSON where it parses (1e-2, null,
    true), else a string."""
    from rllib_roma.algorithms.roma.roma_settings import DYNAMIC_AGENTS_SETTINGS

    names = sorted(setting.name for setting in DYNAMIC_AGENTS_SETTINGS)
    out: dict = {}
    for item in items or ():
        target, sep, value = item.partition("=")
        method, _, key = target.rpartition(":")
        if not sep or not key:
            raise ValueError(f"--join-setting {item!r} is not allowed; use KEY=VALUE or "
                             "METHOD:KEY=VALUE, e.g. few_shot:few_shot_lr=3e-3")
        if method == "scratch":
            raise ValueError(f"--join-setting {item!r} is not allowed: scratch has no join "
                             "(a fresh model at the new size, RoMAConfig's defaults)")
        if method and method not in JOIN_METHODS:
            raise ValueError(f"--join-setting {item!r}: method {method!r} is not one of "
                             f"{sorted(JOIN_METHODS)}")
        if key not in names:
            raise ValueError(f"--join-setting {item!r}: {key!r} is not a dynamic_agents "
                             f"setting; allowed: {', '.join(names)}")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(method or "*", {})[key] = parsed
    return out


def join_settings(method: str, items) -> dict:
    """The overrides ``items`` (`parse_join_settings`) give ``method``: all, then its own;
    none for scratch, which has no join."""
    parsed = parse_join_settings(items)
    if method == "scratch":
        return {}
    return {**parsed.get("*", {}), **parsed.get(method, {})}


# ---------------------------------------------------------------------------- building
def scratch(size: str, seed: int, num_envs: int, cap: int):
    """A fresh RoMA model at ``size`` with RoMAConfig's defaults, as a user would train
    it; its ε schedule ends by half its budget (the default 2000 episodes, or less)."""
    from rllib_roma import RoMAConfig

    steps = min(SCRATCH_EXPLORATION_STEPS, cap * EPISODE_STEPS // 2)
    return (RoMAConfig().environment("finding_home", env_config=fh_config(size))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
            .training(exploration_timesteps=steps, checkpoint_replay=True)
            .debugging(seed=seed)).build_algo()


def newcomers_of(algo) -> list[str]:
    """The agents beyond the 2g2r team (for scratch: the same slots, trained from zero)."""
    return [a for a in algo.dynamic_agents.members
            if int(a.rsplit("_", 1)[1]) >= FH_2G2R["num_green"]]


def run_to_target(algo, measure, key: str, target: float, cap: int, args, label: str,
                  min_episodes: int = 0, checkpoint: RunCheckpoint | None = None,
                  loop: dict | None = None, hold_episodes: int = 0,
                  hold_after_join: int = 0, hold_floor: float = FLOOR) -> dict:
    """Trains, evaluating every ``eval_every`` episodes, to the end of the hold window
    (`window_end`: ``hold_after_join`` after the start, ``hold_episodes`` after a confirmed
    crossing — past ``cap`` if the crossing came late — or ``min_episodes``, whichever is
    latest; without a crossing, ``cap``), then judges the run with `judge_hold` (issue 51's
    rule, one function for every method). The reproduction's runs pass the rule's window
    (`hold_args`: 1200 after the join, 200 after the crossing); a bare call's window is its
    crossing + ``hold_episodes``. Crossings count only at or before ``cap``. ``loop``: the
    state of a stopped run to continue (`run_checkpoint.py`; or only the caller's own
    keys, kept with it), saved with the algorithm on SIGTERM and every
    ``--checkpoint-minutes``; a stopped run saved under another hold rule is refused."""
    given = loop or {}
    if given.get("curve") and given.get("hold_rule") != HOLD_RULE:
        raise ValueError(f"[{label}] the stopped run was saved under hold rule "
                         f"{given.get('hold_rule') or 'before issue 51'}, not {HOLD_RULE}: "
                         "its curve is not judged by a mix of rules; remove its checkpoint "
                         "and run it again")
    loop = {"start": algo.dynamic_agents.episodes, "curve": [], "reached": None,
            "at_target": None, "train_seconds": 0.0, "seconds": 0.0, "next_eval": 0,
            "resumed_at": [], "hold_rule": HOLD_RULE, **given}
    window = {"after_join": hold_after_join, "after_crossing": hold_episodes,
              "min_episodes": min_episodes, "cap": cap}
    # The code of each stretch: the start's, then each resume's (a run-checkpoint key
    # names no code version; None: a checkpoint saved before stretches were recorded).
    code = git_info()
    if loop["curve"]:
        loop["resumed_at"].append(algo.dynamic_agents.episodes - loop["start"])
        loop["code"] = [*loop.get("code", [None]), code]
    else:
        loop["code"] = [code]
    curve, t0 = loop["curve"], time.perf_counter() - loop["seconds"]
    while True:
        done = loop["done"] = algo.dynamic_agents.episodes - loop["start"]
        if done >= loop["next_eval"]:
            point = {"episodes": done, **measure(args.eval_episodes, EVAL_SEED),
                     "phase": algo.dynamic_agents.phase,
                     "train_seconds": round(loop["train_seconds"], 1),
                     "seconds": round(time.perf_counter() - t0, 1)}
            # The cap bounds where a crossing may come; its hold is checked in full even
            # past the cap (a crossing at the cap would otherwise count unchecked).
            if loop["reached"] is None and done <= cap and point[key] >= target:
                confirm = measure(args.confirm_episodes, CONFIRM_SEED)
                point["confirm"] = {k: confirm[k] for k in (key, "team_score")}
                if confirm[key] >= target:
                    loop["reached"], loop["at_target"] = done, {**point, "measure": confirm}
            curve.append(point)
            print(f"[{label}] episodes {done:5d} {point['phase']:10s} {key} {point[key]:6.3f}"
                  f" (target {target:.3f}) team score {point['team_score']:6.3f}"
                  + (f" confirmed {point['confirm'][key]:.3f}" if "confirm" in point else ""),
                  flush=True)
            loop["next_eval"] += args.eval_every
            if done >= window_end(loop["reached"], **window):
                break
        if checkpoint is not None and checkpoint.due():
            loop["seconds"] = time.perf_counter() - t0
            checkpoint.save(algo, loop)
            if checkpoint.stop.flag:
                raise SystemExit(STOPPED_RC)
        t = time.perf_counter()
        algo.train()
        loop["train_seconds"] += time.perf_counter() - t
    final = measure(args.confirm_episodes, CONFIRM_SEED)
    verdict = judge_hold(curve, key, target, final=final, floor=hold_floor, **window)
    if verdict["crossed_at"] != loop["reached"]:       # one rule: the loop's and the judge's
        raise RuntimeError(f"[{label}] crossing at {loop['reached']} in the loop, "
                           f"{verdict['crossed_at']} by judge_hold")
    reached = verdict["episodes_to_target"]
    at_target = next((p for p in curve if p["episodes"] == reached), None)
    return {"curve": curve, "target": target, "key": key, "cap": cap, **verdict,
            "hold_episodes": hold_episodes,
            "train_seconds_to_target": at_target["train_seconds"] if reached is not None
            else None,
            "seconds_to_target": at_target["seconds"] if reached is not None else None,
            "episodes": curve[-1]["episodes"], "train_seconds": round(loop["train_seconds"], 1),
            "wall_seconds": round(time.perf_counter() - t0, 1), "final": final,
            **({"resumed_at_episodes": loop["resumed_at"], "code_per_stretch": loop["code"]}
               if loop["resumed_at"] else {})}


def hold_args(args) -> dict:
    """The hold window the reproduction's runs take (issue 51, docs/reproduction.md rule
    3): ``--hold-after-join`` (1200) after the join or the start, ``--hold-episodes``
    (200) after the crossing."""
    return {"hold_after_join": getattr(args, "hold_after_join", AFTER_JOIN),
            "hold_episodes": getattr(args, "hold_episodes", AFTER_CROSSING)}


# ---------------------------------------------------------------------------- runs
def old_agent_level(seed: int, args) -> dict:
    """The seed's 2g2r RoMA model on the newcomer measure, with two of its own agents
    (green_0, red_0) switched: the level a newcomer should reach."""
    # float32 whatever the runs' dtype: a target is fixed before any method acts
    algo = pretrained("RoMA", seed, args.num_envs, {}, training=dtype_training("RoMA",
                                                                               "float32"))
    try:
        measure = Measure(algo, "2g2r", ["green_0", "red_0"])
        return {"eval": measure(args.confirm_episodes, EVAL_SEED),
                "confirm_seeds": measure(args.confirm_episodes, CONFIRM_SEED)}
    finally:
        algo.stop()


def module_states(algo) -> dict:
    """A copy of every module's weights on the (local) learner."""
    module = algo.learner_group._learner.module
    return {m: {k: v.clone() for k, v in module[m].state_dict().items()}
            for m in module.keys()}


def references_at_join(algo, size: str, newcomers, old_weights: dict, args) -> dict:
    """R_rand and R_scripted fixed at the join: the newcomers' tokens carry their start,
    and the old agents (and shared layers) are as they were *before* the join. For RoMA
    that is what they are at the join anyway (nothing old changes); the baselines'
    transfer re-initialises every agent's encoders at the join (`transfer_on_join.py`),
    and references measured with that broken team would let the team's recovery alone
    lift the newcomer score above 1."""
    module = algo.learner_group._learner.module
    now = module_states(algo)
    try:
        for m, state in old_weights.items():
            module[m].load_state_dict(state)
        return Measure(algo, size, newcomers).fix_references(
            (args.eval_episodes, EVAL_SEED), (args.confirm_episodes, CONFIRM_SEED))
    finally:
        for m, state in now.items():
            if m in old_weights:
                module[m].load_state_dict(state)


def fine_tune_episodes(algo, hold_episodes: int) -> int:
    """Episodes a join run trains at least: with ``adaptation_mode="few_shot_fine_tune"``,
    to the phase's end and ``hold_episodes`` past it, wherever it crossed, so the measure
    and the hold cover the method's whole schedule: the phase (8g8r tuning seed 11's
    newcomers reached at 100 and decayed to −1.21 by 952, `fine_tune_reveal.json`) and
    what its end does (everything trains; hidden embeddings are revealed). 0 with
    "few_shot": its phase is the run."""
    cfg = algo.config
    if cfg.adaptation_mode != "few_shot_fine_tune":
        return 0
    return cfg.few_shot_episodes + hold_episodes


def join_min_episodes(algo, model: str | None, args) -> int:
    """Episodes a join run trains at least, reached or not: ``--hold-after-join`` (1200;
    every method, Few-Shot and scratch included, issue 51), a fine-tuning phase's end + the
    hold (`fine_tune_episodes`) and ``--min-episodes`` (join_probes' diagnostics), whichever
    is latest. Scratch has no join, so no phase (its config's mode is only the default)."""
    hold = hold_args(args)
    return max(hold["hold_after_join"],
               0 if model is None else fine_tune_episodes(algo, hold["hold_episodes"]),
               getattr(args, "min_episodes", 0) or 0)


def join_overrides(method: str, args) -> dict:
    """The settings on top of the method's own: the sweep's pick, then --join-setting."""
    tuned = tuned_transfer(method) if method in TUNED else None
    return {**(tuned["settings"] if tuned else {}),
            **join_settings(method, getattr(args, "join_setting", None))}


def resolved_dtype(algo, model) -> str | None:
    """What the run's token encoders computed in ("auto" resolved on this CPU)."""
    if model == "MAAC":
        return None
    from rllib_roma.algorithms.roma.torch.precision import uses_bfloat16

    return "bfloat16" if uses_bfloat16(algo.config.token_encoder_dtype, "cpu") else "float32"


def run_dtype(args) -> str | None:
    """The join runs' ``token_encoder_dtype`` (``--token-encoder-dtype``; None: the
    config's default, as before the option)."""
    return getattr(args, "token_encoder_dtype", None)


def join_run_key(method: str, size: str, seed: int, target: float, cap: int, args) -> str:
    """The run's checkpoint name; the driver reads a stopped run's record under it. It
    names the hold rule and its window: a run stopped under another rule (or another
    window) is never continued and judged under this one."""
    hold = hold_args(args)
    key = run_key("join", method, size, seed, target, cap) + \
        f"_hold-{HOLD_RULE}-{hold['hold_after_join']}-{hold['hold_episodes']}"
    overrides = join_overrides(method, args)
    if run_dtype(args) not in (None, "float32"):   # a stopped run continues in its dtype
        key += f"_{run_dtype(args)}"
    if overrides:                          # a stopped run continues only with its settings
        key += "_" + hashlib.sha256(json.dumps(overrides, sort_keys=True).encode()) \
            .hexdigest()[:12]
    return key


def join_run(method: str, size: str, seed: int, target: float, cap: int, args) -> dict:
    model, dynamic = JOIN_METHODS[method]
    tuned = tuned_transfer(method) if method in TUNED else None
    overrides = join_overrides(method, args)
    dynamic = {**dynamic, **overrides}
    g, r = team_sizes(size)
    key = join_run_key(method, size, seed, target, cap, args)
    checkpoint = RunCheckpoint(key, args.checkpoint_minutes)
    if checkpoint.exists():
        algo, loop = checkpoint.load(algo_class(model))
        print(f"[{method} {size} seed {seed}] continues its stopped run at episode "
              f"{loop['done']}", flush=True)
    else:
        if model is None:
            algo = scratch(size, seed, args.num_envs, cap)
            before = None
        else:
            if dynamic.get("adaptation_mode") == "few_shot" \
                    and "few_shot_episodes" not in overrides:
                dynamic = {**dynamic, "few_shot_episodes": cap}
            algo = pretrained(model, seed, args.num_envs, dynamic,
                              training={"checkpoint_replay": True,
                                        **dtype_training(model, run_dtype(args))})
            before = frozen_digest(algo, ())
            old_weights = module_states(algo)
            algo.add_agents("green", g - FH_2G2R["num_green"])
            algo.add_agents("red", r - FH_2G2R["num_red"])
        loop = {"newcomers": newcomers_of(algo), "frozen_digest_before": before,
                "pretrained_model": None if model is None else model_file(model, seed)}
        if model is not None:                    # at the join, before any training
            loop["references"] = references_at_join(algo, size, loop["newcomers"],
                                                    old_weights, args)
    newcomers = loop["newcomers"]
    min_episodes = join_min_episodes(algo, model, args)
    try:
        out = run_to_target(algo, Measure(algo, size, newcomers, loop.get("references")),
                            "newcomer_score", target, cap, args,
                            f"{method} {size} seed {seed}", checkpoint=checkpoint, loop=loop,
                            min_episodes=min_episodes, **hold_args(args))
        out["min_episodes"] = min_episodes
        out["references"] = loop.get("references")
        out["newcomers"] = newcomers
        out["join_settings"] = overrides
        out["token_encoder_dtype"] = None if model == "MAAC" else \
            algo.config.token_encoder_dtype
        out["token_encoder_dtype_resolved"] = resolved_dtype(algo, model)
        if tuned:
            out["tuned_transfer"] = tuned
        if loop.get("pretrained_model"):
            out["pretrained_model"] = loop["pretrained_model"]
        # The roster's events (the start search's choices and returns, phase changes).
        out["events"] = json.loads(json.dumps(algo.dynamic_agents.events, default=str))
        # Episodes to target = the start search's + the learning after it (RoMA's runs).
        out.update(search_split(out["events"], out["episodes_to_target"]))
        if model is not None and model.startswith("RoMA"):
            out["selectors"] = selectors(algo)
        if dynamic.get("adaptation_mode") == "few_shot":
            out["frozen_bitwise_unchanged"] = \
                frozen_digest(algo, newcomers) == loop["frozen_digest_before"]
        checkpoint.remove()
        return out
    finally:
        algo.stop()


def algo_class(model: str | None):
    """The algorithm class of a join method's model (None: scratch, RoMA)."""
    from rllib_roma import RoMA

    return RoMA if model is None else model_config(model).algo_class


def leave_run(method: str, seed: int, target: float, cap: int, args) -> dict:
    if method == "roma":
        algo = pretrained("RoMA", seed, args.num_envs, {})
        algo.remove_agents(["red_1"], mid_episode=False)
        min_episodes = args.leave_min_episodes
    else:
        algo = scratch("2g1r", seed, args.num_envs, cap)
        min_episodes = 0
    try:
        # The same hold rule, its window counted from the leave (scratch: its start).
        return run_to_target(algo, Measure(algo, "2g1r"), "team_score", target,
                             cap, args, f"leave {method} seed {seed}", min_episodes,
                             **hold_args(args))
    finally:
        algo.stop()


# ---------------------------------------------------------------------------- Table I
def pp_config(size: str) -> dict:
    """"5v1" -> Predator-Prey with 5 predators and the 3v1 model's prey and obstacles."""
    m = re.fullmatch(r"(\d+)v1", size)
    if not m:
        raise ValueError(f"size {size!r} is not allowed; use '<predators>v1', e.g. '4v1'")
    return {**PP_3V1, "num_predators": int(m.group(1))}


def snapshot_path(method: str, size: str, seed: int, stage: int):
    return PRETRAINED / "table1" / f"{method}_{size}_seed{seed}_ep{stage}.pkl"


class TeamsFrom:
    """A module stand-in for `play_episodes` that plays each team with its own module,
    {team: module}: the trained predators of one run against the prey of another."""

    def __init__(self, by_team: dict):
        self.by_team = by_team

    def __contains__(self, agent_id) -> bool:
        m = self.by_team.get(agent_id.rsplit("_", 1)[0])
        return m is not None and agent_id in m

    def forward_inference(self, batch: dict) -> dict:
        out = {}
        for team, module in self.by_team.items():
            part = {a: b for a, b in batch.items() if a.rsplit("_", 1)[0] == team}
            if part:
                out.update(module.forward_inference(part))
        return out


def pp_run(method: str, size: str, seed: int, stages, args) -> dict:
    """Table I, one side: "ours" = the seed's 3v1 RoMA model with the new predators joined
    (few-shot for 1000 episodes, then fine-tuning); "scratch" = a fresh RoMA model at
    ``size``. Both train to the last stage; at each stage the weights are kept (for the
    cross-play) and the touches against the scripted opponents are recorded."""
    from rllib_roma import RoMAConfig
    from rllib_roma.evaluation import evaluate

    env_config = pp_config(size)
    if method == "ours":
        algo = pretrained("RoMA", seed, args.num_envs,
                          {"adaptation_mode": "few_shot_fine_tune",
                           "few_shot_episodes": FINE_TUNE_AFTER}, env="predator_prey")
        algo.add_agents("predator", env_config["num_predators"] - PP_3V1["num_predators"])
    else:
        steps = min(SCRATCH_EXPLORATION_STEPS, max(stages) * EPISODE_STEPS // 2)
        algo = (RoMAConfig().environment("predator_prey", env_config=env_config)
                .env_runners(num_env_runners=0, num_envs_per_env_runner=args.num_envs)
                .training(exploration_timesteps=steps).debugging(seed=seed)).build_algo()
    module = algo.learner_group._learner.module
    start, t0, train_s, out = algo.dynamic_agents.episodes, time.perf_counter(), 0.0, {}
    try:
        for stage in sorted(stages):
            while algo.dynamic_agents.episodes - start < stage:
                t = time.perf_counter()
                algo.train()
                train_s += time.perf_counter() - t
            state = algo.learner_group.get_state(components="learner/rl_module")
            path = snapshot_path(method, size, seed, stage)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(pickle.dumps(state["learner"]["rl_module"]))
            vs = {f"touches_vs_scripted_{other}": evaluate(
                      module, "predator_prey", env_config, episodes=args.eval_episodes,
                      seed=EVAL_SEED, scripted_teams=(other,))["touches"]
                  for other in ("prey", "predator")}
            out[str(stage)] = {"episodes": algo.dynamic_agents.episodes - start,
                               "train_seconds": round(train_s, 1), **vs}
            print(f"[table1 {method} {size} seed {seed}] stage {stage}: {out[str(stage)]}",
                  flush=True)
        return {"stages": out, "wall_seconds": round(time.perf_counter() - t0, 1)}
    finally:
        algo.stop()


def pp_cross(size: str, seed: int, stages, args) -> dict:
    """Touches per episode, at each stage: ours' predators against scratch's prey, and
    scratch's predators against ours' prey (``confirm_episodes`` fixed seeds)."""
    from rllib_roma import RoMAConfig
    from rllib_roma.evaluation import play_episodes

    env_config = pp_config(size)
    algos = {m: (RoMAConfig().environment("predator_prey", env_config=env_config)
                 .env_runners(num_env_runners=0).debugging(seed=seed)).build_algo()
             for m in ("ours", "scratch")}
    try:
        out = {}
        for stage in sorted(stages):
            modules = {}
            for m, algo in algos.items():
                algo.load_module_weights(pickle.loads(
                    snapshot_path(m, size, seed, stage).read_bytes()))
                modules[m] = algo.learner_group._learner.module
            out[str(stage)] = {
                f"{pred}_predators_vs_{prey}_prey": float(np.mean(play_episodes(
                    TeamsFrom({"predator": modules[pred], "prey": modules[prey]}),
                    "predator_prey", env_config, args.confirm_episodes,
                    CONFIRM_SEED)["touches"]))
                for pred, prey in (("ours", "scratch"), ("scratch", "ours"))}
            print(f"[table1 cross {size} seed {seed}] stage {stage}: {out[str(stage)]}",
                  flush=True)
        return {"stages": out}
    finally:
        for algo in algos.values():
            algo.stop()
