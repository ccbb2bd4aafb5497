"""rllib-roma: RoMA on Ray RLlib's new API stack.

Importing the package registers the environments with RLlib/Tune as ``"finding_home"`` and
``"predator_prey"``, and the algorithms as ``"RoMA"``, ``"MATD3Attention"`` and ``"MAAC"``.
"""

from importlib.metadata import PackageNotFoundError, version

from ray.tune.registry import register_trainable

from rllib_roma.algorithms import (
    MAAC,
    SHARED_MODULE_ID,
    MAACConfig,
    MATD3Attention,
    MATD3AttentionConfig,
    RoMA,
    RoMAConfig,
)
from rllib_roma.envs import make_env, register_with_rllib

register_with_rllib()
register_trainable("RoMA", RoMA)
register_trainable("MATD3Attention", MATD3Attention)
register_trainable("MAAC", MAAC)

try:
    __version__ = version("rllib-roma")          # pyproject.toml's, one source of truth
except PackageNotFoundError:                   # imported from a source tree, not installed
    __version__ = "unknown"
__all__ = ["MAAC", "SHARED_MODULE_ID", "MAACConfig", "MATD3Attention", "MATD3AttentionConfig",
           "RoMA", "RoMAConfig", "make_env"]
