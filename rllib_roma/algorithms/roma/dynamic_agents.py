"""Agents joining and leaving a running RoMA training (paper V), driven from the driver.

Why the driver owns every roster change: an agent id that reaches an env runner before its
module exists there fails deep inside RLlib (bare ``AssertionError``,
`env/multi_agent_episode.py:520`). So a join is always, in this order:

1. pick the slot ids on the driver's copy of the roster (validated: unknown team, past
   capacity, ... raise one ``ValueError`` before anything changes);
2. ``Algorithm.add_module`` on the learner(s) and every env runner (spec built
   ``inference_only=True`` for the runners, linked to ``__shared__`` by
   `RoMAMultiRLModule.add_module`);
3. initialise the new agent's embedding and selectors on the learner(s) (``new_agent_init``)
   and freeze everything else for the few-shot phase;
4. push the learner's weights to every env runner *without* ``weights_seq_no``: the sync
   inside ``add_module`` is a no-op for a module that was just built, because the runner
   ignores a state whose sequence number is not newer (`env/multi_agent_env_runner.py:771`,
   ray-project/ray#61960);
5. only then tell the live envs (``add_agent(team, agent_id=...)``) and write the roster
   into ``config.env_config["members"]``, so recreated or restored runners agree.

The env's own ``schedule`` (in ``env_config``) is taken over by the algorithm
(`RoMAConfig.validate` moves it here): ``at_episode`` counts the episodes the algorithm
has finished, all env runners together; an entry with ``at_step`` joins during the running
episodes. Dropout (``dropout_prob``) stays inside the envs: the same ids come back at the
next episode, their modules exist, nothing here is triggered.

Phases (``phase``): ``"train"``; ``"few_shot"`` after a join (only the new agents' own
parameters train, for ``few_shot_episodes`` episodes); then ``"fine_tune"`` (everything
trains; mode ``few_shot_fine_tune``) or staying ``"few_shot"`` (mode ``few_shot``: old
weights stay frozen, the joined agents keep training theirs). A join during a phase adds
its agents to the trainable set and restarts the budget from that join, so every joiner
gets at least ``few_shot_episodes`` before the shared weights move again.

A returning agent (its slot's module was kept) rejoins without a few-shot phase. A module
whose agent has been absent ``remove_module_after_episodes`` episodes is removed; replay
rows that contain it then read it as masked (see the learner).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE

from rllib_roma.algorithms.roma.default_roma_rl_module import (
    SHARED_MODULE_ID,
    agent_module_spec,
)
from rllib_roma.algorithms.roma.start_search import MEAN, StartSearch
from rllib_roma.envs.schedule import ScheduleEntry, parse_schedule

ADAPTATION_MODES = ("few_shot_fine_tune", "few_shot")
#: How a new agent's embeddings and selectors start. "search" (default), "all_mean" and
#: "random" never read the new agent's team; "team_mean" does (it copies the teammates).
NEW_AGENT_INITS = ("search", "all_mean", "random", "team_mean")
PHASES = ("train", "few_shot", "fine_tune")
#: Whose policy terms the actor loss counts in a few-shot phase (see the torch learner).
FEW_SHOT_ACTOR_LOSSES = ("own", "all")
#: Replay rows with a joining agent needed before its few-shot updates use them: ten
#: 25-step episodes, or fewer if learning starts earlier (`DynamicAgents.min_newcomer_rows`).
MIN_NEWCOMER_ROWS = 250
#: ``dynamic_agents/phase_id`` in results (TensorBoard plots numbers, not the phase name).
PHASE_IDS = {"train": 0, "few_shot": 1, "fine_tune": 2}


def set_env_config(config, env_config: dict) -> None:
    """Replaces a frozen config's ``env_config``, as `Algorithm.add_module` changes a
    frozen config (`algorithm.py:2605`)."""
    config._is_frozen = False
    config.env_config = env_config
    config.freeze()


class DynamicAgents:
    """The roster, the few-shot phase and their bookkeeping for one `RoMA` algorithm."""

    def __init__(self, algo):
        self.algo = algo
        cfg = algo.config
        probe = cfg.make_probe_env()
        self._env = probe.par_env                          # roster rules, spaces, teams
        self.roster = copy.deepcopy(self._env.roster)
        self.schedule: list[ScheduleEntry] = parse_schedule(
            cfg.agent_schedule, self._env.TEAMS, self._env.possible_agents,
            self._env.max_cycles)
        self.next_entry = 0
        self.episodes = 0                 # finished episodes, all env runners
        self.phase = "train"
        self.phase_ends_at: int | None = None
        self.learning: list[str] = []     # agents that train while the rest is frozen
        self.absent_since: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        # "search" start (`start_search.py`): who wears which option, returns seen.
        self.search: StartSearch | None = None
        self._skip_search_returns = False

    # ------------------------------------------------------------------ queries
    @property
    def members(self) -> list[str]:
        return self.roster.sorted_members()

    def team_counts(self) -> dict[str, int]:
        return self.roster.team_counts()

    def roster_label(self) -> str:
        """E.g. "3 green + 2 red"."""
        return " + ".join(f"{n} {t}" for t, n in self.team_counts().items())

    def remaining_few_shot_episodes(self) -> int | None:
        if self.phase != "few_shot" or self.phase_ends_at is None:
            return None
        return max(0, self.phase_ends_at - self.episodes)

    def overlap_allowed(self) -> bool:
        """Sampling may overlap learning (``sample_while_learning``) unless a few-shot
        budget or a start search is running: those attribute each episode to the
        weights it was played with."""
        return self.search is None and self.remaining_few_shot_episodes() is None

    def module_ids(self) -> list[str]:
        return [m for m in self.algo.config.policies if m != SHARED_MODULE_ID]

    # ------------------------------------------------------------------ joins
    def add_agents(self, team: str, count: int = 1, *, mid_episode: bool = False,
                   source: str = "python") -> list[str]:
        """Adds ``count`` agents of ``team``; returns their ids. See the module docstring."""
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"count={count!r} is not allowed; it must be an int >= 1")
        self.roster.check_team(team)
        have, cap = self.team_counts()[team], self.roster.capacity[team]
        if have + count > cap:
            raise ValueError(f"cannot add {count} agent(s) to team {team!r}: it has {have} "
                             f"of {cap} slots filled, so at most {cap - have} more fit; "
                             "raise the env's `capacity` to allow more")
        trial = copy.deepcopy(self.roster)
        self.algo.finish_in_flight_sampling()   # those episodes belong to the old roster
        ids = []
        for _ in range(count):                 # all checks before anything changes
            aid = trial.free_slot(team)
            trial.members.add(aid)
            ids.append(aid)
        new = [a for a in ids if a not in self.module_ids()]
        returning = [a for a in ids if a not in new]
        for aid in new:
            self.algo.add_module(aid, agent_module_spec(
                self.algo.roma_model_config, self._env, inference_only=True,
                module_class=self.algo.config.module_classes()[1]))
        if new:
            self._start_few_shot(new, team)
        self.push_weights()
        self._on_envs(lambda env: [env.add_agent(team, mid_episode=mid_episode, agent_id=a)
                                   for a in ids])
        self.roster = trial
        for aid in ids:
            self.absent_since.pop(aid, None)
        self._write_env_config()
        self._log("join", ids, source, new=new, returning=returning)
        return ids

    def _start_few_shot(self, new: list[str], team: str) -> None:
        cfg = self.algo.config
        reference = self.init_reference(team)
        self.algo.learner_group.foreach_learner(
            lambda lrn, _n=new, _r=reference: lrn.start_join(_n, _r))
        if cfg.new_agent_init == "search" and cfg.init_search_episodes > 0:
            if self.search is None:
                old = [m for m in self.module_ids() if m not in self.learning and m not in new]
                self.search = StartSearch(old, cfg.init_search_episodes)
            self.search.add_agents(new, mean_of=reference)
        self.learning = sorted(set(self.learning) | set(new))
        self.phase = "few_shot"
        self.phase_ends_at = self.episodes + cfg.few_shot_episodes
        self._apply_freeze()

    def init_reference(self, team: str) -> list[str]:
        """Agents whose mean a new agent of ``team`` starts from. Only "team_mean" looks
        at ``team``; "search" and "all_mean" take every current agent, "random" none."""
        init = self.algo.config.new_agent_init
        if init == "random":
            return []
        if init == "team_mean":
            teammates = [m for m in self.members if self.roster.team_of[m] == team]
            return teammates or self.members
        return self.members

    def _advance_search(self, finish: bool = False) -> None:
        """The "search" start: the next option (or an agent's final choice) once the
        current one has been worn for ``init_search_episodes`` episodes; all final
        choices at once with ``finish`` (the few-shot budget ran out)."""
        if self.search is None:
            return
        applies = self.search.finish_now() if finish else self.search.step()
        for agent, option in applies:
            source = self.search.mean_of[agent] if option == MEAN else [option]
            self.algo.learner_group.foreach_learner(
                lambda lrn, _a=agent, _s=source: lrn.init_agent_modules([_a], _s))
        if applies:
            self.push_weights()
            # Episodes running across the switch mix two options: skip the returns of the
            # next iteration, unless every sample() is whole episodes (then none does).
            cfg = self.algo.config
            self._skip_search_returns = cfg.get_rollout_fragment_length() % \
                self._env.max_cycles != 0
        if self.search.done:
            self._log("init_search", list(self.search.chosen), "search",
                      chosen=dict(self.search.chosen), returns={
                          a: {o: (float(np.mean(r)) if r else None) for o, r in by.items()}
                          for a, by in self.search.returns.items()})
            self.search = None
        if applies:
            self._apply_freeze()          # an agent that has chosen trains from now on

    def nothing_trains(self) -> bool:
        """A few-shot phase in which every learning agent is still in its start search:
        learner updates would change nothing."""
        return self.phase == "few_shot" and not self.trainable_agents()

    def trainable_agents(self) -> list[str]:
        undecided = set(self.search.undecided()) if self.search is not None else set()
        return [a for a in self.learning if a not in undecided]

    def min_newcomer_rows(self) -> int:
        return max(1, min(MIN_NEWCOMER_ROWS,
                          self.algo.config.num_steps_sampled_before_learning_starts))

    def replay_rows(self, replay):
        """Rows a learner batch may come from: during a few-shot phase only rows in which
        a learning agent is present (nothing else trains); None: all rows."""
        if self.phase != "few_shot" or not self.learning:
            return None
        slot_index = self.algo.roma_model_config["slot_index"]
        return replay.rows_with_slots([slot_index[a] for a in self.learning])

    # ------------------------------------------------------------------ leaves
    def remove_agents(self, agent_ids, *, mid_episode: bool = True,
                      source: str = "python") -> None:
        """The agents leave (at once, or at the next reset); their modules are kept."""
        if isinstance(agent_ids, str):
            agent_ids = [agent_ids]
        agent_ids = list(agent_ids)
        trial = copy.deepcopy(self.roster)
        for aid in agent_ids:                  # all checks before anything changes
            trial.check_removable(aid)
            trial.members.discard(aid)
        self.algo.finish_in_flight_sampling()
        self._on_envs(lambda env: [env.remove_agent(a, mid_episode=mid_episode)
                                   for a in agent_ids])
        self.roster = trial
        for aid in agent_ids:
            self.absent_since[aid] = self.episodes
        self._write_env_config()
        self._log("leave", agent_ids, source)

    def _remove_long_absent(self) -> None:
        after = self.algo.config.remove_module_after_episodes
        if after is None:
            return
        for aid, since in sorted(self.absent_since.items()):
            if self.episodes - since >= after and aid in self.module_ids():
                self.algo.finish_in_flight_sampling()
                self.algo.remove_module(aid)
                # RLlib resets the runners' ongoing episodes on `remove_module`
                # (`algorithm.py:2716`): their open chunks never finish.
                self.algo.drop_open_episodes()
                self.learning = [a for a in self.learning if a != aid]
                del self.absent_since[aid]
                self._log("remove_module", [aid], "absence")

    # ------------------------------------------------------------------ per iteration
    def observe_episodes(self, episodes) -> None:
        """Finished episodes: counted, and the searched agent's own returns recorded."""
        self.episodes += len(episodes)
        if self.search is None or self.search.current is None:
            return
        if self._skip_search_returns:
            self._skip_search_returns = False
            return
        agent = self.search.current[0]
        for ep in episodes:
            if agent in ep.agent_episodes:
                self.search.record({agent: ep.agent_episodes[agent].get_return()})

    def apply_due_schedule(self) -> None:
        """Applies the schedule entries whose ``at_episode`` has been reached."""
        while self.next_entry < len(self.schedule) and \
                self.schedule[self.next_entry].at_episode <= self.episodes:
            entry = self.schedule[self.next_entry]
            self.next_entry += 1
            mid = entry.at_step is not None
            if entry.leave:
                self.remove_agents(list(entry.leave), mid_episode=mid, source="schedule")
            for team, n in entry.join.items():
                self.add_agents(team, n, mid_episode=mid, source="schedule")

    def on_iteration_end(self) -> None:
        """Schedule entries that came due, a due "search" init, the end of a few-shot
        phase, long absences."""
        self.apply_due_schedule()
        self._advance_search()
        if self.phase == "few_shot" and self.phase_ends_at is not None and \
                self.episodes >= self.phase_ends_at:
            self._advance_search(finish=True)
            if self.algo.config.adaptation_mode == "few_shot_fine_tune":
                self.phase, self.learning = "fine_tune", []
                self._apply_freeze()
                self._log("fine_tune", [], "budget")
            else:
                self._log("few_shot_budget_spent", self.learning, "budget")
            self.phase_ends_at = None
        self._remove_long_absent()

    def metrics(self) -> dict[str, Any]:
        """The ``dynamic_agents`` entry of each result: scalars only, the same keys every
        iteration (Tune's TBX logger warns on lists, its CSV logger keeps the first
        iteration's columns). The member list is in the progress line and `members`."""
        left = self.remaining_few_shot_episodes()
        return {"phase": self.phase, "phase_id": PHASE_IDS[self.phase],
                "roster": self.roster_label(), "num_agents": len(self.members),
                "team_size": self.team_counts(), "episodes": self.episodes,
                "num_learning": len(self.learning),
                "few_shot_episodes_left": 0 if left is None else left}

    # ------------------------------------------------------------------ plumbing
    def _apply_freeze(self) -> None:
        trainable = self.trainable_agents() if self.phase == "few_shot" else None
        self.algo.learner_group.foreach_learner(
            lambda lrn, _t=trainable, _lr=self.algo.config.few_shot_lr:
            lrn.set_trainable_agents(_t, lr=_lr))

    def push_weights(self) -> None:
        """The learner's weights of every module to every env runner, applied for sure:
        no `weights_seq_no` in the state (`env/multi_agent_env_runner.py:771`)."""
        state = self.algo.learner_group.get_state(
            components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}",
            inference_only=True)[COMPONENT_LEARNER][COMPONENT_RL_MODULE]
        for group in self._runner_groups():
            group.foreach_env_runner(
                lambda runner, _s=state: runner.set_state({COMPONENT_RL_MODULE: _s}))

    def _runner_groups(self):
        """The training env runners and, if configured, the evaluation ones."""
        return [g for g in (self.algo.env_runner_group,
                            getattr(self.algo, "eval_env_runner_group", None)) if g is not None]

    def _on_envs(self, fn) -> None:
        """Applies ``fn`` to every live env of every env runner (the local runner has no
        env when remote runners exist)."""
        def apply(runner, _fn=fn):
            env = getattr(runner, "env", None)
            for sub in getattr(env, "envs", []) if env is not None else []:
                _fn(sub.unwrapped)
        for group in self._runner_groups():
            group.foreach_env_runner(apply)

    def sync_restarted_runners(self, group, runner_ids) -> None:
        """A restarted env runner: the current ``env_config`` (roster) into its config, and
        its envs rebuilt from it (they were built with the roster of its first start)."""
        env_config = dict(self.algo.config.env_config)

        def rebuild(runner, _cfg=env_config):
            set_env_config(runner.config, _cfg)
            runner.make_env()

        group.foreach_env_runner(rebuild, remote_worker_ids=list(runner_ids),
                                 local_env_runner=False)
        self._log("env_runners_restored", [], "fault_tolerance", runners=list(runner_ids))

    def _write_env_config(self) -> None:
        """The roster into ``env_config`` on the driver and on every env runner: an env
        that RLlib rebuilds inside a runner (its step raised) starts with today's roster."""
        cfg = self.algo.config
        set_env_config(cfg, {**cfg.env_config, "members": self.members})

        def write(runner, _members=self.members):
            set_env_config(runner.config, {**runner.config.env_config, "members": _members})

        for group in self._runner_groups():
            group.foreach_env_runner(write)

    def _log(self, kind: str, ids, source: str, **extra) -> None:
        event = {"event": kind, "agents": list(ids), "source": source,
                 "episode": self.episodes,
                 "iteration": self.algo.training_iteration, "roster": self.members, **extra}
        self.events.append(event)

    # ------------------------------------------------------------------ checkpoints
    def get_state(self) -> dict[str, Any]:
        return {"members": self.members, "next_entry": self.next_entry,
                "episodes": self.episodes, "phase": self.phase,
                "phase_ends_at": self.phase_ends_at, "learning": list(self.learning),
                "absent_since": dict(self.absent_since), "events": list(self.events),
                "search": self.search.get_state() if self.search is not None else None}

    def set_state(self, state: dict[str, Any]) -> None:
        self.roster.set_members(state["members"])
        self.next_entry = state["next_entry"]
        self.episodes = state["episodes"]
        self.phase = state["phase"]
        self.phase_ends_at = state["phase_ends_at"]
        self.learning = list(state["learning"])
        self.absent_since = dict(state["absent_since"])
        self.events = list(state["events"])
        search = state.get("search")
        self.search = StartSearch.from_state(search) if search is not None else None
        self._apply_freeze()
