from rllib_roma.algorithms.maac.maac import MAAC, MAACConfig

__all__ = ["MAAC", "MAACConfig"]
