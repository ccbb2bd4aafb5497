"""Env names → classes, `make_env`, and registration with RLlib/Tune."""

from __future__ import annotations

from .base import TeamParticleEnv
from .finding_home import FindingHomeEnv
from .predator_prey import PredatorPreyEnv

ENV_CLASSES: dict[str, type[TeamParticleEnv]] = {
    "finding_home": FindingHomeEnv,
    "predator_prey": PredatorPreyEnv,
}


def make_env(name: str, **env_config) -> TeamParticleEnv:
    """The PettingZoo ParallelEnv itself, e.g. ``make_env("finding_home", num_green=3)``."""
    if name not in ENV_CLASSES:
        raise ValueError(f"unknown env {name!r}; allowed: {sorted(ENV_CLASSES)}")
    return ENV_CLASSES[name](**env_config)


def make_rllib_env(name: str, env_config) -> RLlibTeamEnv:  # noqa: F821
    from .rllib_adapter import RLlibTeamEnv

    # `env_config` is RLlib's EnvContext (a dict with `worker_index` as an attribute).
    return RLlibTeamEnv(make_env(name, **dict(env_config or {})),
                        worker_index=getattr(env_config, "worker_index", None) or 0)


def _creator(name):
    def create(env_config):
        return make_rllib_env(name, env_config)

    create.__name__ = f"create_{name}"
    return create


def register_with_rllib() -> None:
    """Registers every env with Tune's registry under its name (``"finding_home"``, ...)."""
    from ray.tune.registry import register_env

    for name in ENV_CLASSES:
        register_env(name, _creator(name))
