"""Names and dicts → a validated `AlgorithmConfig` (and a Tune param space for sweeps).

Classic config keys map onto `AlgorithmConfig` attributes through RLlib's own
`AlgorithmConfig.update_from_dict` (old names such as ``num_workers`` or ``lambda``
included). That method "silently sets even properties ... that do NOT exist"
(`AlgorithmConfig.update_from_dict`, ray 2.60), so a typo would be lost: every key is
checked here first. A key naming a builder method with a mapping (``training: {lr: 0.001}``,
``dynamic_agents: {few_shot_episodes: 100}``) calls that method.
"""

from __future__ import annotations

import difflib
import inspect
import itertools
import pickle
from pathlib import Path
from typing import Any

from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

from rllib_roma.cli.errors import CLIError

#: Keys `update_from_dict` understands that are not attributes of the config itself.
SPECIAL_KEYS = {"multiagent", "callbacks", "lambda", "input", "framework",
                "num_workers", "create_env_on_driver", "custom_eval_function",
                "num_cpus_for_driver"}
#: Classic stop keys (old API stack) → their new API stack result keys.
CLASSIC_STOP_KEYS = {"timesteps_total": "num_env_steps_sampled_lifetime",
                     "episode_reward_mean": "env_runners/episode_return_mean",
                     "episode_return_mean": "env_runners/episode_return_mean",
                     "episodes_total": "env_runners/num_episodes_lifetime"}
MAX_GRID_COMBINATIONS = 256


def _close(word: str, options) -> str:
    near = difflib.get_close_matches(word, list(options), n=3)
    return f" (did you mean {', '.join(map(repr, near))}?)" if near else ""


def known_algorithms() -> list[str]:
    from ray.rllib.algorithms.registry import ALGORITHMS

    import rllib_roma  # noqa: F401  (registers RoMA, MATD3Attention, MAAC)

    return sorted({*ALGORITHMS, "RoMA", "MATD3Attention", "MAAC"})


def algorithm_class(name: str) -> type:
    """A registered algorithm: RLlib's own (PPO, SAC, ...), ours, or any trainable class
    registered with Tune by name."""
    from ray.rllib.algorithms.registry import ALGORITHMS
    from ray.tune.registry import TRAINABLE_CLASS, _global_registry

    import rllib_roma  # noqa: F401

    if name in ALGORITHMS:                      # RLlib's registry imports them lazily
        return ALGORITHMS[name]()[0]
    if _global_registry.contains(TRAINABLE_CLASS, name):
        return _global_registry.get(TRAINABLE_CLASS, name)
    raise CLIError(f"unknown algorithm {name!r}{_close(name, known_algorithms())}; "
                   f"registered: {', '.join(known_algorithms())}")


def check_env(env) -> None:
    """An env name RLlib can build: registered with Tune (``finding_home``,
    ``predator_prey``, ...), a gymnasium id (``CartPole-v1``), or ``module.Class``."""
    if env is None or not isinstance(env, str):
        return
    import gymnasium as gym
    from ray.tune.registry import ENV_CREATOR, _global_registry

    if _global_registry.contains(ENV_CREATOR, env) or env in gym.envs.registry:
        return
    if "." in env or ":" in env:
        module, _, attr = env.replace(":", ".").rpartition(".")
        try:
            getattr(__import__(module, fromlist=[attr]), attr)
            return
        except (ImportError, AttributeError, ValueError):
            pass
    from rllib_roma.envs.registry import ENV_CLASSES, MPE2_SCENARIOS

    ours = [*ENV_CLASSES, *MPE2_SCENARIOS]
    raise CLIError(f"unknown env {env!r}{_close(env, [*ours, *gym.envs.registry])}; "
                   f"allowed: {', '.join(sorted(ours))}, a gymnasium id (e.g. "
                   "CartPole-v1), or a 'module.Class' path")


def _is_grid(value) -> bool:
    return isinstance(value, dict) and set(value) == {"grid_search"}


def split_grid(values: dict, path: str = "") -> tuple[dict, dict]:
    """``values`` → (the same with each ``{grid_search: [...]}`` at its first value, and
    {dotted path: list of values}). Grids may sit at any depth (e.g. in ``env_config``)."""
    first, grids = {}, {}
    for key, value in values.items():
        where = f"{path}{key}"
        if _is_grid(value):
            options = value["grid_search"]
            if not isinstance(options, list) or not options:
                raise CLIError(f"config key {where!r}: grid_search needs a non-empty list, "
                               f"got {options!r}")
            first[key], grids[where] = options[0], options
        elif isinstance(value, dict):
            first[key], inner = split_grid(value, where + ".")
            grids.update(inner)
        else:
            first[key] = value
    return first, grids


def _set_path(d: dict, dotted: str, value) -> dict:
    keys = dotted.split(".")
    out = {**d}
    node = out
    for k in keys[:-1]:
        node[k] = {**node.get(k, {})}
        node = node[k]
    node[keys[-1]] = value
    return out


def apply_keys(config: AlgorithmConfig, values: dict) -> AlgorithmConfig:
    """Sets every key of ``values`` on ``config``; an unknown key is a `CLIError`."""
    # Settings are instance attributes, or properties with a setter
    # (`train_batch_size_per_learner` stores `_train_batch_size_per_learner`).
    attrs = set(vars(config)) | {n for n in dir(type(config)) if isinstance(
        getattr(type(config), n, None), property) and getattr(type(config), n).fset}
    flat = {}
    for key, value in values.items():
        attr = AlgorithmConfig._translate_special_keys(key, warn_deprecated=False)
        method = getattr(type(config), key, None)
        if attr not in attrs and callable(method) and isinstance(value, dict):
            params = inspect.signature(method).parameters
            bad = [k for k in value if k not in params] if not any(
                p.kind is p.VAR_KEYWORD for p in params.values()) else []
            if bad:
                raise CLIError(f"config key {key}.{bad[0]!r} is not a setting of "
                               f"{type(config).__name__}.{key}(){_close(bad[0], params)}")
            try:
                method(config, **value)
            except (TypeError, ValueError) as e:
                raise CLIError(f"config key {key!r}: {_one_line(e)}") from None
        elif attr in attrs or key in SPECIAL_KEYS:
            flat[key] = value
        else:
            raise CLIError(f"unknown config key {key!r} for {type(config).__name__}"
                           f"{_close(key, attrs)}; see `AlgorithmConfig` and "
                           f"{type(config).__name__}'s builder methods for the allowed keys")
    try:
        config.update_from_dict(flat)
    except (TypeError, ValueError) as e:
        raise CLIError(f"config: {_one_line(e)}") from None
    return config


def _one_line(e: Exception) -> str:
    return " ".join(str(e).split())


def build_config(algo_cls: type, env, values: dict, base: AlgorithmConfig | None = None):
    """(the config at the first point of any grid, the Tune param space or None). Every
    grid point is built and validated here, so a bad value fails before Tune starts."""
    first, grids = split_grid(values)
    n = 1
    for options in grids.values():
        n *= len(options)
    if n > MAX_GRID_COMBINATIONS:
        raise CLIError(f"grid_search spans {n} combinations; at most "
                       f"{MAX_GRID_COMBINATIONS} are allowed")

    def make(vals) -> AlgorithmConfig:
        config = base.copy(copy_frozen=False) if base is not None \
            else algo_cls.get_default_config()
        if env is not None:
            config.environment(env)
        apply_keys(config, vals)
        validate(config)
        return config

    config = make(first)
    if not grids:
        return config, None
    for combo in itertools.product(*grids.values()):
        vals = first
        for path, v in zip(grids, combo, strict=True):
            vals = _set_path(vals, path, v)
        make(vals)
    space = config.to_dict()
    for path, options in grids.items():
        space = _set_path(space, path, {"grid_search": options})
    return config, space


def validate(config: AlgorithmConfig) -> None:
    """RLlib's and our own checks (`AlgorithmConfig.validate`), as one `CLIError`."""
    if not (config.enable_rl_module_and_learner and config.enable_env_runner_and_connector_v2):
        raise CLIError("this rllib runs on RLlib's new API stack only; remove "
                       "enable_rl_module_and_learner / enable_env_runner_and_connector_v2 = "
                       "false from the config")
    try:
        config.validate()
    except (ValueError, TypeError, KeyError) as e:
        raise CLIError(f"config: {_one_line(e)}") from None


def stop_criteria(stop: dict) -> dict:
    """Stop keys as the new API stack reports them; each value a number."""
    out = {}
    for key, value in stop.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CLIError(f"stop value of {key!r} must be a number, got {value!r}")
        out[CLASSIC_STOP_KEYS.get(key, key)] = value
    return out


def checkpoint_config(path: str) -> tuple[type, AlgorithmConfig]:
    """(algorithm class, its config) stored in an algorithm checkpoint: RLlib's
    ``class_and_ctor_args.pkl`` (`Checkpointable.from_checkpoint`)."""
    from ray.rllib.utils.checkpoints import Checkpointable

    p = Path(path).expanduser()
    f = p / Checkpointable.CLASS_AND_CTOR_ARGS_FILE_NAME
    if not f.is_file():
        raise CLIError(f"{path!r} is not an algorithm checkpoint (no {f.name} in it); pass "
                       "the folder `Algorithm.save_to_path` or Tune wrote")
    with open(f, "rb") as fh:
        info = pickle.load(fh)
    cls = info["class"]
    state: Any = info["ctor_args_and_kwargs"][0][0]
    config = AlgorithmConfig.from_state(state) if isinstance(state, dict) else state
    # `from_state` copies the state's "class" entry into the config's attributes
    # (`AlgorithmConfig.from_state`, ray 2.60); `to_dict()` then carries it to Tune's
    # trial, where a dict with "class" goes through `from_state` again, raw keys such as
    # "framework" included
    # (`Algorithm.__init__`, ray 2.60), which breaks the trial's config.
    config.__dict__.pop("class", None)
    return cls, config
