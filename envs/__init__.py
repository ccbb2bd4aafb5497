"""The paper's environments as PettingZoo ParallelEnvs with changing agent sets.

Installed as ``rllib_roma.envs`` (source folder ``envs/``): import it under that name.
"""

from .base import NUM_ACTIONS, TeamParticleEnv
from .finding_home import FindingHomeEnv
from .finding_home_batch import FindingHomeBatch
from .mpe2_tokens import EntityTokenWrapper
from .predator_prey import PredatorPreyEnv
from .registry import (
    ENV_CLASSES,
    MPE2_SCENARIOS,
    make_env,
    make_mpe2_env,
    make_rllib_env,
    register_with_rllib,
)
from .rllib_adapter import RLlibParallelEnv
from .tokens import TokenLayout

__all__ = [
    "ENV_CLASSES",
    "MPE2_SCENARIOS",
    "NUM_ACTIONS",
    "EntityTokenWrapper",
    "FindingHomeBatch",
    "FindingHomeEnv",
    "PredatorPreyEnv",
    "RLlibParallelEnv",
    "TeamParticleEnv",
    "TokenLayout",
    "make_env",
    "make_mpe2_env",
    "make_rllib_env",
    "register_with_rllib",
]
