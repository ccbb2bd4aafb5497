"""Agents joining and leaving a running RoMA training (paper V): the one roster and its
bookkeeping.

`DynamicAgents` owns the roster (who takes part), the module set, the few-shot phase, the
schedule and the start search. It touches no learner or env runner: every change it makes
comes back as a `RosterChange`, which `roster_sync.apply_roster_change` carries to the
learner(s) (one call) and then to every env runner (one call each: new modules, weights
and the roster together). Each env copy and ``env_config["members"]`` derive from this
roster; nothing else decides who plays.

Why the driver owns every roster change: an agent id that reaches an env runner before its
module exists there fails deep inside RLlib (bare ``AssertionError``,
`MultiAgentEpisode.add_env_step`, ray 2.60). So a join is always, in this order:

1. pick the slot ids on a copy of the roster (validated: unknown team, past capacity, ...
   raise one ``ValueError`` before anything changes), start the few-shot bookkeeping;
2. one learner call: build the new modules, initialise their embedding and selectors
   (``new_agent_init``), freeze everything else for the few-shot phase;
3. one call per env runner: the new modules (built ``inference_only=True``, linked to
   ``__shared__`` by `RoMAMultiRLModule.add_module`), the learner's weights, and the roster
   for its live envs and its ``env_config``.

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
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roster.identity_clusters import clustered_options, medoids
from rllib_roma.algorithms.roma.roster.newcomer_check import NewcomerCheck
from rllib_roma.algorithms.roma.roster.parallel_start_search import (
    ParallelStartSearch,
    max_options,
)
from rllib_roma.algorithms.roma.roster.start_search import MEAN, StartSearch
from rllib_roma.core.entity_tokens import find_spec_provider, read_spec
from rllib_roma.core.roster import Roster
from rllib_roma.core.schedule import ScheduleEntry, parse_schedule

PHASES = ("train", "few_shot", "fine_tune")
#: Base of the env reset seeds a parallel search's blocks replay (common random numbers).
SEARCH_RESET_SEED = 90_000_000
#: Replay rows with a joining agent needed before its few-shot updates use them: ten
#: 25-step episodes, or fewer if learning starts earlier (`DynamicAgents.min_newcomer_rows`).
MIN_NEWCOMER_ROWS = 250
#: ``dynamic_agents/phase_id`` in results (TensorBoard plots numbers, not the phase name).
PHASE_IDS = {"train": 0, "few_shot": 1, "fine_tune": 2}


def initial_members(env) -> list[str]:
    """Who plays at the start: the env's ``members`` if it keeps a roster (the bundled
    envs, ``env_config["members"]`` included), else the agents of its first reset."""
    if getattr(env, "members", None) is not None:
        return [a for a in env.possible_agents if a in env.members]   # slot order, not a set's
    obs, _ = env.reset(seed=0)
    return [a for a in env.possible_agents if a in obs]


@dataclass
class RosterChange:
    """One change, as the learner(s) and env runners must see it.

    ``members``: the roster after it (None: unchanged); ``new_agents``: modules to build,
    started from the mean of ``start_from``; ``restart``: {agent: agents whose mean it
    starts from now}; ``freeze``: set the trainable agents to ``trainable`` (None: all);
    ``remove_modules``: modules to remove; ``events``: what the event log records.
    """

    members: list[str] | None = None
    mid_episode: bool = False
    new_agents: list[str] = field(default_factory=list)
    start_from: list[str] = field(default_factory=list)
    restart: dict[str, list[str]] = field(default_factory=dict)
    explore: bool | None = None          # runners' exploration on/off (None: unchanged)
    reset_seed: int | bool | None = None  # envs' fixed reset seed; False: release
    freeze: bool = False
    trainable: list[str] | None = None
    remove_modules: list[str] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)


class DynamicAgents:
    """The roster, the module set, the few-shot phase and their bookkeeping for one RoMA
    algorithm. Built from its config, its probe env and the module ids it starts with;
    holds no reference to the algorithm."""

    def __init__(self, config, probe_env, module_ids, slot_index: dict[str, int],
                 identity_vectors=None):
        """``probe_env``: one env as the runners build it; only its declared entity tokens
        (`rllib_roma.core.entity_tokens`), its agents at reset and its optional ``max_cycles``
        are read. ``identity_vectors(module_ids) -> {id: 1-D array}``: the agents' own
        parameters, read only when a parallel start search must cluster the old agents
        (`identity_clusters.py`)."""
        self.config = config
        self.identity_vectors = identity_vectors
        self.probe_env = probe_env
        spec = read_spec(probe_env)
        self.roster = Roster.from_slots(spec.agent_types, initial_members(probe_env))
        self.max_cycles = getattr(probe_env, "max_cycles", None)   # episode length, if fixed
        self.can_change_roster = callable(getattr(probe_env, "set_roster", None))
        self.modules: list[str] = [m for m in module_ids if m != SHARED_MODULE_ID]
        self.slot_index = dict(slot_index)
        self.schedule: list[ScheduleEntry] = parse_schedule(
            config.agent_schedule, self.roster.teams, self.roster.possible_agents,
            self.max_cycles)
        self.next_entry = 0
        self.episodes = 0                 # finished episodes, all env runners
        self.phase = "train"
        self.phase_ends_at: int | None = None
        self.learning: list[str] = []     # agents that train while the rest is frozen
        self.absent_since: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        # "search" start (`parallel_start_search.py`, `start_search.py`): who wears which
        # option, returns seen.
        self.search: ParallelStartSearch | StartSearch | None = None
        self.pending_restart: dict[str, list[str]] = {}   # first options, not yet applied
        self._skip_search_returns = False
        self.check = NewcomerCheck(config.few_shot_check_episodes, config.seed or 0)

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
        return list(self.modules)

    def trainable_now(self) -> list[str] | None:
        """The agents that may train now; None: every parameter."""
        return self.trainable_agents() if self.phase == "few_shot" else None

    def freeze_change(self) -> RosterChange:
        """The current trainable set (and a greedy search's exploration), to apply again
        (e.g. after a restore)."""
        return RosterChange(freeze=True, trainable=self.trainable_now(),
                            **self.search_runner_settings())

    def roster_change(self) -> RosterChange:
        """The current roster, for envs that must be told again (e.g. after a restore)."""
        return RosterChange(members=self.members)

    # ------------------------------------------------------------------ joins
    def join(self, team: str, count: int = 1, *, mid_episode: bool = False,
             source: str = "python") -> RosterChange:
        """``count`` agents of ``team`` join (lowest free slots): validated, booked, and
        returned as a change. See the module docstring."""
        self._check_can_change()
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"count={count!r} is not allowed; it must be an int >= 1")
        self.roster.check_team(team)
        have, cap = self.team_counts()[team], self.roster.capacity[team]
        if have + count > cap:
            raise ValueError(f"cannot add {count} agent(s) to team {team!r}: it has {have} "
                             f"of {cap} slots filled, so at most {cap - have} more fit; "
                             "raise the env's `capacity` to allow more")
        trial = copy.deepcopy(self.roster)
        ids = []
        for _ in range(count):                 # all checks before anything changes
            aid = trial.free_slot(team)
            trial.members.add(aid)
            ids.append(aid)
        new = [a for a in ids if a not in self.modules]
        returning = [a for a in ids if a not in new]
        reference = self.init_reference(team) if new else []
        if new:
            self._start_few_shot(new, reference)
        self.roster = trial
        for aid in ids:
            self.absent_since.pop(aid, None)
        return RosterChange(
            members=self.members, mid_episode=mid_episode, new_agents=new,
            start_from=reference, freeze=bool(new), trainable=self.trainable_now(),
            events=[self.event("join", ids, source, new=new, returning=returning)])

    def adopt(self, agent_ids, source: str = "env") -> RosterChange | None:
        """Agents the env started on its own (reported by the env runners): the driver's
        roster takes them in, through the same join path as `join` — a new module for
        each id without one (its start as `new_agent_init` says; a few-shot phase), a
        returning agent keeps its module. None when every id is known already (e.g. two
        runners reported one id). An id that is not a slot of the env is one error."""
        unknown = [a for a in agent_ids if a not in self.roster.team_of]
        if unknown:
            raise ValueError(f"the env started agent(s) {unknown}, which are not slots of "
                             f"the env; allowed: its possible_agents "
                             f"{list(self.roster.team_of)}")
        ids = [a for a in self.roster.possible_agents if a in set(agent_ids)
               and (a not in self.roster.members or a not in self.modules)]
        if not ids:
            return None
        new = [a for a in ids if a not in self.modules]
        returning = [a for a in ids if a not in new]
        reference = []
        if new:
            teams = {self.roster.team_of[a] for a in new}
            # The start never reads the team unless new_agent_init="team_mean" says so.
            reference = self.init_reference(teams.pop()) if len(teams) == 1 else \
                self.init_reference(None)
            self._start_few_shot(new, reference)
        self.roster.members.update(ids)
        for aid in ids:
            self.absent_since.pop(aid, None)
        return RosterChange(
            members=self.members if self.can_change_roster else None, new_agents=new,
            start_from=reference, freeze=bool(new), trainable=self.trainable_now(),
            events=[self.event("join", ids, source, new=new, returning=returning)])

    def _check_can_change(self) -> None:
        if not self.can_change_roster:
            env = find_spec_provider(self.probe_env) or self.probe_env  # not RLlib's adapter
            raise ValueError(
                f"env {type(env).__name__} has no set_roster(members, "
                "mid_episode=False) method, so RoMA cannot change its agent set; add one "
                "(docs/custom_envs.md), or keep the team fixed")

    def _start_few_shot(self, new: list[str], reference: list[str]) -> None:
        """Books the phase and the start search. A parallel search's first options are
        applied at the next iteration's start (`pending_start`), so that right after the
        join every newcomer wears its start, the mean of ``reference``."""
        cfg = self.config
        if self._searches():
            joining = {a: list(reference) for a in new}
            if self.search is None or self._search_unplayed():
                # Options sized for every searcher: joins between two iterations (e.g. a
                # green and a red join) make one search, as if they had been one join.
                if self.search is not None:
                    joining = {**{a: self.search.mean_of[a] for a in self.search.agents},
                               **joining}
                old = [m for m in self.modules if m not in self.learning]
                self.search = self._new_search(old, len(joining))
            for agent, refs in joining.items():
                for a, option in self.search.add_agents([agent], mean_of=refs):
                    self.pending_restart[a] = list(refs) if option == MEAN else [option]
        self.modules += new
        self.learning = sorted(set(self.learning) | set(new))
        self.phase = "few_shot"
        self.phase_ends_at = self.episodes + cfg.few_shot_episodes

    def pending_start(self) -> RosterChange | None:
        """The first options of a parallel search's new searchers (`RoMA.training_step`
        applies them before it samples); None when there are none."""
        if not self.pending_restart:
            return None
        restart, self.pending_restart = self.pending_restart, {}
        self._skip_if_mixed(list(restart))
        return RosterChange(restart=restart, freeze=True, trainable=self.trainable_now(),
                            **self.search_runner_settings())

    def checked_agents(self) -> list[str]:
        """The agents a check plays for now (`newcomer_check.py`): the learning agents of
        a frozen phase, with ``few_shot_check_episodes``; else none."""
        if not self.check.enabled or self.phase != "few_shot":
            return []
        return self.trainable_agents()

    def runner_settings(self) -> dict:
        """The runners' exploration and reset seeds as they must be now (after a check):
        a running greedy search's, else exploring on their own streams."""
        seed = self._search_reset_seed()
        return {"explore": not self._search_acts_greedily(),
                "reset_seed": False if seed is None else seed}

    def search_runner_settings(self) -> dict:
        """What the runners need while a parallel search runs (greedy episodes, common
        seeds), for a change that (re)starts it on them."""
        return {"explore": False if self._search_acts_greedily() else None,
                "reset_seed": self._search_reset_seed()}

    def _search_reset_seed(self) -> int | None:
        """The seed a parallel search's blocks replay (``init_search_common_seeds``)."""
        if getattr(self.search, "design", None) == "parallel" and \
                self.config.init_search_common_seeds:
            return SEARCH_RESET_SEED + (self.config.seed or 0)
        return None

    def _search_acts_greedily(self) -> bool:
        return getattr(self.search, "design", None) == "parallel" and \
            not self.config.init_search_explore

    def _search_unplayed(self) -> bool:
        """A parallel search that has not seen an episode yet (it can still be rebuilt)."""
        return getattr(self.search, "design", None) == "parallel" and \
            not self.search.blocks and not self.search.block

    def _searches(self) -> bool:
        cfg = self.config
        if cfg.new_agent_init != "search":
            return False
        if cfg.init_search_design == "parallel":
            return cfg.init_search_total_episodes > 0
        return cfg.init_search_episodes > 0

    def _new_search(self, old: list[str], num_new: int):
        cfg = self.config
        if cfg.init_search_design == "sequential":
            return StartSearch(old, cfg.init_search_episodes)
        limit = max_options(num_new, self.search_blocks())
        # Old agents that act in clear groups: one option per group (its medoid), so
        # each option gets more blocks; else the mean and every old agent where they fit,
        # else the medoids of as many groups as fit.
        vectors = self.identity_vectors(old) if self.identity_vectors is not None \
            and len(old) > 2 else None
        options = clustered_options(vectors, limit) if vectors is not None else None
        if options is None:
            if len(old) + 1 <= limit:
                options = [MEAN, *old]
            elif len(old) <= limit:
                options = list(old)
            elif vectors is None:
                raise RuntimeError("a parallel start search with more old agents than "
                                   "options needs identity_vectors (RoMA passes them)")
            else:
                options = medoids(vectors, limit)
        return ParallelStartSearch(options, cfg.init_search_total_episodes,
                                   seed=cfg.seed or 0)

    def search_blocks(self) -> int:
        """Blocks (iterations with returns) a parallel search gets in its episodes: one
        per iteration, at the episodes an iteration finishes; half of that when episodes
        run across iterations (the next iteration's returns after a switch are skipped)."""
        cfg = self.config
        steps = cfg.get_rollout_fragment_length() * max(1, cfg.num_env_runners) * \
            cfg.num_envs_per_env_runner
        per_iteration = max(1, steps // self.max_cycles) if self.max_cycles else \
            max(1, cfg.num_envs_per_env_runner * max(1, cfg.num_env_runners))
        blocks = max(1, cfg.init_search_total_episodes // per_iteration)
        return blocks // 2 if self.episodes_cross_iterations() else blocks

    def episodes_cross_iterations(self) -> bool:
        return self.max_cycles is None or \
            self.config.get_rollout_fragment_length() % self.max_cycles != 0

    def skip_mixed_block(self) -> None:
        """The runners played something else (a check) in the search's open block: its
        next iteration's returns are mixed where episodes run across samples."""
        self._skip_search_returns = self.episodes_cross_iterations()

    def _skip_if_mixed(self, applies) -> None:
        """Episodes running across a change of option mix two options: skip the returns
        of the next iteration, unless every sample() is whole episodes (then none does)."""
        if applies:
            self._skip_search_returns = self.episodes_cross_iterations()

    def init_reference(self, team: str) -> list[str]:
        """Agents whose mean a new agent of ``team`` starts from. Only "team_mean" looks
        at ``team``; "search" and "all_mean" take every current agent, "random" none."""
        init = self.config.new_agent_init
        if init == "random":
            return []
        if init == "team_mean":
            teammates = [m for m in self.members if self.roster.team_of[m] == team]
            return teammates or self.members
        return self.members

    def _search_change(self, finish: bool = False, applies=None) -> RosterChange | None:
        """The "search" start: the next options (or final choices) the search asks for
        after an iteration (`ParallelStartSearch.step`, `StartSearch.step`); all final
        choices at once with ``finish`` (the few-shot budget ran out); or the given
        ``applies`` (an agent left or a module was removed)."""
        if self.search is None:
            return None
        if applies is None:
            applies = self.search.finish_now() if finish else self.search.step()
        restart = {agent: (self.search.mean_of[agent] if option == MEAN else [option])
                   for agent, option in applies}
        for agent, _ in applies:              # what the search says now wins
            self.pending_restart.pop(agent, None)
        self._skip_if_mixed(applies)
        event, explore, reset_seed = None, None, None
        if self.search.done:
            explore = True if self._search_acts_greedily() else None
            reset_seed = False if self._search_reset_seed() is not None else None
            event = self.event(
                "init_search", list(self.search.chosen), "search",
                chosen=dict(self.search.chosen), returns=self.search.summary(),
                design=self.search.design, options=list(self.search.options))
            self.search = None
        if not applies and event is None:
            return None
        # An agent that has chosen trains from now on.
        return RosterChange(restart=restart, freeze=bool(applies),
                            trainable=self.trainable_now(), explore=explore,
                            reset_seed=reset_seed,
                            events=[event] if event is not None else [])

    def nothing_trains(self) -> bool:
        """A few-shot phase in which every learning agent is still in its start search:
        learner updates would change nothing."""
        return self.phase == "few_shot" and not self.trainable_agents()

    def trainable_agents(self) -> list[str]:
        undecided = set(self.search.undecided()) if self.search is not None else set()
        return [a for a in self.learning if a not in undecided]

    def min_newcomer_rows(self) -> int:
        return max(1, min(MIN_NEWCOMER_ROWS,
                          self.config.num_steps_sampled_before_learning_starts))

    def replay_rows(self, replay):
        """Rows a learner batch may come from: during a few-shot phase only rows in which
        a learning agent is present (nothing else trains); None: all rows."""
        if self.phase != "few_shot" or not self.learning:
            return None
        return replay.rows_with_slots([self.slot_index[a] for a in self.learning])

    # ------------------------------------------------------------------ leaves
    def leave(self, agent_ids, *, mid_episode: bool = True,
              source: str = "python") -> RosterChange:
        """The agents leave (at once, or at the next reset); their modules are kept."""
        self._check_can_change()
        if isinstance(agent_ids, str):
            agent_ids = [agent_ids]
        agent_ids = list(agent_ids)
        trial = copy.deepcopy(self.roster)
        for aid in agent_ids:                  # all checks before anything changes
            trial.check_removable(aid)
            trial.members.discard(aid)
        self.roster = trial
        for aid in agent_ids:
            self.absent_since[aid] = self.episodes
        change = RosterChange(members=self.members, mid_episode=mid_episode,
                              events=[self.event("leave", agent_ids, source)])
        if self.search is not None:       # a leaver still in its start search ends it
            applies = [a for aid in agent_ids for a in self.search.leave(aid)]
            search = self._search_change(applies=applies)
            if search is not None:
                change.restart, change.freeze = search.restart, search.freeze
                change.trainable = search.trainable
                change.events += search.events
        return change

    def _long_absent_changes(self) -> Iterator[RosterChange]:
        after = self.config.remove_module_after_episodes
        if after is None:
            return
        for aid, since in sorted(self.absent_since.items()):
            if self.episodes - since >= after and aid in self.modules:
                self.modules.remove(aid)
                self.learning = [a for a in self.learning if a != aid]
                del self.absent_since[aid]
                self.pending_restart.pop(aid, None)
                search = self._search_change(applies=self.search.forget(aid)) \
                    if self.search is not None else None
                yield RosterChange(
                    remove_modules=[aid], restart=search.restart if search else {},
                    freeze=self.phase == "few_shot", trainable=self.trainable_now(),
                    events=[self.event("remove_module", [aid], "absence"),
                            *(search.events if search else [])])

    # ------------------------------------------------------------------ per iteration
    def observe_episodes(self, episodes, record_search: bool = True) -> None:
        """Finished episodes: counted, and the searching agents' own returns recorded
        (not those of a check's episodes: ``record_search=False``)."""
        self.episodes += len(episodes)
        if self.search is None or self.search.done or not record_search:
            return
        if self._skip_search_returns:
            self._skip_search_returns = False
            return
        searching = set(self.search.undecided())
        for ep in episodes:
            self.search.record_episode({a: e.get_return() for a, e in
                                        ep.agent_episodes.items() if a in searching})

    def due_schedule(self) -> Iterator[RosterChange]:
        """The changes of the schedule entries whose ``at_episode`` has been reached.

        A generator: each change is booked as it is yielded, and the caller applies it
        before asking for the next (a later join may reuse a module an earlier one built).
        """
        while self.next_entry < len(self.schedule) and \
                self.schedule[self.next_entry].at_episode <= self.episodes:
            entry = self.schedule[self.next_entry]
            self.next_entry += 1
            mid = entry.at_step is not None
            if entry.leave:
                yield self.leave(list(entry.leave), mid_episode=mid, source="schedule")
            for team, n in entry.join.items():
                yield self.join(team, n, mid_episode=mid, source="schedule")

    def iteration_end(self) -> Iterator[RosterChange]:
        """After every iteration: schedule entries that came due, a due "search" option,
        the end of a few-shot phase, long absences (a generator, as `due_schedule`)."""
        yield from self.due_schedule()
        change = self._search_change()
        if change is not None:
            yield change
        if self.phase == "few_shot" and self.phase_ends_at is not None and \
                self.episodes >= self.phase_ends_at:
            change = self._search_change(finish=True)
            if change is not None:
                yield change
            self.phase_ends_at = None
            if self.config.adaptation_mode == "few_shot_fine_tune":
                self.phase, self.learning = "fine_tune", []
                yield RosterChange(freeze=True, trainable=None,
                                   events=[self.event("fine_tune", [], "budget")])
            else:
                yield RosterChange(events=[self.event("few_shot_budget_spent",
                                                      self.learning, "budget")])
        yield from self._long_absent_changes()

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

    # ------------------------------------------------------------------ events
    def event(self, kind: str, ids, source: str, **extra) -> dict[str, Any]:
        return {"event": kind, "agents": list(ids), "source": source,
                "episode": self.episodes, "roster": self.members, **extra}

    def log(self, event: dict[str, Any], iteration: int) -> None:
        """Records an applied change's event (the algorithm knows the iteration)."""
        self.events.append({**event, "iteration": iteration})

    # ------------------------------------------------------------------ checkpoints
    def get_state(self) -> dict[str, Any]:
        return {"members": self.members, "modules": list(self.modules),
                "next_entry": self.next_entry,
                "episodes": self.episodes, "phase": self.phase,
                "phase_ends_at": self.phase_ends_at, "learning": list(self.learning),
                "absent_since": dict(self.absent_since), "events": list(self.events),
                "search": self.search.get_state() if self.search is not None else None,
                "pending_restart": dict(self.pending_restart),
                "check": self.check.get_state()}

    def check_state(self, state: dict[str, Any]) -> None:
        """A checkpoint's roster must fit this env (its slots); checked before a restore
        changes anything."""
        try:
            copy.deepcopy(self.roster).set_members(state["members"])
        except ValueError as err:
            raise ValueError(
                f"the checkpoint's roster {state['members']} does not fit this algorithm's "
                f"env (slots per team: {self.roster.capacity}): {err}. Build the algorithm "
                "with the checkpoint's env_config (its capacity) to restore it") from None

    def set_state(self, state: dict[str, Any], module_ids=None) -> None:
        """``module_ids``: the restored algorithm's modules (used where ``state`` is from a
        checkpoint that did not record them)."""
        self.roster.set_members(state["members"])
        modules = state.get("modules", module_ids)
        if modules is not None:
            self.modules = [m for m in modules if m != SHARED_MODULE_ID]
        self.next_entry = state["next_entry"]
        self.episodes = state["episodes"]
        self.phase = state["phase"]
        self.phase_ends_at = state["phase_ends_at"]
        self.learning = list(state["learning"])
        self.absent_since = dict(state["absent_since"])
        self.events = list(state["events"])
        self.pending_restart = dict(state.get("pending_restart") or {})
        self.check.set_state(state.get("check"))
        search = state.get("search")
        self.search = None if search is None else (
            ParallelStartSearch if search.get("design") == "parallel" else StartSearch
        ).from_state(search)
