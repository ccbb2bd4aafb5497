import sys

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roma import RoMA, RoMAConfig
from rllib_roma.algorithms.roma.roster import dynamic_agents_callback

# A 0.4 checkpoint names the callback by its 0.4 module path: RLlib unpickles the config
# it was built with (`Checkpointable.from_checkpoint`, ray 2.60), and pickle imports a
# class from the module path it was saved under.
sys.modules.setdefault("rllib_roma.algorithms.roma.dynamic_agents_callback",
                       dynamic_agents_callback)

__all__ = ["SHARED_MODULE_ID", "RoMA", "RoMAConfig"]
