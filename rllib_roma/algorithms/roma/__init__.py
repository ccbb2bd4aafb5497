from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roma import RoMA, RoMAConfig

__all__ = ["SHARED_MODULE_ID", "RoMA", "RoMAConfig"]
