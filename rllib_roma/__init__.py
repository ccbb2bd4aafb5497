"""rllib-roma: RoMA on Ray RLlib's new API stack.

Importing the package registers the environments with RLlib/Tune as ``"finding_home"`` and
``"predator_prey"``, and the algorithm as ``"RoMA"``.
"""

from ray.tune.registry import register_trainable

from rllib_roma.algorithms.roma import SHARED_MODULE_ID, RoMA, RoMAConfig
from rllib_roma.envs import make_env, register_with_rllib

register_with_rllib()
register_trainable("RoMA", RoMA)

__version__ = "0.2.0"
__all__ = ["SHARED_MODULE_ID", "RoMA", "RoMAConfig", "make_env"]
