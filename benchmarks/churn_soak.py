"""Churn soak (issue 13, part 4): a long RoMA run in which agents never stop coming and
going, with its invariants checked after every iteration.

    python -m benchmarks.churn_soak                    # 1000 episodes, 2 remote runners
    python -m benchmarks.churn_soak --num-learners 2   # the same with 2 learners (DDP group)
    python -m benchmarks.churn_soak --episodes 100     # the short version (tests/)

Churn: after every iteration, with probability ``--join-prob`` one agent joins a random
team that has room (``mid_episode`` at random) and with ``--leave-prob`` a random member
leaves (at once or at the next reset) — all through the Python API; the env's own
``schedule`` adds more (two red joins at fixed episodes, and red_0, which the random leaves
never touch, leaves at 60 % of the run); the envs start joins of their own (green
arrivals, ``--arrival-prob`` per reset, which get their modules from the driver); and
``dropout_prob`` 0.2 takes agents offline inside the envs. Random joins keep a free red
slot for each schedule join still to come. Few-shot phases are short
(``--few-shot-episodes``) so that joins land inside a running phase (overlapping
phases), and a module absent ``--remove-after`` episodes is removed, so a slot that
comes back later gets a new module and a new phase.

Invariants, every iteration (a violation is recorded with its iteration, never skipped):

* replay: each row added this iteration holds only agents that were members in one of
  the last three iterations (of the driver's roster, or of an env's: an env's own arrival
  plays in its slot before the driver adopts it; an episode spans at most two), no slot
  twice, and only finite numbers;
* no NaN or inf in the losses or in any weight of any learner;
* the freeze: every parameter that is frozen on a learner before an iteration and after it
  is bitwise unchanged on that learner (a start search's undecided newcomers are left out:
  the search sets their parameters to its options), on every learner; with several
  learners, all hold the same weights;
* every member has its module on every env runner, and every runner's ``env_config`` and
  live envs hold the driver's roster;
* memory: the driver's and the runners' resident memory (RSS), reported per 100
  episodes; the replay is capped (``--replay-capacity`` rows) so that a growing curve after
  it fills is a leak, not data. The run "levels off" if the driver's RSS grows less than
  ``--level-mb`` MB per 100 episodes over the second half.

Writes ``benchmarks/results/churn_soak.json`` (per-iteration rows, counts, verdicts,
command, versions, machine) and ``churn_soak.png`` (roster size, return, memory).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import time
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import set_env_defaults

TEAMS = ("green", "red")
PROTECTED = "red_0"          # random leaves spare it; the schedule takes it out
ARRIVAL_TEAM = "green"       # the envs' own arrivals
#: ``--small-network``: the test suite's short soak checks the machinery, not learning.
SMALL_NETWORK = dict(hidden_dim=8, embedding_dim=4, num_heads=2, policy_feature_dim=16,
                     value_feature_dim=8, block_hidden_dim=8)


def build_config(args):
    from ray.rllib.callbacks.callbacks import RLlibCallback

    from rllib_roma import RoMAConfig
    from rllib_roma.algorithms.roma.data.joint_episodes import DEPARTURE_INFO_KEY

    class CountDropouts(RLlibCallback):
        """Agents that went offline in an episode (the env's ``dropout_prob``)."""

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs):
            n = 0
            for sa in episode.agent_episodes.values():
                infos = sa.get_infos()
                if len(infos) and isinstance(infos[-1], dict) and \
                        infos[-1].get(DEPARTURE_INFO_KEY) == "dropout":
                    n += 1
            metrics_logger.log_value("dropouts", n, reduce="sum", clear_on_reduce=True)

    at = [int(args.episodes * f) for f in (0.1, 0.35, 0.6)]
    schedule = [{"at_episode": at[0], "join": {"red": 1}},
                {"at_episode": at[1], "join": {"red": 1}},
                {"at_episode": at[2], "leave": [PROTECTED]}]
    return (RoMAConfig()
            .environment("finding_home", env_config={
                "num_green": 2, "num_red": 2, "capacity": args.capacity,
                "dropout_prob": args.dropout_prob, "schedule": schedule,
                "arrival_prob": args.arrival_prob, "arrival_teams": [ARRIVAL_TEAM]})
            .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=2,
                         num_cpus_per_env_runner=0.5 if args.num_learners > 1 else 1)
            .learners(num_learners=args.num_learners,
                      num_cpus_per_learner=0.5 if args.num_learners > 1 else "auto")
            .training(**SMALL_NETWORK if args.small_network else {},
                      replay_capacity=args.replay_capacity,
                      train_batch_size_per_learner=args.batch_size,
                      num_steps_sampled_before_learning_starts=500)
            .dynamic_agents(few_shot_episodes=args.few_shot_episodes,
                            remove_module_after_episodes=args.remove_after,
                            init_search_episodes=4)
            .callbacks(CountDropouts)
            .debugging(seed=args.seed)), schedule


# ---------------------------------------------------------------------------- churn
def random_change(algo, rng, args, counts) -> None:
    """At most one random join and one random leave, through the Python API."""
    dyn = algo.dynamic_agents
    if rng.random() < args.join_prob:
        # Keep a free slot for each schedule join still to come: they must always fit.
        room = [t for t in TEAMS if dyn.team_counts()[t] < args.capacity
                - sum(e.get("join", {}).get(t, 0) for e in args.schedule
                      if e["at_episode"] > dyn.episodes)]
        if room:
            team = str(rng.choice(room))
            before = dyn.phase == "few_shot"
            ids = algo.add_agents(team, mid_episode=bool(rng.random() < 0.5))
            new = dyn.events[-1]["new"]
            counts["joins"] += 1
            counts["new_modules"] += len(new)
            counts["overlapping_joins"] += int(before and bool(new))
            counts["last"] = f"join {ids}"
    if rng.random() < args.leave_prob:
        members = [m for m in dyn.members if m != PROTECTED]
        if len(dyn.members) > 2 and members:
            aid = str(rng.choice(members))
            algo.remove_agents([aid], mid_episode=bool(rng.random() < 0.5))
            counts["leaves"] += 1


# ---------------------------------------------------------------------------- checks
def learner_digest(lrn) -> dict:
    """On a learner: a sha1 of every parameter and buffer, the names of the optimizer
    parameters that may not move now (frozen), those holding NaN or inf, and its update
    count."""
    import hashlib

    import torch

    digest, frozen, nonfinite = {}, [], []
    for mid in lrn.module.keys():
        module = lrn.module[mid]
        for name, t in module.state_dict().items():
            t = t.detach().cpu()
            digest[f"{mid}/{name}"] = hashlib.sha1(t.numpy().tobytes()).hexdigest()
            if t.is_floating_point() and not torch.isfinite(t).all():
                nonfinite.append(f"{mid}/{name}")
        names = {id(p): n for n, p in module.named_parameters()}
        frozen += [f"{mid}/{names[id(p)]}" for _, p in lrn._optimizer_params(mid)
                   if not p.requires_grad]
    return {"digest": digest, "frozen": frozen, "nonfinite": nonfinite,
            "updates": int(lrn.module.shared.critic_update_count.item())}


def learner_digests(algo) -> list[dict]:
    """`learner_digest` of every learner (local or remote)."""
    return [r.get() for r in
            algo.learner_group.foreach_learner(learner_digest).result_or_errors]


def freeze_violations(before: list[dict], after: list[dict], searching: set) -> list[str]:
    """Frozen before and after on a learner, yet changed; NaN/inf; learners that differ."""
    bad = []
    for k, (b, a) in enumerate(zip(before, after, strict=True)):
        kept = (set(b["frozen"]) & set(a["frozen"])) - {
            n for n in b["frozen"] if n.split("/", 1)[0] in searching}
        moved = sorted(n for n in kept if b["digest"].get(n) != a["digest"].get(n))
        if moved:
            bad.append(f"learner {k}: {len(moved)} frozen parameters moved, e.g. {moved[:3]}")
        if a["nonfinite"]:
            bad.append(f"learner {k}: weights {a['nonfinite'][:3]} hold NaN or inf")
    if any(a["digest"] != after[0]["digest"] for a in after[1:]):
        differ = sorted(n for n in after[0]["digest"]
                        if any(a["digest"].get(n) != after[0]["digest"][n] for a in after[1:]))
        bad.append(f"the learners' weights differ, e.g. {differ[:3]}")
    return bad


def searching_agents(algo) -> set:
    search = algo.dynamic_agents.search
    return set(search.undecided()) if search is not None else set()


def runner_view(r):
    """(modules, env_config members, each live env's roster, RSS MB) of a runner."""
    import psutil
    envs = [e.unwrapped.par_env.members for e in r.env.envs] if r.env else []
    return (sorted(r.module.keys()), r.config.env_config.get("members"), envs,
            psutil.Process().memory_info().rss / 2**20)


def check_invariants(algo, recent_members, rows_before: int, digests_before: list[dict],
                     searching: set, result: dict) -> list[str]:
    """The invariants of the module docstring; returns the violations found.
    ``recent_members``: the driver's last rosters and the envs' (an env's own arrival
    plays, in its slot, before the driver adopts it)."""
    bad = []
    dyn = algo.dynamic_agents
    slot_index = algo.roma_model_config["slot_index"]
    views = algo.env_runner_group.foreach_env_runner(runner_view, local_env_runner=False)
    result["_env_rosters"] = [e for v in views for e in v[2]]
    allowed = {slot_index[a] for members in [*recent_members, *result["_env_rosters"]]
               for a in members}
    new_rows = min(algo.replay.num_added - rows_before, len(algo.replay))
    if new_rows:
        data = algo.replay._data
        idx = (np.arange(algo.replay._next - new_rows, algo.replay._next)
               % len(data["agent_slot"]))
        slots = data["agent_slot"][idx]
        present = slots[slots >= 0]
        stray = sorted(set(present.tolist()) - allowed)
        if stray:
            bad.append(f"replay rows hold slots {stray} that were not members lately")
        for row in slots:
            row = row[row >= 0]
            if len(set(row.tolist())) != len(row):
                bad.append(f"a replay row holds a slot twice: {row.tolist()}")
                break
        for key in ("obs_tokens", "next_tokens", "rewards"):
            if not np.isfinite(data[key][idx]).all():
                bad.append(f"replay column {key} holds NaN or inf")
    learner = result.get("learners", {}).get("__shared__", {})
    critic, actor = learner.get("critic_loss"), learner.get("actor_loss")
    # A loss of NaN with no update in this iteration is RLlib's mean of an empty window
    # (replay filling, a start search running, no policy step); after an update it is
    # the learner's. A real NaN also reaches the weights, which are checked next.
    after = learner_digests(algo)
    updates = after[0]["updates"] - digests_before[0]["updates"]
    if critic is not None and (math.isinf(float(critic)) or
                               (updates and math.isnan(float(critic)))):
        bad.append(f"critic_loss is {critic} after {updates} updates")
    if actor is not None and math.isinf(float(actor)):
        bad.append(f"actor_loss is {actor}")
    bad += freeze_violations(digests_before, after, searching)
    result["_digests"] = after
    members = dyn.members
    if len(views) != algo.config.num_env_runners:
        bad.append(f"{len(views)} of {algo.config.num_env_runners} env runners answered")
    for i, (mods, env_members, envs, _) in enumerate(views):
        if missing := sorted(set(members) - set(mods)):
            bad.append(f"runner {i + 1} has no module for members {missing}")
        if env_members is not None and env_members != members:   # None: the team sizes
            bad.append(f"runner {i + 1} env_config members {env_members} != {members}")
        # An env may hold more: agents it started itself (green arrivals) that the driver
        # adopts once it hears of them, after their episode.
        if any(set(members) - set(e) or any(not a.startswith(ARRIVAL_TEAM + "_")
                                            for a in set(e) - set(members)) for e in envs):
            bad.append(f"runner {i + 1} envs hold rosters {envs}; the driver's is {members} "
                       f"(plus at most {ARRIVAL_TEAM} arrivals not adopted yet)")
    result["_runner_rss_mb"] = [v[3] for v in views]
    return bad


# ---------------------------------------------------------------------------- run
def soak(args) -> dict:
    import psutil

    algo_config, schedule = build_config(args)
    args.schedule = schedule
    algo = algo_config.build_algo()
    rng = np.random.default_rng(args.seed)
    proc = psutil.Process()
    counts = collections.Counter()
    # Two rosters per iteration (after training, after the random change): the last three
    # iterations, as the replay invariant says (an episode spans at most two).
    recent = collections.deque([algo.dynamic_agents.members], maxlen=6)
    recent_envs = collections.deque(maxlen=3)   # the envs' rosters, last 3 iterations
    rows, violations = [], []
    t0 = time.perf_counter()
    try:
        digests = learner_digests(algo)
        while algo.dynamic_agents.episodes < args.episodes:
            before_rows, searching = algo.replay.num_added, searching_agents(algo)
            result = algo.train()
            dyn = algo.dynamic_agents
            recent.append(dyn.members)
            searching |= searching_agents(algo)
            bad = check_invariants(algo, [*recent, *(r for it in recent_envs for r in it)],
                                   before_rows, digests, searching, result)
            recent_envs.append(result.pop("_env_rosters"))
            result.pop("_digests")
            counts["frozen_checks"] += int(any(d["frozen"] for d in digests))
            violations += [{"iteration": algo.training_iteration, "what": b} for b in bad]
            counts["dropouts"] += int(result["env_runners"].get("dropouts", 0) or 0)
            er = result["env_runners"]
            rows.append({
                "iteration": algo.training_iteration, "episodes": dyn.episodes,
                "num_agents": len(dyn.members), "roster": dyn.members, "phase": dyn.phase,
                "num_modules": len(dyn.modules),
                "return_mean": float(er["episode_return_mean"])
                if er.get("episode_return_mean") is not None else None,
                "driver_rss_mb": round(proc.memory_info().rss / 2**20, 1),
                "runner_rss_mb": [round(v, 1) for v in result.pop("_runner_rss_mb")],
                "replay_rows": len(algo.replay), "violations": len(bad),
                "seconds": round(time.perf_counter() - t0, 1)})
            print(f"[soak] iter {rows[-1]['iteration']:4d} | episodes {dyn.episodes:5d} | "
                  f"{dyn.roster_label():<14} | {dyn.phase:<9} | modules "
                  f"{len(dyn.modules)} | driver {rows[-1]['driver_rss_mb']:7.1f} MB | "
                  f"runners {rows[-1]['runner_rss_mb']} MB | violations {len(violations)}",
                  flush=True)
            for b in bad:
                print(f"[soak]   violation: {b}", flush=True)
            random_change(algo, rng, args, counts)
            recent.append(algo.dynamic_agents.members)
            digests = learner_digests(algo)       # after the change: the next "before"
        events = algo.dynamic_agents.events
    finally:
        algo.stop()
    counts["schedule_changes"] = sum(e["source"] == "schedule" for e in events)
    counts["few_shot_phases"] = sum(e["event"] == "join" and bool(e.get("new"))
                                    for e in events)
    counts["modules_removed"] = sum(e["event"] == "remove_module" for e in events)
    counts["env_started_joins"] = sum(e["source"] == "env" and bool(e.get("new"))
                                      for e in events)
    counts.pop("last", None)
    return {"rows": rows, "violations": violations, "counts": dict(counts),
            "schedule": schedule, "memory": memory_summary(rows, args.level_mb),
            "wall_seconds": round(time.perf_counter() - t0, 1)}


def memory_summary(rows, level_mb: float) -> dict:
    """Driver / runner RSS per 100 episodes, and the slope over the second half."""
    eps = np.array([r["episodes"] for r in rows], float)
    driver = np.array([r["driver_rss_mb"] for r in rows], float)
    runners = np.array([max(r["runner_rss_mb"] or [0.0]) for r in rows], float)
    per_100 = []
    for e in range(100, int(eps.max()) + 1, 100):
        i = int(np.searchsorted(eps, e))
        if i < len(rows):
            per_100.append({"episodes": int(eps[i]), "driver_rss_mb": driver[i],
                            "max_runner_rss_mb": runners[i]})
    half = eps >= eps.max() / 2

    def slope(y):
        if half.sum() < 3 or np.ptp(eps[half]) == 0:
            return None
        return float(np.polyfit(eps[half], y[half], 1)[0] * 100)

    d, r = slope(driver), slope(runners)
    return {"per_100_episodes": per_100,
            "driver_slope_mb_per_100_episodes_second_half": d,
            "runner_slope_mb_per_100_episodes_second_half": r,
            "level_mb_per_100_episodes": level_mb,
            "levels_off": None if d is None else bool(d < level_mb and (r or 0) < level_mb)}


def plot(out: dict, path: Path) -> None:
    plt = pyplot()

    rows = out["rows"]
    eps = [r["episodes"] for r in rows]
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].step(eps, [r["num_agents"] for r in rows], where="post", label="agents")
    ax[0].step(eps, [r["num_modules"] for r in rows], where="post", label="modules")
    ax[0].set_ylabel("roster size")
    ax[0].legend()
    ax[1].plot(eps, [r["return_mean"] for r in rows])
    ax[1].set_ylabel("episode return (mean)")
    ax[2].plot(eps, [r["driver_rss_mb"] for r in rows], label="driver")
    ax[2].plot(eps, [max(r["runner_rss_mb"] or [0]) for r in rows], label="largest runner")
    ax[2].set_ylabel("RSS (MB)")
    ax[2].set_xlabel("episodes")
    ax[2].legend()
    c = out["counts"]
    fig.suptitle(f"churn soak: {c.get('joins', 0)} joins, {c.get('leaves', 0)} leaves, "
                 f"{c.get('schedule_changes', 0)} schedule changes, "
                 f"{c.get('dropouts', 0)} dropouts, {len(out['violations'])} violations")
    save(fig, path, dpi=90)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-env-runners", type=int, default=2)
    p.add_argument("--num-learners", type=int, default=0,
                   help="0: the learner in the driver; 2: a DDP group of two")
    p.add_argument("--arrival-prob", type=float, default=0.05,
                   help="per env reset: a green agent the env starts on its own")
    p.add_argument("--capacity", type=int, default=4, help="slots per team")
    p.add_argument("--dropout-prob", type=float, default=0.2)
    p.add_argument("--join-prob", type=float, default=0.3, help="per iteration")
    p.add_argument("--leave-prob", type=float, default=0.3, help="per iteration")
    p.add_argument("--few-shot-episodes", type=int, default=40)
    p.add_argument("--remove-after", type=int, default=20,
                   help="episodes of absence after which a module is removed")
    p.add_argument("--replay-capacity", type=int, default=5000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--small-network", action="store_true",
                   help="tiny layers (the short soak in tests/)")
    p.add_argument("--level-mb", type=float, default=2.0,
                   help="largest RSS growth per 100 episodes (second half) that counts as "
                        "levelled off")
    p.add_argument("--out", default=str(RESULTS / "churn_soak.json"))
    return p.parse_args(argv)


def main(argv=None, init_ray_here: bool = True) -> dict:
    args = parse_args(argv)
    set_env_defaults()
    import torch

    import rllib_roma  # noqa: F401

    torch.set_num_threads(1)
    if init_ray_here:
        from rllib_roma.ray_setup import init_ray
        init_ray(num_cpus=max(2, args.num_env_runners), logging_level="ERROR",
                 log_to_driver=False)
    out = {**base_metadata(), "args": vars(args), **soak(args)}
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    plot(out, path.with_suffix(".png"))
    m, c = out["memory"], out["counts"]
    print(f"[soak] {out['rows'][-1]['episodes']} episodes, {c.get('joins', 0)} joins "
          f"({c.get('overlapping_joins', 0)} inside a running few-shot phase), "
          f"{c.get('leaves', 0)} leaves, {c.get('schedule_changes', 0)} schedule changes, "
          f"{c.get('env_started_joins', 0)} env-started joins, "
          f"{c.get('frozen_checks', 0)} iterations with the freeze checked, "
          f"{c.get('dropouts', 0)} dropouts, {c.get('modules_removed', 0)} modules removed; "
          f"violations {len(out['violations'])}; driver RSS slope "
          f"{m['driver_slope_mb_per_100_episodes_second_half']} MB/100 episodes "
          f"(levels off: {m['levels_off']}); {out['wall_seconds']} s -> {path}", flush=True)
    return out


if __name__ == "__main__":
    main()
