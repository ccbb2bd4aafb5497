"""RoMA (MATD3-based) on RLlib's new API stack: `RoMAConfig` and the `RoMA` Algorithm.

Training loop (paper VI.B), one `training_step` = one cycle::

    sample env_steps_per_cycle (100) env steps from the env runners (or, with
      sample_while_learning, collect the ones sampled during the last cycle's updates
      and send the next request: `data/cycle_sampler.py`)
      → finished episodes → joint rows (every present agent side by side) → joint replay
    if replay ≥ num_steps_sampled_before_learning_starts:
      critic_updates_per_cycle (4) × learner_group.update(batch of 1024 joint rows)
          every policy_delay-th (2nd) update also steps the policies and the targets
      push all modules' weights (the shared one included) to every env runner
    DynamicAgentsCallback.on_train_result: schedule joins/leaves that came due, end of a
      few-shot phase, removal of long-absent modules (`roster/dynamic_agents.py`)

Agents join and leave through `RoMA.add_agents` / `RoMA.remove_agents`, the env's
``schedule`` or random ``dropout_prob``; see `roster/dynamic_agents.py` for the order of events
that guarantees a module exists on every env runner before its agent's first step.
"""

from __future__ import annotations

import difflib
import hashlib
import inspect
import logging

import numpy as np
from ray import cloudpickle
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.env_context import EnvContext
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    ENV_RUNNER_SAMPLING_TIMER,
    LEARNER_RESULTS,
    LEARNER_UPDATE_TIMER,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    SYNCH_WORKER_WEIGHTS_TIMER,
    TIMERS,
)

from rllib_roma.algorithms.roma.checkpointing import resume_state
from rllib_roma.algorithms.roma.checkpointing.checkpoint_checks import (
    check_checkpoint_class,
    read_roster_file,
    write_roster_file,
)
from rllib_roma.algorithms.roma.data.cycle_sampler import CycleSampler
from rllib_roma.algorithms.roma.data.joint_episodes import EpisodeAssembler, episode_to_rows
from rllib_roma.algorithms.roma.data.joint_replay_buffer import JointReplayBuffer
from rllib_roma.algorithms.roma.default_roma_rl_module import (
    NOT_AN_AGENT,
    SHARED_MODULE_ID,
    agent_module_spec,
    env_model_config,
    map_agent_to_own_module,
    roma_module_spec,
)
from rllib_roma.algorithms.roma.roma_settings import (
    DYNAMIC_AGENTS_SETTINGS,
    RLLIB_CHECKS,
    TRAINING_SETTINGS,
    Setting,
    check_settings,
    docstring,
    set_provided,
)
from rllib_roma.algorithms.roma.roster.dynamic_agents import (
    DynamicAgents,
    RosterChange,
    initial_members,
)
from rllib_roma.algorithms.roma.roster.dynamic_agents_callback import (
    PLACEHOLDER_STEPS_KEY,
    DynamicAgentsCallback,
)
from rllib_roma.algorithms.roma.roster.roster_sync import (
    apply_to_learners,
    apply_to_runners,
    push_weights,
    set_env_config,
    sync_restarted_runners,
)
from rllib_roma.core.schedule import split_by_applier

logger = logging.getLogger(__name__)
#: Reset observations the agents' behaviour is read on (`RoMA._identity_vectors`).
IDENTITY_PROBE_RESETS = 64
IDENTITY_PROBE_SEED = 7_000_000

#: RoMA's named settings (and `MAACConfig`'s) in `roma_settings.py`: one table with each
#: default, check and doc.
_TRAINING_NAMES = frozenset(s.name for s in TRAINING_SETTINGS)
_DYNAMIC_AGENTS_NAMES = frozenset(s.name for s in DYNAMIC_AGENTS_SETTINGS)
#: Probe envs of this process, by (creator, env config); the oldest goes first.
_PROBE_ENVS: dict = {}
_MAX_PROBE_ENVS = 8


class RoMAConfig(AlgorithmConfig):
    """Config for `RoMA`.

    .. code-block:: python

        from rllib_roma import RoMAConfig

        config = (RoMAConfig()
                  .environment("finding_home", env_config={"num_green": 2, "num_red": 2})
                  .training(tau=0.01, embedding_dim=8))
        algo = config.build_algo()
        print(algo.train())

    Each agent id of the env gets its own module (id == agent id); a ``__shared__`` module
    owns every shared layer. Unless ``.multi_agent(...)`` is set explicitly, the policies
    are the agents present at the env's first reset (set when the algorithm is built).
    Agents joining and leaving later: ``.dynamic_agents(...)``, `RoMA.add_agents`,
    `RoMA.remove_agents`, or a ``schedule`` in ``env_config`` (applied by the algorithm,
    see `roster/dynamic_agents.py`). Every setting: docs/settings.md.
    """

    #: Each agent its own token feature extractor (MATD3Attention); RoMA shares them.
    per_agent_encoders = False
    #: Agents the env starts on its own act through a type-agnostic placeholder until
    #: their modules exist (`NEWCOMER_MODULE_ID`): RoMA's shared policy can; the
    #: baselines' per-agent parts cannot.
    takes_env_started_joins = True
    #: The settings this config's builder methods take beside RLlib's, and validate.
    SETTINGS: tuple[Setting, ...] = TRAINING_SETTINGS + DYNAMIC_AGENTS_SETTINGS

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or RoMA)
        for setting in self.SETTINGS:
            setattr(self, setting.name, setting.default)
        #: Whether ``agent_schedule`` holds the entries `environment` took from
        #: ``env_config["schedule"]`` (a later env schedule replaces them; one given
        #: through `dynamic_agents` as well is refused).
        self._agent_schedule_from_env_config = False
        self.callbacks_class = [DynamicAgentsCallback]
        self.gamma = 0.99
        self.train_batch_size_per_learner = 1024
        self.grad_clip = 0.5
        self.grad_clip_by = "global_norm"
        self.rollout_fragment_length = "auto"
        # Several envs per runner, stepped together: one batched policy pass serves all of
        # them (RLlib's default is 1). 4 is what the learning benchmarks measure with.
        self.num_envs_per_env_runner = 4
        # One remote env runner: it samples while the driver's learner updates
        # (`sample_while_learning`); 0 steps envs in the driver between updates.
        self.num_env_runners = 1
        self.min_sample_timesteps_per_iteration = 0
        self.min_time_s_per_iteration = None
        self.lr = None
        # Fault tolerance (`.fault_tolerance()`), on by default: a crashed env runner is
        # restarted and gets every module, the learner's weights and the current roster
        # before it samples again (`RoMA.restore_env_runners`); an env whose step raises is
        # rebuilt inside its runner (its unfinished episode is dropped, not replayed). RLlib
        # waits 60 s before a restart; 5 s keeps a short run going.
        self.restart_failed_env_runners = True
        self.restart_failed_sub_environments = True
        self.max_num_env_runner_restarts = 1000
        self.delay_between_env_runner_restarts_s = 5.0

    # ------------------------------------------------------------------ builder methods
    def training(
        self, *,
        hidden_dim: int = NotProvided,
        embedding_dim: int = NotProvided,
        num_heads: int = NotProvided,
        policy_feature_dim: int = NotProvided,
        value_feature_dim: int = NotProvided,
        block_hidden_dim: int = NotProvided,
        num_blocks: int | None = NotProvided,
        use_id_embedding: bool = NotProvided,
        ensemble_heads: bool = NotProvided,
        token_encoder_dtype: str = NotProvided,
        replay_capacity: int = NotProvided,
        env_steps_per_cycle: int = NotProvided,
        critic_updates_per_cycle: int = NotProvided,
        policy_delay: int = NotProvided,
        tau: float = NotProvided,
        actor_lr: float = NotProvided,
        critic_lr: float = NotProvided,
        selector_lr: float | None = NotProvided,
        gumbel_temperature: float = NotProvided,
        policy_regularization: float = NotProvided,
        reward_mode: str = NotProvided,
        num_steps_sampled_before_learning_starts: int = NotProvided,
        sample_while_learning: bool | None = NotProvided,
        exploration_initial_epsilon: float = NotProvided,
        exploration_final_epsilon: float = NotProvided,
        exploration_timesteps: int = NotProvided,
        exploration_noise: float = NotProvided,
        target_noise: float = NotProvided,
        target_noise_clip: float = NotProvided,
        checkpoint_replay: bool = NotProvided,
        **kwargs,
    ) -> RoMAConfig:
        own = {name: value for name, value in locals().items() if name in _TRAINING_NAMES}
        _check_rllib_names("training", kwargs, AlgorithmConfig.training, _TRAINING_NAMES)
        super().training(**kwargs)
        set_provided(self, own)
        return self

    training.__doc__ = docstring(
        "RoMA's training settings (below), and every `AlgorithmConfig.training` one "
        "(``gamma``, ``train_batch_size_per_learner``, ``grad_clip``, ...).",
        TRAINING_SETTINGS)

    def dynamic_agents(
        self, *,
        few_shot_episodes: int = NotProvided,
        adaptation_mode: str = NotProvided,
        new_agent_init: str = NotProvided,
        init_search_design: str = NotProvided,
        init_search_total_episodes: int = NotProvided,
        init_search_episodes: int = NotProvided,
        init_search_explore: bool = NotProvided,
        init_search_common_seeds: bool = NotProvided,
        few_shot_lr: float | None = NotProvided,
        few_shot_lr_full_up_to: int | None = NotProvided,
        few_shot_lr_warmup_updates: int = NotProvided,
        few_shot_lr_half_life_updates: int = NotProvided,
        few_shot_trust_radius: float | None = NotProvided,
        few_shot_check_episodes: int = NotProvided,
        few_shot_restore_lr_factor: float = NotProvided,
        few_shot_actor_loss: str = NotProvided,
        newcomer_embedding_bound: str = NotProvided,
        hide_newcomer_embedding: bool | None = NotProvided,
        reveal_newcomer_embedding: bool = NotProvided,
        remove_module_after_episodes: int | None = NotProvided,
        agent_schedule: list | None = NotProvided,
        **unknown,
    ) -> RoMAConfig:
        if unknown:
            raise ValueError(f"unknown dynamic_agents setting(s) {sorted(unknown)}; allowed: "
                             f"{sorted(s.name for s in DYNAMIC_AGENTS_SETTINGS)}")
        if agent_schedule not in (NotProvided, None) and self._agent_schedule_from_env_config \
                and self.agent_schedule:
            raise _schedule_given_twice()
        set_provided(self, {name: value for name, value in locals().items()
                            if name in _DYNAMIC_AGENTS_NAMES})
        if agent_schedule is not NotProvided:
            self._agent_schedule_from_env_config = False
        return self

    dynamic_agents.__doc__ = docstring(
        "Agents joining and leaving (paper V). The joins and leaves themselves: "
        "`RoMA.add_agents` / `RoMA.remove_agents`, a schedule, or the env's own arrivals.",
        DYNAMIC_AGENTS_SETTINGS)

    def environment(self, env=NotProvided, *, env_config=NotProvided, **kwargs) -> RoMAConfig:
        """RLlib's, and the env's roster ``schedule`` taken over: its entries without
        ``"by": "env"`` go to ``agent_schedule``, applied from the driver (modules first,
        ``at_episode`` counting the algorithm's episodes); those with ``"by": "env"`` stay
        in each env copy (env-started joins, which the placeholder serves until the driver
        adopts them: `DynamicAgents.adopt`)."""
        super().environment(env, env_config=env_config, **kwargs)
        if env_config is NotProvided or "schedule" not in (env_config or {}):
            return self
        ours, envs_own = split_by_applier(self.env_config.pop("schedule"))
        if ours and self.agent_schedule is not None \
                and not self._agent_schedule_from_env_config:
            raise _schedule_given_twice()
        if ours or self._agent_schedule_from_env_config:
            self.agent_schedule = ours or None
            self._agent_schedule_from_env_config = bool(ours)
        if envs_own:
            self.env_config["schedule"] = envs_own
        return self

    def callbacks(self, callbacks_class=NotProvided, **kwargs) -> RoMAConfig:
        """RLlib's, with `DynamicAgentsCallback` kept first: ``.callbacks(MyCallback)``
        replaces RLlib's list, and RoMA's roster runs before the user's callbacks see a
        result."""
        super().callbacks(callbacks_class, **kwargs)
        classes = self.callbacks_class if isinstance(self.callbacks_class, list | tuple) \
            else [self.callbacks_class]
        self.callbacks_class = [DynamicAgentsCallback, *(
            c for c in classes if c is not DynamicAgentsCallback and c is not RLlibCallback)]
        return self

    def with_agent_policies(self) -> RoMAConfig:
        """This config with one policy per initial agent plus ``__shared__``, each agent
        mapped to its own module, unless ``.multi_agent(...)`` set them: what `RoMA`
        builds from (`RoMA.__init__`). A copy; this config is not changed."""
        config = self.copy(copy_frozen=False)
        if not config.is_multi_agent:
            agents = config.initial_agent_ids()
            config.multi_agent(policies=[SHARED_MODULE_ID, *agents],   # ordered, see there
                               policy_mapping_fn=map_agent_to_own_module,
                               policies_to_train=None)
        return config

    # ------------------------------------------------------------------ env facts
    def make_probe_env(self, extra_env_config: dict | None = None):
        """One env instance built as the env runners build theirs, to read its spaces
        (``extra_env_config``: on top of ``env_config``, e.g. to validate a schedule).

        Built once per creator and env config in a process (`_PROBE_ENVS`): a probe is
        only read, so one is enough however often the config asks for it.
        """
        from ray.tune.registry import ENV_CREATOR, _global_registry

        env_config = {**(self.env_config or {}), **(extra_env_config or {})}
        if isinstance(self.env, str) and _global_registry.contains(ENV_CREATOR, self.env):
            creator = _global_registry.get(ENV_CREATOR, self.env)   # a new copy each time
            which = (self.env, hashlib.sha256(cloudpickle.dumps(creator)).hexdigest())
        elif isinstance(self.env, type):
            creator = which = self.env
        else:
            raise ValueError(f"env {self.env!r} is not allowed; use a registered name (e.g. "
                             "'finding_home', 'predator_prey') or a MultiAgentEnv class")
        key = (which, repr(env_config))
        if key not in _PROBE_ENVS:
            while len(_PROBE_ENVS) >= _MAX_PROBE_ENVS:
                _PROBE_ENVS.pop(next(iter(_PROBE_ENVS)))
            _PROBE_ENVS[key] = creator(EnvContext(env_config, worker_index=0))
        return _PROBE_ENVS[key]

    def roma_model_config(self, env=None) -> dict:
        env = env or self.make_probe_env()
        mc = env_model_config(env)
        num_blocks = self.num_blocks if self.num_blocks is not None else len(mc["agent_types"])
        mc.update({s.name: getattr(self, s.name) for s in self.SETTINGS if s.model})
        mc["num_blocks"] = num_blocks
        mc["per_agent_encoders"] = self.per_agent_encoders
        return mc

    def initial_agent_ids(self, env=None) -> list[str]:
        """The agents with a module from the start: the env's roster before any reset
        (`initial_members`; a reset could already bring an env-started arrival). In slot
        order: modules are built, and the baselines' encoders rebuilt on a join, in this
        order from the seeded torch RNG, and a set's order changes with PYTHONHASHSEED."""
        env = env or self.make_probe_env()
        if self.is_multi_agent and self.policies:
            ids = [p for p in self.policies if p not in NOT_AN_AGENT]
        else:
            ids = initial_members(env)
        slot = {a: i for i, a in enumerate(env.possible_agents)}
        return sorted(ids, key=lambda a: slot.get(a, len(slot)))

    @property
    def overlaps_sampling(self) -> bool:
        """Whether sampling runs during the updates (``sample_while_learning``, resolved)."""
        if self.sample_while_learning is None:
            return self.num_env_runners >= 1
        return self.sample_while_learning

    @property
    def hides_newcomer_embedding(self) -> bool:
        """Whether a few-shot phase hides its learners' trained policy embeddings from the
        others (``hide_newcomer_embedding``, resolved: None is each mode's own pick)."""
        if self.hide_newcomer_embedding is None:
            return self.adaptation_mode == "few_shot"
        return self.hide_newcomer_embedding

    def get_rollout_fragment_length(self, worker_index: int = 0) -> int:
        """"auto": each `sample()` of every env runner together gives env_steps_per_cycle."""
        if self.rollout_fragment_length == "auto":
            envs = max(1, self.num_env_runners) * self.num_envs_per_env_runner
            return max(1, -(-self.env_steps_per_cycle // envs))
        return self.rollout_fragment_length

    # ------------------------------------------------------------------ RLlib hooks
    def get_multi_rl_module_spec(self, *, env=None, spaces=None, inference_only=False,
                                 **kwargs):
        probe = self.make_probe_env()
        mc = self.roma_model_config(probe)
        agents = self.initial_agent_ids(probe)
        first = probe.possible_agents[0]
        newcomer = None
        if self.takes_env_started_joins:
            from rllib_roma.algorithms.roma.torch.default_roma_torch_rl_module import (
                RoMANewcomerModule,
            )

            newcomer = RoMANewcomerModule
        return roma_module_spec(mc, agents, probe.observation_spaces[first],
                                probe.action_spaces[first], inference_only,
                                classes=self.module_classes(), newcomer_class=newcomer)

    def module_classes(self):
        """(shared, agent, multi) RLModule classes of this algorithm (a baseline's config
        names its own)."""
        from rllib_roma.algorithms.roma.torch.default_roma_torch_rl_module import (
            RoMAAgentModule,
            RoMAMultiRLModule,
            RoMASharedModule,
        )

        return RoMASharedModule, RoMAAgentModule, RoMAMultiRLModule

    def get_default_rl_module_spec(self):
        # RLlib's `rl_module_spec` property asks for a single-module default; the real
        # spec (shared + one module per agent) comes from `get_multi_rl_module_spec`.
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        from rllib_roma.algorithms.roma.torch.default_roma_torch_rl_module import (
            RoMAAgentModule,
        )

        return RLModuleSpec(module_class=RoMAAgentModule)

    def get_default_learner_class(self):
        from rllib_roma.algorithms.roma.torch.roma_torch_learner import RoMATorchLearner

        return RoMATorchLearner

    def validate(self) -> None:
        """Checks, changes nothing: every setting against its table entry, then what
        settings and the env must agree on (one probe env)."""
        check_settings(self, (*self.SETTINGS, *RLLIB_CHECKS))
        if self.newcomer_embedding_bound != "none" and not self.use_id_embedding:
            raise ValueError(
                f"newcomer_embedding_bound={self.newcomer_embedding_bound!r} is not allowed "
                "with use_id_embedding=False: there is no ID embedding to bound; allowed: "
                "'none'")
        if self.few_shot_restore_lr_factor != 1.0 and (
                not self.few_shot_check_episodes or self.few_shot_lr is None):
            why = "few_shot_check_episodes=0: nothing is restored" \
                if not self.few_shot_check_episodes else \
                "few_shot_lr=None: the phase keeps the normal rates, which it does not cut"
            raise ValueError(f"few_shot_restore_lr_factor={self.few_shot_restore_lr_factor!r} "
                             f"is not allowed with {why}; allowed: 1.0")
        if self.hidden_dim % self.num_heads:
            raise ValueError(f"hidden_dim={self.hidden_dim} must be divisible by num_heads="
                             f"{self.num_heads} (multi-head attention)")
        if self.sample_while_learning and self.num_env_runners < 1 and not self.in_evaluation:
            raise ValueError(
                "sample_while_learning=True needs num_env_runners >= 1 (a remote env runner "
                f"samples while the learner updates); got num_env_runners="
                f"{self.num_env_runners}: set .env_runners(num_env_runners=1) or "
                "sample_while_learning=False")
        if self.total_train_batch_size > self.replay_capacity:
            raise ValueError(
                f"train_batch_size_per_learner={self.train_batch_size_per_learner} × "
                f"{max(self.num_learners, 1)} learner(s) is larger than replay_capacity="
                f"{self.replay_capacity}; allowed: batch × learners <= capacity")
        classes = self.callbacks_class if isinstance(self.callbacks_class, list) else []
        if not classes or classes[0] is not DynamicAgentsCallback:
            raise ValueError(
                f"callbacks_class={self.callbacks_class!r} is not allowed: RoMA's "
                "DynamicAgentsCallback must come first (it drives joins and leaves); set "
                "callbacks with .callbacks(...), which keeps it first")
        self._validate_env_schedule()
        # One probe env, with the algorithm's schedule too: the env validates every entry.
        own = list(self.env_config.get("schedule") or [])
        schedule = [*(self.agent_schedule or []), *own]
        probe = self.make_probe_env({"schedule": schedule} if schedule else {})
        mc = self.roma_model_config(probe)       # env spaces: entity tokens, actions
        self.check_env_model_config(mc)
        super().validate()

    def check_env_model_config(self, mc: dict) -> None:
        """What this algorithm needs of the env (``mc``: `roma_model_config`); a baseline
        adds its own."""
        if mc["continuous"] and not self.normalize_actions:
            # The policy acts in [-1, 1]; RLlib's NormalizeAndClipActions connector maps
            # that onto the Box (`connectors/module_to_env/normalize_and_clip_actions.py`).
            raise ValueError(
                "normalize_actions=False is not allowed with Box actions: RoMA's tanh "
                "policy acts in [-1, 1] and RLlib maps that onto the action space's bounds "
                "only with .environment(normalize_actions=True) (the default)")

    def _validate_env_schedule(self) -> None:
        """The env's own schedule holds only entries that the envs apply: `environment`
        moved the others to ``agent_schedule``."""
        env_config = self.env_config or {}
        ours, envs_own = split_by_applier(env_config.get("schedule"))
        if ours:
            raise ValueError(
                f"env_config['schedule'] holds {len(ours)} entries that the algorithm applies"
                ", set after .environment(): give the schedule with .environment(env_config="
                "{'schedule': [...]}) or .dynamic_agents(agent_schedule=[...])")
        if not self.takes_env_started_joins and (env_config.get("arrival_prob") or envs_own):
            raise ValueError(
                f"{type(self).__name__[:-len('Config')]} takes no joins that the env starts "
                "(arrival_prob > 0, schedule entries with by='env'): its per-agent parts "
                "have no type-agnostic placeholder; use RoMA, or joins the algorithm starts "
                "(add_agents, schedule entries without 'by')")


def _schedule_given_twice() -> ValueError:
    return ValueError("a roster schedule is given twice (env_config['schedule'] and "
                      "dynamic_agents(agent_schedule=...)); give one")


def _check_rllib_names(method: str, kwargs: dict, rllib_method, own_names) -> None:
    """One error naming an unknown keyword and the closest allowed ones (RLlib's own
    method would raise a bare TypeError without the list)."""
    rllib_names = set(inspect.signature(rllib_method).parameters) - {"self", "kwargs"}
    unknown = sorted(set(kwargs) - rllib_names)
    if unknown:
        allowed = sorted(set(own_names) | rllib_names)
        close = {k: difflib.get_close_matches(k, allowed, n=3) for k in unknown}
        raise ValueError(f"unknown {method} setting(s) {unknown}; closest allowed: {close} "
                         "(every setting: docs/settings.md)")


class RoMA(Algorithm):
    """RoMA: MATD3 with attention, ID embeddings and ensemble heads (paper IV–VI)."""

    #: Size of the replay in the last checkpoint (``checkpoint_replay``), MB; None: none.
    checkpoint_replay_mb: float | None = None

    def __init__(self, config=None, env=None, **kwargs):
        """RLlib's, from `RoMAConfig.with_agent_policies` of ``config`` (an
        `AlgorithmConfig` or, from Tune, a dict): the policies come from the env's roster
        when the algorithm is built, so that ``validate()`` only checks."""
        default = self.get_default_config()
        if config is None:
            config = default
        elif isinstance(config, dict):         # as `Algorithm.__init__` reads a dict
            config = default.from_state(config) if "class" in config \
                else default.update_from_dict(config)
        elif not isinstance(config, type(default)):
            config = default.update_from_dict(config.to_dict())
        super().__init__(config=config.with_agent_policies(), env=env, **kwargs)

    @classmethod
    def get_default_config(cls) -> RoMAConfig:
        return RoMAConfig()

    def _set_up_metrics(self) -> None:
        """RoMA's own parts (replay, sampler, roster), built inside `Algorithm.setup`.

        Why here: RLlib calls the ``on_algorithm_init`` callbacks as the last step of
        `Algorithm.setup`, right after ``_set_up_metrics()`` (ray 2.60). Built in an
        overridden ``setup()`` after ``super().setup()`` they would not exist yet when such a
        callback runs (e.g. one that restores a
        checkpoint: `rllib train --restore`), and would overwrite what it restored.
        """
        super()._set_up_metrics()
        probe = self.config.make_probe_env()
        mc = self.config.roma_model_config(probe)
        self.roma_model_config = mc
        self.replay = JointReplayBuffer(self.config.replay_capacity, mc["num_agent_slots"],
                                        mc["num_tokens"], mc["token_dim"],
                                        seed=self.config.seed,
                                        action_dim=mc["num_actions"] if mc["continuous"]
                                        else None)
        self._assembler = EpisodeAssembler()
        self._env_started: set[str] = set()      # ids reported since the last update
        self._sampler = CycleSampler(self.env_runner_group, self.config.env_steps_per_cycle,
                                     self.config.sample_timeout_s)
        self.dynamic_agents = DynamicAgents(self.config, probe, self.config.policies,
                                            mc["slot_index"],
                                            identity_vectors=self._identity_vectors)

    def _identity_vectors(self, module_ids) -> dict:
        """Each agent's behaviour as one vector, for label-free option clusters: the
        action probabilities of one observer wearing that agent's own parameters, on
        `IDENTITY_PROBE_RESETS` reset observations of the probe env
        (`RoMATorchLearner.identity_signatures`, first learner: all hold the same
        weights). Behaviour, not the raw parameters: agents of one type need not have
        nearby embeddings (pretrained 2g2r seeds 10/11: same-team and cross-team
        embedding distances overlap), but they act alike."""
        env = self.dynamic_agents.probe_env
        module_ids = list(module_ids)
        obs_rows, observer = [], None
        for i in range(IDENTITY_PROBE_RESETS):
            obs, _ = env.reset(seed=IDENTITY_PROBE_SEED + i)
            if observer is None:
                present = [m for m in module_ids if m in obs] or \
                    [m for m in self.dynamic_agents.modules if m in obs]
                if not present:
                    raise RuntimeError("no agent with a module plays in the probe env's "
                                       "reset; cannot read the agents' behaviour")
                observer = present[0]
            obs_rows.append(obs[observer])
        tokens = np.stack([np.asarray(o["tokens"]) for o in obs_rows])
        mask = np.stack([np.asarray(o["mask"]) for o in obs_rows])
        result = next(iter(self.learner_group.foreach_learner(
            lambda lrn, _c=tuple(module_ids), _o=observer, _t=tokens, _m=mask:
            lrn.identity_signatures(_c, _o, _t, _m))))
        if not result.ok:
            raise result.get()
        return result.get()

    def restore_env_runners(self, env_runner_group) -> list[int]:
        """RLlib's restore, then the current roster on the restarted runners.

        Ray restarts a crashed runner actor with the arguments it was *first* built with
        (the roster of that time); RLlib's restore (`Algorithm.restore_env_runners`, ray
        2.60) then adds the missing modules and sets the learner's weights. Here each restarted
        runner also
        gets today's ``env_config`` (members) and rebuilds its envs from it, and inside a
        parallel start search the search's greedy episodes and common reset seeds — all
        before ``on_env_runners_recreated`` runs and before the runner samples again.
        """
        restored = super().restore_env_runners(env_runner_group)
        if restored:             # (the crashed runner's open chunks: `EpisodeAssembler`)
            dyn = self.dynamic_agents
            sync_restarted_runners(env_runner_group, restored, self.config.env_config,
                                   **dyn.search_runner_settings())
            dyn.log(dyn.event("env_runners_restored", [], "fault_tolerance",
                              runners=list(restored)), self.training_iteration)
        return restored

    def _runner_groups(self) -> list:
        """The training env runners and, if configured, the evaluation ones."""
        return [g for g in (self.env_runner_group,
                            getattr(self, "eval_env_runner_group", None)) if g is not None]

    def _agent_spec(self, inference_only: bool):
        return agent_module_spec(self.roma_model_config, self.dynamic_agents.probe_env,
                                 inference_only=inference_only,
                                 module_class=self.config.module_classes()[1])

    def _few_shot_lr(self, trainable) -> float | None:
        """The phase's lr for the agents in ``trainable``: `few_shot_lr`, scaled down by
        `few_shot_lr_full_up_to` / their number where more of them learn at once."""
        lr, full_up_to = self.config.few_shot_lr, self.config.few_shot_lr_full_up_to
        if lr is None or full_up_to is None or not trainable or len(trainable) <= full_up_to:
            return lr
        return lr * full_up_to / len(trainable)

    def _apply_roster_change(self, change) -> None:
        """Carries a `RosterChange` that `DynamicAgents` made: to the learner(s), the
        driver's config and every env runner (`roster_sync`), then removals and the
        event log. The one place where a roster change meets the running algorithm."""
        if change.members is not None or change.new_agents or change.remove_modules:
            self.finish_in_flight_sampling()       # those episodes belong to the old roster
        weights = None
        if change.new_agents or change.restart or change.freeze:
            specs = {aid: self._agent_spec(inference_only=False)
                     for aid in change.new_agents}
            weights = apply_to_learners(self.learner_group, change, specs,
                                        self._few_shot_lr(change.trainable),
                                        configs=(self.config, self.learner_group.config))
        if change.members is not None:
            set_env_config(self.config, {**self.config.env_config,
                                         "members": change.members})
        runner_specs = {aid: self._agent_spec(inference_only=True)
                        for aid in change.new_agents}
        apply_to_runners(self._runner_groups(), runner_specs, weights, change.members,
                         change.mid_episode, explore=change.explore,
                         reset_seed=change.reset_seed)
        for module_id in change.remove_modules:
            self.remove_module(module_id)
            # RLlib resets the runners' ongoing episodes on `Algorithm.remove_module`
            # (ray 2.60): their open chunks never finish.
            self.drop_open_episodes()
        for event in change.events:
            self.dynamic_agents.log(event, self.training_iteration)

    # ------------------------------------------------------------------ agents join / leave
    def add_agents(self, team: str, count: int = 1, *, mid_episode: bool = False) -> list[str]:
        """Adds ``count`` agents of ``team`` (lowest free slots) and returns their ids.

        A new id gets its module on the learner(s) and every env runner before its first
        step, then a few-shot phase starts (`RoMAConfig.dynamic_agents`). An id whose
        module was kept (it left earlier) simply returns. They join at the envs' next
        reset, or during the running episodes with ``mid_episode=True``.
        """
        change = self.dynamic_agents.join(team, count, mid_episode=mid_episode)
        self._apply_roster_change(change)
        return change.events[0]["agents"]

    def remove_agents(self, agent_ids, *, mid_episode: bool = True) -> None:
        """The agents leave: at once (``mid_episode=True``) or at the envs' next reset.
        Their modules are kept (see ``remove_module_after_episodes``)."""
        self._apply_roster_change(self.dynamic_agents.leave(agent_ids, mid_episode=mid_episode))

    def update_roster(self) -> None:
        """After an iteration (`DynamicAgentsCallback`): agents the env started on its
        own (reported by the env runners), schedule entries that came due, a due
        start-search option, the end of a few-shot phase, long absences."""
        reported, self._env_started = sorted(self._env_started), set()
        if reported:
            change = self.dynamic_agents.adopt(reported)
            if change is not None:
                self._apply_roster_change(change)
        for change in self.dynamic_agents.iteration_end():
            self._apply_roster_change(change)

    def load_module_weights(self, weights: dict) -> None:
        """Loads {module_id: state dict} (e.g. ``learner_group.get_state(...)`` of a model
        trained elsewhere) into the learner(s) and pushes them to every env runner."""
        unknown = sorted(set(weights) - set(self.config.policies))
        if unknown:
            raise ValueError(f"weights for module id(s) {unknown} that this algorithm does "
                             f"not have; its modules: {sorted(self.config.policies)}")
        from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE

        self.learner_group.set_state({COMPONENT_LEARNER: {COMPONENT_RL_MODULE: weights}})
        self.push_weights()

    def push_weights(self) -> None:
        """The learner's weights of every module to every env runner (training and
        evaluation), applied for sure: RLlib's own sync skips a runner that thinks it has
        them (`roster_sync`)."""
        push_weights(self.learner_group, self._runner_groups())

    def _ingest(self, episodes, env_runner_results, record_search: bool = True) -> list:
        """Sampled episode chunks → metrics, finished episodes → replay rows; returns the
        finished episodes."""
        self.metrics.aggregate(env_runner_results, key=ENV_RUNNER_RESULTS)
        # Env-started joins the runners reported (`DynamicAgentsCallback`); taken up after
        # the iteration, in `update_roster`. Two runners reporting one id: one module.
        for runner_result in env_runner_results:
            self._env_started.update(_reported_newcomers(runner_result))
        finished = self._assembler.add(episodes)
        for episode in finished:
            self.replay.add_rows(episode_to_rows(episode, self.roma_model_config["slot_index"]))
        self.dynamic_agents.observe_episodes(finished, record_search=record_search)
        self.metrics.log_value("replay_rows", len(self.replay), window=1)
        # Unfinished episodes of a crashed runner or rebuilt env: dropped, and counted here.
        self.metrics.log_value("dropped_incomplete_episodes",
                               self._assembler.dropped_episodes, window=1)
        if self.checkpoint_replay_mb is not None:     # the last checkpoint's replay size
            self.metrics.log_value("checkpoint_replay_mb", self.checkpoint_replay_mb,
                                   window=1)
        return finished

    def finish_in_flight_sampling(self) -> None:
        """Collects a request sent during the last cycle (``sample_while_learning``) into
        the replay: called before the roster or the module set changes."""
        if self._sampler.in_flight:
            self._ingest(*self._sampler.drain())

    def drop_open_episodes(self) -> None:
        """Forgets unfinished episode chunks (after RLlib reset the runners' episodes)."""
        self._assembler.drop_all()

    def get_state(self, components=None, *, not_components=None, **kwargs):
        """RLlib's state, the roster (`DynamicAgents`), random and env states
        (`resume_state.py`) and, with ``checkpoint_replay``, the replay buffer."""
        state = super().get_state(components, not_components=not_components, **kwargs)
        if self._check_component("dynamic_agents", components, not_components):
            state["dynamic_agents"] = self.dynamic_agents.get_state()
        if self._check_component("resume_state", components, not_components):
            state["resume_state"] = resume_state.capture(self.env_runner_group, self.replay)
        if self.config.checkpoint_replay and \
                self._check_component("replay", components, not_components):
            state["replay"] = self.replay.to_bytes()
            self.checkpoint_replay_mb = round(len(state["replay"]) / 2**20, 3)
            logger.info("RoMA checkpoint: replay of %d rows, %.1f MB compressed",
                        len(self.replay), self.checkpoint_replay_mb)
        return state

    @classmethod
    def from_checkpoint(cls, path, filesystem=None, **kwargs):
        """RLlib's, after checking that ``path`` is a checkpoint of this algorithm."""
        if filesystem is None:
            check_checkpoint_class(path, cls)
        return super().from_checkpoint(path, filesystem, **kwargs)

    def save_to_path(self, path=None, *, state=None, filesystem=None, use_msgpack=False):
        """RLlib's checkpoint, plus ``roster.json`` (members, modules, phase): readable
        without unpickling, and checked before a restore changes anything."""
        path = super().save_to_path(path, state=state, filesystem=filesystem,
                                    use_msgpack=use_msgpack)
        if filesystem is None and "://" not in str(path):
            write_roster_file(path, self.dynamic_agents.get_state())
        return path

    def restore_from_path(self, path, *, component=None, filesystem=None, **kwargs):
        """RLlib's, after checking that ``path`` is a checkpoint of this algorithm whose
        roster fits this env (RLlib restores the learners and runners before the
        algorithm's own state, so a misfit found later would leave a mixed state)."""
        if component is None and filesystem is None:
            check_checkpoint_class(path, type(self))
            roster = read_roster_file(path)
            if roster is not None:
                self.dynamic_agents.check_state(roster)
        return super().restore_from_path(path, component=component, filesystem=filesystem,
                                         **kwargs)

    def set_state(self, state) -> None:
        if "dynamic_agents" in state:          # before anything changes
            self.dynamic_agents.check_state(state["dynamic_agents"])
        self._sampler.discard()                  # sampled for the run being replaced
        super().set_state(state)
        if "replay" in state:
            self.replay.load_bytes(state["replay"])
        if "dynamic_agents" in state:          # same phase, budget and frozen set
            self.dynamic_agents.set_state(state["dynamic_agents"],
                                          module_ids=list(self.config.policies))
            self._apply_roster_change(self.dynamic_agents.freeze_change())
            self._apply_roster_change(self.dynamic_agents.roster_change())
        if "resume_state" in state:
            resume_state.restore(self.env_runner_group, self.replay, state["resume_state"])

    def training_step(self) -> None:
        cfg = self.config
        # Entries at episode 0 (and any a restored state left due): here rather than in
        # setup(), so that a checkpoint's state (set after setup) is not applied twice.
        for change in self.dynamic_agents.due_schedule():
            self._apply_roster_change(change)
        start = self.dynamic_agents.pending_start()     # a parallel search's first options
        if start is not None:
            self._apply_roster_change(start)
        if self.dynamic_agents.check.unchecked(self.dynamic_agents.checked_agents()):
            self._check_newcomers()                 # their start: the first best
        overlap = cfg.overlaps_sampling and self.dynamic_agents.overlap_allowed()
        with self.metrics.log_time((TIMERS, ENV_RUNNER_SAMPLING_TIMER)):
            episodes, env_runner_results = self._sampler.next_cycle(overlap)
        self._ingest(episodes, env_runner_results)

        if len(self.replay) < max(cfg.num_steps_sampled_before_learning_starts, 1):
            return
        # During a few-shot phase only rows with a joining agent carry a gradient.
        rows = self.dynamic_agents.replay_rows(self.replay)
        if rows is not None and (len(rows) < self.dynamic_agents.min_newcomer_rows()
                                 or self.dynamic_agents.nothing_trains()):
            return
        lifetime = self.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME),
                                     default=0)
        for _ in range(cfg.critic_updates_per_cycle):
            # `train_batch_size_per_learner` rows for each learner: the learner group
            # splits one batch among its learners (`TrainingData.shard`, ray 2.60).
            batch = self.replay.sample(cfg.total_train_batch_size, rows)
            ma_batch = MultiAgentBatch({SHARED_MODULE_ID: SampleBatch(batch)},
                                       env_steps=cfg.total_train_batch_size)
            with self.metrics.log_time((TIMERS, LEARNER_UPDATE_TIMER)):
                results = self.learner_group.update(
                    batch=ma_batch, timesteps={NUM_ENV_STEPS_SAMPLED_LIFETIME: lifetime})
            self.metrics.aggregate(results, key=LEARNER_RESULTS)
        with self.metrics.log_time((TIMERS, SYNCH_WORKER_WEIGHTS_TIMER)):
            # All modules, always: the shared one has no batch of its own, and a
            # DQN-style `policies=<modules in the batch>` would never sync it.
            # timeout_seconds=None: RLlib's default (0) sends no new weights while the
            # previous push is not seen as done (`EnvRunnerGroup.sync_weights`, ray 2.60: one
            # "set_state" request in flight per runner), so a runner could act with
            # older weights than reported (seen with `sample_while_learning`). The
            # previous push went out a cycle ago and ran before the runner's current
            # sample, so waiting for it costs nothing.
            self.env_runner_group.sync_weights(
                from_worker_or_learner_group=self.learner_group, inference_only=True,
                timeout_seconds=None)
        if self.dynamic_agents.checked_agents():
            self._check_newcomers()

    def _check_newcomers(self) -> None:
        """``few_shot_check_episodes`` (`newcomer_check.py`): the learning agents play
        greedy episodes on the checks' fixed reset seeds with the weights they have now;
        each one below its best goes back to its best (learners, then runners). The
        episodes are counted and replayed as any other; a running start search does not
        record them."""
        da, check = self.dynamic_agents, self.dynamic_agents.check
        agents = da.checked_agents()
        self.finish_in_flight_sampling()
        self._apply_roster_change(RosterChange(explore=False, reset_seed=check.reset_seed))
        # An episode that runs across samples began before the switch: one more sample,
        # whose first episodes are not counted as checked.
        skip, returns, cycles = da.episodes_cross_iterations(), {a: [] for a in agents}, 0
        while min(len(r) for r in returns.values()) < check.episodes and \
                cycles < 2 * check.episodes + 2:
            cycles += 1
            with self.metrics.log_time((TIMERS, ENV_RUNNER_SAMPLING_TIMER)):
                episodes, env_runner_results = self._sampler.next_cycle(False)
            finished = self._ingest(episodes, env_runner_results, record_search=False)
            if skip:
                skip = False
                continue
            for episode in finished:
                for aid, agent_episode in episode.agent_episodes.items():
                    if aid in returns:
                        returns[aid].append(agent_episode.get_return())
        self._apply_roster_change(RosterChange(**da.runner_settings()))
        if da.search is not None:
            da.skip_mixed_block()
        keep, restore = check.judge(returns, agents)
        for result in self.learner_group.foreach_learner(
                lambda lrn, _k=keep, _r=restore: lrn.keep_or_restore(keep=_k, restore=_r)):
            if not result.ok:
                raise result.get()
        if restore:
            # Not `sync_weights`: it sends a remote runner no new weights while its last
            # push is in flight (`EnvRunnerGroup.sync_weights`, ray 2.60), and this
            # iteration's went out just before the check.
            self.push_weights()
            da.log(da.event("restore_best", restore, "check",
                            returns={a: float(np.mean(returns[a])) for a in restore},
                            best={a: check.best[a] for a in restore}),
                   self.training_iteration)


def _reported_newcomers(runner_result) -> set[str]:
    """The agent ids one env runner's metrics report as acting through the newcomer
    placeholder (`DynamicAgentsCallback.on_episode_step`)."""
    reported = runner_result.get(PLACEHOLDER_STEPS_KEY) if hasattr(runner_result, "get") \
        else None
    return {str(aid) for aid in reported} if isinstance(reported, dict) else set()
