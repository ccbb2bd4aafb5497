"""rllib-roma: RoMA on Ray RLlib's new API stack.

Importing the package registers the environments with RLlib/Tune as ``"finding_home"`` and
``"predator_prey"``.
"""

from rllib_roma.envs import make_env, register_with_rllib

register_with_rllib()

__version__ = "0.1.0"
__all__ = ["make_env"]
