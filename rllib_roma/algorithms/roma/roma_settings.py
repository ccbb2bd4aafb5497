"""RoMA's own settings: one table of name, default, check and one-line doc.

The table drives everything that names a setting: `RoMAConfig.__init__` sets the
defaults, ``validate()`` runs the checks (one ``ValueError`` naming the bad value and what
is allowed), the builder methods' docstrings are made from it, and so is
``docs/settings.md`` (`rllib_roma.algorithms.settings_doc`; a test keeps it current). The
builder methods take the same names as keyword arguments, as RLlib's SAC config does
(``tau=NotProvided``); a test keeps the two equal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any

from ray.rllib.algorithms.algorithm_config import NotProvided

#: Who adds a joining agent's start (`RoMAConfig.dynamic_agents`, ``adaptation_mode``).
ADAPTATION_MODES = ("few_shot_fine_tune", "few_shot")
#: How a new agent's embeddings and selectors start. "search" (default), "all_mean" and
#: "random" never read the new agent's team; "team_mean" does (it copies the teammates).
NEW_AGENT_INITS = ("search", "all_mean", "random", "team_mean")
#: Whose policy terms the actor loss counts in a few-shot phase (see the torch learner).
FEW_SHOT_ACTOR_LOSSES = ("own", "all")
#: How the "search" start tries its options: all newcomers at once (`parallel_start_search`)
#: or one newcomer and one option at a time (`start_search`, v0.4).
INIT_SEARCH_DESIGNS = ("parallel", "sequential")
NEWCOMER_EMBEDDING_BOUNDS = ("none", "old_agents_range")
#: Whose reward an agent's critic learns: its own, its team's sum, or everyone's.
REWARD_MODES = ("own", "team", "global")
#: The token encoders' compute dtype; "auto": bfloat16 where the hardware has it natively.
TOKEN_ENCODER_DTYPES = ("auto", "float32", "bfloat16")


@dataclass(frozen=True)
class Check:
    """What a setting's value must be: ``allowed`` is said in the error, ``test`` decides."""

    allowed: str
    test: Callable[[Any], bool]

    def error(self, name: str, value) -> str | None:
        """The one error message for ``name=value``, or None if it is allowed."""
        return None if self.test(value) else f"{name}={value!r} is not allowed; {self.allowed}"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool)


def int_at_least(low: int) -> Check:
    return Check(f"it must be an int >= {low}", lambda v: _is_int(v) and v >= low)


def number_above(low: float, why: str = "") -> Check:
    return Check(f"it must be > {low}{why}", lambda v: _is_number(v) and v > low)


def number_at_least(low: float, why: str = "") -> Check:
    return Check(f"it must be a number >= {low}{why}", lambda v: _is_number(v) and v >= low)


def number_in(low: float, high: float, low_open: bool = False) -> Check:
    bracket = "(" if low_open else "["
    return Check(f"it must be in {bracket}{low}, {high}]",
                 lambda v: _is_number(v) and (low < v if low_open else low <= v) and v <= high)


def one_of(choices: Sequence[str]) -> Check:
    return Check(f"allowed: {list(choices)}", lambda v: v in choices)


def optional(check: Check, none_means: str) -> Check:
    return Check(f"{check.allowed} (or None: {none_means})",
                 lambda v: v is None or check.test(v))


BOOL = Check("it must be True or False", lambda v: isinstance(v, bool))
SCHEDULE = Check("it must be None or a list of schedule entries (rllib_roma.core.schedule)",
                 lambda v: v is None or isinstance(v, list))


@dataclass(frozen=True)
class Setting:
    name: str
    default: Any
    check: Check
    doc: str
    #: Part of every module's model config (the networks read it).
    model: bool = False

    def error(self, value) -> str | None:
        return self.check.error(self.name, value)


S = Setting
#: `RoMAConfig.training(...)`: networks (paper IV, VI.B), MATD3 (VI.B), exploration.
TRAINING_SETTINGS: tuple[Setting, ...] = (
    S("hidden_dim", 32, int_at_least(1),
      "width of every feature-extractor layer and of attention (paper: 32)", model=True),
    S("embedding_dim", 8, int_at_least(1), "size of each agent's ID embedding", model=True),
    S("num_heads", 2, int_at_least(1), "attention heads (paper: 2); divides hidden_dim",
      model=True),
    S("policy_feature_dim", 128, int_at_least(1), "policy feature size z (paper: 128)",
      model=True),
    S("value_feature_dim", 64, int_at_least(1), "value feature size z (paper: 64)",
      model=True),
    S("block_hidden_dim", 64, int_at_least(1), "hidden width of each candidate block "
      "(paper: 64)", model=True),
    S("num_blocks", None, optional(int_at_least(1), "the number of agent types"),
      "K, candidate blocks per ensemble head"),
    S("use_id_embedding", True, BOOL, "agent ID embeddings (False: the No Embedding "
      "ablation)", model=True),
    S("ensemble_heads", True, BOOL, "ensemble heads (False: the No Ensemble Heads "
      "ablation)", model=True),
    S("token_encoder_dtype", "auto", one_of(TOKEN_ENCODER_DTYPES),
      "the token encoders' compute dtype: \"auto\" = bfloat16 autocast where the CPU "
      "(OS flags avx512_bf16 / amx_bf16 / Arm bf16) or GPU has native bfloat16, float32 "
      "elsewhere (printed once per process)", model=True),
    S("replay_capacity", 1_000_000, int_at_least(1), "joint replay rows (paper: 1e6)"),
    S("env_steps_per_cycle", 100, int_at_least(1), "env steps sampled per training "
      "iteration (paper: 100)"),
    S("critic_updates_per_cycle", 4, int_at_least(1), "critic updates per cycle "
      "(paper: 4)"),
    S("policy_delay", 2, int_at_least(1), "policies and targets step every n-th critic "
      "update (paper: 2)"),
    S("tau", 0.01, number_in(0.0, 1.0, low_open=True), "Polyak rate of the targets"),
    S("actor_lr", 1e-3, number_above(0), "Adam learning rate of the policies"),
    S("critic_lr", 1e-3, number_above(0), "Adam learning rate of the critics"),
    S("selector_lr", None, optional(number_above(0), "actor_lr / critic_lr"),
      "learning rate of the agents' selector logits"),
    S("gumbel_temperature", 1.0, number_above(0), "Gumbel-softmax temperature of the "
      "policies' actions in the actor loss (Discrete actions)"),
    S("policy_regularization", 1e-3, number_at_least(0), "weight of the policy logits' "
      "squared mean in the actor loss"),
    S("reward_mode", "own", one_of(REWARD_MODES), "whose reward each critic learns"),
    S("num_steps_sampled_before_learning_starts", 2500, int_at_least(0),
      "replay rows (joint env steps) before the first update"),
    S("sample_while_learning", None, optional(BOOL, "on iff num_env_runners >= 1"),
      "remote env runners sample the next cycle while the learner updates (weights one "
      "cycle old)"),
    S("exploration_initial_epsilon", 1.0, number_in(0.0, 1.0), "ε-greedy around the "
      "policy's samples: ε at the start", model=True),
    S("exploration_final_epsilon", 0.05, number_in(0.0, 1.0), "ε after the decay",
      model=True),
    S("exploration_timesteps", 50_000, int_at_least(0), "env steps of ε's linear decay",
      model=True),
    S("exploration_noise", 0.1, number_at_least(0, " (Box actions, in [-1, 1] action units)"),
      "Gaussian exploration noise std (Box actions)", model=True),
    S("target_noise", 0.2, number_at_least(0, " (Box actions, in [-1, 1] action units)"),
      "target-policy smoothing noise std (Box actions)"),
    S("target_noise_clip", 0.5, number_at_least(0, " (Box actions, in [-1, 1] action "
      "units)"), "clip of the smoothing noise (Box actions)"),
    S("checkpoint_replay", False, BOOL, "checkpoints also hold the replay buffer "
      "(compressed; size in each result as checkpoint_replay_mb)"),
)

#: `RoMAConfig.dynamic_agents(...)`: agents joining and leaving (paper V).
DYNAMIC_AGENTS_SETTINGS: tuple[Setting, ...] = (
    S("few_shot_episodes", 1000, int_at_least(0), "length of the few-shot phase after a "
      "join, in episodes (paper: 1000)"),
    S("adaptation_mode", "few_shot_fine_tune", one_of(ADAPTATION_MODES),
      "after the phase everything trains again, or the old weights stay frozen"),
    S("new_agent_init", "search", one_of(NEW_AGENT_INITS), "how a newcomer's embeddings "
      "and selectors start: the search tries the all-agents mean and each existing "
      "agent's own parameters and keeps the best own return (never reads the team); "
      "team_mean reads the team"),
    S("init_search_design", "parallel", one_of(INIT_SEARCH_DESIGNS), "search: parallel "
      "(every newcomer wears an option each iteration, a fresh random order per round, "
      "and an additive least-squares fit of its own returns decides; the options are one "
      "medoid per group where the old agents act in clear groups (label-free, by "
      "behaviour), else the mean and every old agent, or as many groups as keep the fit "
      "determined) or sequential (one newcomer, one option at a time)"),
    S("init_search_total_episodes", 100, int_at_least(0), "parallel search: own episodes "
      "after which a newcomer is decided, however many joined"),
    S("init_search_episodes", 20, int_at_least(0), "sequential search: episodes each "
      "option is worn"),
    S("init_search_explore", False, BOOL, "parallel search: its episodes explore "
      "(ε-greedy around the policy's samples) as training does; False: they act "
      "greedily, so that (with common seeds) a block's return is fixed by the options "
      "worn"),
    S("init_search_common_seeds", True, BOOL, "parallel search: every block replays the "
      "same env reset seeds (any env through the bundled adapters), so blocks "
      "differ by the options worn, not by the placements (8g8r, 100 episodes: 12/12 "
      "newcomers right on seeds 10 and 11, against 8/12 and 8/12 without; "
      "benchmarks/results/start_signal_*.json)"),
    S("few_shot_lr", 1.0, optional(number_above(0), "actor_lr / critic_lr"),
      "learning rate of the joining agents' own parameters in the phase (with "
      "few_shot_lr_full_up_to=2 picked by issue 30's sweep on tuning seeds 10/11, "
      "benchmarks/results/transfer_sweep.json; 1e-2 before)"),
    S("few_shot_lr_full_up_to", 2, optional(int_at_least(1), "few_shot_lr for any "
      "number"), "while more agents learn in a phase than this, each one's lr is "
      "few_shot_lr x this / their number: every newcomer's embedding is an input to all "
      "agents, so n of them move the others' inputs about n times as far (lr 1 held at "
      "3g3r, 2 newcomers, and blew up at 8g8r, 12)"),
    S("few_shot_lr_warmup_updates", 0, int_at_least(0), "a learning agent's phase lr "
      "ramps up linearly over its first this-many learner updates in the phase (update "
      "u at lr x (u + 1) / this; 0: the full lr from the first): Adam's first steps "
      "move every coordinate by about the lr"),
    S("few_shot_lr_half_life_updates", 100, int_at_least(0), "a learning agent's phase "
      "lr halves every this-many of its learner updates in the phase (update u at lr x "
      "0.5 ** (u / this), after any warm-up's ramp; 0: no decay), so that its steps "
      "settle instead of oscillating around a good point"),
    S("few_shot_trust_radius", None, optional(number_above(0), "unbounded"),
      "in a few-shot phase each learning agent's own parameters (ID embeddings, selector "
      "logits; online and target) stay within this of where they stood when it started "
      "learning (after its start search), per coordinate: the phase refines its start "
      "and cannot walk away from it"),
    S("few_shot_check_episodes", 4, int_at_least(0), "in a few-shot phase, after each "
      "iteration's learner updates the learning agents play this many greedy episodes on "
      "fixed reset seeds (and once before their first update); an agent whose own return "
      "there is below its best so far goes back to the parameters of its best. So what "
      "it plays with never scores below its start on those seeds. 0: no checks. The "
      "episodes count as played, and go into the replay"),
    S("few_shot_restore_lr_factor", 1.0, number_in(0, 1, low_open=True), "with "
      "few_shot_check_episodes: an agent sent back to its best goes on at its phase lr "
      "times this (again at each restore); 1: the same lr"),
    S("few_shot_actor_loss", "own", one_of(FEW_SHOT_ACTOR_LOSSES), "whose policy terms "
      "the actor loss counts in the phase: the newcomers' own (as MADDPG moves agent i "
      "with its Q_i) or every agent's"),
    S("newcomer_embedding_bound", "none", one_of(NEWCOMER_EMBEDDING_BOUNDS),
      "old_agents_range: in a few-shot phase each learning agent's ID embeddings (policy, "
      "critic; online and target) are clamped, at the phase start and after every update, "
      "into the per-dimension [min, max] of the agents that do not learn, so the frozen "
      "agents never see a token embedding outside what they were trained with"),
    S("hide_newcomer_embedding", None, optional(BOOL, "True with adaptation_mode="
      "'few_shot', False with 'few_shot_fine_tune'"), "in a few-shot phase every other "
      "agent's policy sees each learning agent's policy ID embedding as it was when that "
      "agent started learning (after its start search), and only the agent's own policy "
      "sees it train; all see the trained one once everything trains again (the phase's "
      "end with few_shot_fine_tune; with few_shot it stays hidden). So the frozen agents' "
      "inputs do not move in the phase (the critics act for no one there and see the "
      "trained one); no effect without ID embeddings. The default is each mode's pick by "
      "issue 30's sweeps on tuning seeds 10/11: few_shot hides (the same episodes to target "
      "at 3g3r and 8g8r, worst old-agent drift 0.002 against 0.083; "
      "benchmarks/results/transfer_sweep.json); few_shot_fine_tune does not (worst-size "
      "median 152 episodes, reached, against 826, not reached on 3g3r seed 11, hidden and "
      "revealed or hidden for good; benchmarks/results/fine_tune_reveal.json)"),
    S("reveal_newcomer_embedding", True, BOOL, "with hide_newcomer_embedding and "
      "few_shot_fine_tune: whether the others see a newcomer's trained policy ID embedding "
      "once everything trains again. False: they keep seeing it as it was when it started "
      "learning, for good, and only its own policy sees it train (at 3g3r its embedding "
      "ends the 1000-episode phase 12-54 from its start, the old agents' spread is 2; "
      "revealed at once, the newcomer score fell from 0.56 to -0.61 on tuning seed 11 and "
      "to -4.0 on report seed 1 before fine-tuning repaired it)"),
    S("remove_module_after_episodes", None, optional(int_at_least(0), "keep it"),
      "absence, in episodes, after which a departed agent's module is removed"),
    S("agent_schedule", None, SCHEDULE, "roster changes the algorithm applies, at_episode "
      "counting its episodes; .environment(env_config={'schedule': ...}) puts the env "
      "schedule's entries here"),
)
del S


#: RLlib's compile options, refused rather than accepted and ignored. RLlib compiles an
#: RLModule's ``forward_train`` (`TorchLearner.build`, ray 2.60), which RoMA's losses never
#: call, or the whole update, whose ``torch.autograd.grad`` calls break dynamo's graph.
#: Compiling the networks themselves does not pay on CPU (`benchmarks/compile_parts.py`,
#: `benchmarks/studies/compile_targets.py`).
NOT_COMPILED_LEARNER = Check(
    "RoMA's update calls its shared networks directly, not through forward_train, so "
    "RLlib's compile would compile nothing; and compiling those networks with inductor ran "
    "forward + backward at 0.5-0.7x eager's speed on CPU at 2g2r and 8g8r, and whole "
    "updates with the no-grad target encoders compiled at 0.91-1.12x "
    "(benchmarks/results/compile_parts.json, compile_targets.json). Set "
    "torch_compile_learner=False",
    lambda v: v is False)
NOT_COMPILED_WORKER = Check(
    "RLlib 2.60's env runners (new API stack) never read torch_compile_worker, so it "
    "would have no effect. Set torch_compile_worker=False", lambda v: v is False)

#: RLlib's own settings that RoMA checks too (they are not RoMA's to document).
RLLIB_CHECKS: tuple[tuple[str, Check], ...] = (
    ("train_batch_size_per_learner", int_at_least(1)),
    ("gamma", number_in(0.0, 1.0)),
    ("torch_compile_learner", NOT_COMPILED_LEARNER),
    ("torch_compile_worker", NOT_COMPILED_WORKER),
)


def check_settings(config, settings: Sequence[Setting | tuple[str, Check]]) -> None:
    """One ``ValueError`` for the first setting of ``config`` that is not allowed."""
    for setting in settings:
        name, check = (setting.name, setting.check) if isinstance(setting, Setting) \
            else setting
        message = check.error(name, getattr(config, name))
        if message is not None:
            raise ValueError(message)


def set_provided(config, values: dict[str, Any]) -> None:
    """A builder method's keywords onto ``config``: those the caller gave (RLlib's
    ``NotProvided`` marks the others)."""
    for name, value in values.items():
        if value is not NotProvided:
            setattr(config, name, value)


def docstring(summary: str, settings: Sequence[Setting]) -> str:
    """A builder method's docstring: ``summary``, then one Args line per setting."""
    lines = [summary, "", "Args:"]
    lines += [f"    {s.name}: {s.doc}. Default {s.default!r}; {s.check.allowed}."
              for s in settings]
    return "\n".join(lines)


def _short(allowed: str) -> str:
    return allowed.removeprefix("it must be ").removeprefix("allowed: ")


def markdown(tables: Sequence[tuple[str, Sequence[Setting]]]) -> str:
    """docs/settings.md: one table per builder method."""
    out = ["# RoMA's settings", "",
           "Generated from the settings tables (`rllib_roma/algorithms/roma/roma_settings.py`"
           ", MAAC's in `rllib_roma/algorithms/maac/maac.py`), which also set the defaults "
           "and run the checks: `python -m rllib_roma.algorithms.settings_doc > "
           "docs/settings.md`.", ""]
    for title, settings in tables:
        out += [f"## {title}", "", "| setting | default | allowed | what it does |",
                "|---|---|---|---|"]
        out += [f"| `{s.name}` | `{s.default!r}` | {_short(s.check.allowed)} | {s.doc} |"
                for s in settings]
        out.append("")
    return "\n".join(out)
