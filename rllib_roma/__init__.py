"""rllib-roma: RoMA on Ray RLlib's new API stack.

Importing the package registers the environments with RLlib/Tune as ``"finding_home"`` and
``"predator_prey"``, and the algorithm as ``"RoMA"``.
"""

from importlib.metadata import PackageNotFoundError, version

from ray.tune.registry import register_trainable

from rllib_roma.algorithms.roma import SHARED_MODULE_ID, RoMA, RoMAConfig
from rllib_roma.envs import make_env, register_with_rllib

register_with_rllib()
register_trainable("RoMA", RoMA)

try:
    __version__ = version("rllib-roma")          # pyproject.toml's, one source of truth
except PackageNotFoundError:                   # imported from a source tree, not installed
    __version__ = "unknown"
__all__ = ["SHARED_MODULE_ID", "RoMA", "RoMAConfig", "make_env"]
