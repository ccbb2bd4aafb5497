"""The paper's environments as PettingZoo ParallelEnvs with changing agent sets.

Installed as ``rllib_roma.envs`` (source folder ``envs/``): import it under that name.
"""

from .base import NUM_ACTIONS, TeamParticleEnv
from .finding_home import FindingHomeEnv
from .predator_prey import PredatorPreyEnv
from .registry import ENV_CLASSES, make_env, make_rllib_env, register_with_rllib
from .tokens import TokenLayout

__all__ = [
    "ENV_CLASSES",
    "NUM_ACTIONS",
    "FindingHomeEnv",
    "PredatorPreyEnv",
    "TeamParticleEnv",
    "TokenLayout",
    "make_env",
    "make_rllib_env",
    "register_with_rllib",
]
