"""MATD3Attention's learner: RoMA's MATD3 losses (the same code), the baselines' transfer
on a join (`transfer_on_join.py`)."""

from rllib_roma.algorithms.roma.torch.roma_torch_learner import RoMATorchLearner
from rllib_roma.algorithms.transfer_on_join import TransferOnJoinLearner


class MATD3AttentionTorchLearner(TransferOnJoinLearner, RoMATorchLearner):
    pass
