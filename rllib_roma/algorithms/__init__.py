from rllib_roma.algorithms.maac import MAAC, MAACConfig
from rllib_roma.algorithms.matd3_attention import MATD3Attention, MATD3AttentionConfig
from rllib_roma.algorithms.roma import SHARED_MODULE_ID, RoMA, RoMAConfig

__all__ = ["MAAC", "SHARED_MODULE_ID", "MAACConfig", "MATD3Attention", "MATD3AttentionConfig",
           "RoMA", "RoMAConfig"]
