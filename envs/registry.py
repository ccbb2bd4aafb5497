"""Env names → classes, `make_env`, and registration with RLlib/Tune."""

from __future__ import annotations

import importlib
import inspect

from .base import TeamParticleEnv
from .finding_home import FindingHomeEnv
from .predator_prey import PredatorPreyEnv

ENV_CLASSES: dict[str, type[TeamParticleEnv]] = {
    "finding_home": FindingHomeEnv,
    "predator_prey": PredatorPreyEnv,
}


#: Stock mpe2 scenarios, registered as ``mpe2_<scenario>`` through `EntityTokenWrapper`
#: (fixed N: the scenario's own arguments, e.g. ``N``, come from ``env_config``).
MPE2_SCENARIOS = {
    "mpe2_simple_spread": "mpe2.simple_spread_v4",
    "mpe2_simple_tag": "mpe2.simple_tag_v4",
    "mpe2_simple_adversary": "mpe2.simple_adversary_v3",
}


def make_mpe2_env(name: str, **scenario_args):
    """``EntityTokenWrapper(<mpe2 scenario>.parallel_env(**scenario_args))``, e.g.
    ``make_mpe2_env("mpe2_simple_spread", N=6)``; a wrong argument is one error naming
    the allowed ones."""
    from .mpe2_tokens import EntityTokenWrapper

    if name not in MPE2_SCENARIOS:
        raise ValueError(f"unknown mpe2 env {name!r}; allowed: {sorted(MPE2_SCENARIOS)}")
    module = importlib.import_module(MPE2_SCENARIOS[name])
    allowed = [p for p in inspect.signature(module.raw_env).parameters if p != "render_mode"]
    bad = sorted(set(scenario_args) - set(allowed) - {"render_mode"})
    if bad:
        raise ValueError(f"env_config keys {bad} are not arguments of "
                         f"{MPE2_SCENARIOS[name]}; allowed: {allowed}")
    return EntityTokenWrapper(module.parallel_env(**scenario_args))


def make_env(name: str, **env_config) -> TeamParticleEnv:
    """The PettingZoo ParallelEnv itself, e.g. ``make_env("finding_home", num_green=3)``."""
    if name not in ENV_CLASSES:
        raise ValueError(f"unknown env {name!r}; allowed: {sorted(ENV_CLASSES)}")
    return ENV_CLASSES[name](**env_config)


def make_rllib_env(name: str, env_config) -> RLlibTeamEnv:  # noqa: F821
    from .rllib_adapter import RLlibParallelEnv, RLlibTeamEnv

    # `env_config` is RLlib's EnvContext (a dict with `worker_index` as an attribute): it
    # numbers the runner's copies (`rllib_adapter.copy_index`); a plain dict does not.
    if name in MPE2_SCENARIOS:
        return RLlibParallelEnv(make_mpe2_env(name, **dict(env_config or {})),
                                env_context=env_config)
    return RLlibTeamEnv(make_env(name, **dict(env_config or {})), env_context=env_config)


def _creator(name):
    def create(env_config):
        return make_rllib_env(name, env_config)

    create.__name__ = f"create_{name}"
    return create


def register_with_rllib() -> None:
    """Registers every env with Tune's registry under its name (``"finding_home"``, ...,
    ``"mpe2_simple_spread"``, ...)."""
    from ray.tune.registry import register_env

    for name in [*ENV_CLASSES, *MPE2_SCENARIOS]:
        register_env(name, _creator(name))
