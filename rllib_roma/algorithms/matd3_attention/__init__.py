from rllib_roma.algorithms.matd3_attention.matd3_attention import (
    MATD3Attention,
    MATD3AttentionConfig,
)

__all__ = ["MATD3Attention", "MATD3AttentionConfig"]
