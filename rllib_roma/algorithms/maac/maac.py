"""MAAC (Iqbal & Sha, ICML 2019), the paper's second baseline (VI.C.1): `MAACConfig`.

Actor-attention-critic: each agent has its own policy and its own critic encoders and
head; one multi-head attention across agents is shared by all critics; soft actor-critic
for discrete actions (`torch/maac_torch_learner.py`, `torch/maac_networks.py`).

Settings (MAAC's reference code, shariqiqbal2810/MAAC `main.py`, unless noted):

====================================  ===========  ===============================
setting                               MAAC         here
====================================  ===========  ===============================
hidden_dim (policy and critic)        128          128
num_heads (attention heads)           4            4
actor_lr, critic_lr                   1e-3         1e-3
tau                                   1e-3         1e-2 (the sweep's best)
gamma                                 0.99         0.99
reward_scale (α = 1 / reward_scale)   100          100
policy / attention regularization     1e-3         1e-3
updates per cycle, batch              4 × 1024     4 × 1024 per 100 env steps (RoMA's
                                      per 100      schedule, the same)
replay                                1e6          1e6 joint rows (RoMA's replay)
exploration                           samples of   samples of π (ε = 0)
                                      π
learning starts                       1024 rows    2500 rows (RoMA's schedule)
input                                 flat obs     entity tokens × mask, flattened at
                                                   the env's capacity (+ the mask)
BatchNorm on inputs                   yes          no (runners and learners would keep
                                                   different running statistics)
====================================  ===========  ===============================

Joins and leaves go through RoMA's API; a join is the paper's transfer
(`transfer_on_join.py`): new encoders for all agents, the shared attention and the
existing agents' heads reused and frozen for ``few_shot_episodes``, then everything trains.
"""

from __future__ import annotations

from ray.rllib.algorithms.algorithm_config import NotProvided

from rllib_roma.algorithms.matd3_attention.matd3_attention import check_baseline_settings
from rllib_roma.algorithms.roma.roma import RoMA, RoMAConfig
from rllib_roma.algorithms.roma.roma_settings import (
    Setting,
    docstring,
    number_above,
    number_at_least,
    set_provided,
)

#: MAAC's own settings (on top of RoMA's names for what means the same).
MAAC_SETTINGS: tuple[Setting, ...] = (
    Setting("reward_scale", 100.0, number_above(0), "SAC's entropy weight is "
            "1 / reward_scale (MAAC: 100)"),
    Setting("attention_regularization", 1e-3, number_at_least(0), "weight of the "
            "attention logits' squared mean in the critic loss (MAAC: 1e-3)"),
    Setting("critic_grad_clip", 10.0, number_at_least(0), "gradient-norm clip of the "
            "critic (MAAC: 10 · N summed, 10 on this mean over agents)"),
)
#: RoMA settings MAAC does not have; a different value is refused.
MAAC_FIXED = dict(use_id_embedding=False, ensemble_heads=False)


class MAACConfig(RoMAConfig):
    """Config for `MAAC`: `RoMAConfig`'s names and API with MAAC's defaults (table
    above). RoMA's network sizes other than ``hidden_dim`` and ``num_heads`` and
    ``gumbel_temperature`` do not apply."""

    SETTINGS = RoMAConfig.SETTINGS + MAAC_SETTINGS
    #: Per-agent policies: no type-agnostic placeholder for env-started joins.
    takes_env_started_joins = False

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or MAAC)
        for k, v in MAAC_FIXED.items():
            setattr(self, k, v)
        self.hidden_dim, self.num_heads = 128, 4
        self.actor_lr = self.critic_lr = 1e-3
        # tau: the parity sweep's best (benchmarks/studies/sweep_baselines.sh, Finding Home 2g2r,
        # seed 0: episodes to 0.8 at 1e-3 / 3e-3 / 1e-2 / 3e-2: 2000 / 1252 / 752 / 752,
        # final 0.92 / 1.11 / 1.20 / 1.15); MAAC's own is 1e-3.
        self.tau, self.policy_delay = 1e-2, 1
        self.policy_regularization = 1e-3
        self.exploration_initial_epsilon = self.exploration_final_epsilon = 0.0
        self.new_agent_init = "random"
        self.few_shot_lr = None
        self.few_shot_actor_loss = "all"
        self.few_shot_check_episodes = 0
        self.few_shot_lr_half_life_updates = 0     # as their transfer was swept and run

    def training(self, *, reward_scale: float = NotProvided,
                 attention_regularization: float = NotProvided,
                 critic_grad_clip: float = NotProvided, **kwargs) -> MAACConfig:
        set_provided(self, {"reward_scale": reward_scale, "critic_grad_clip": critic_grad_clip,
                            "attention_regularization": attention_regularization})
        return super().training(**kwargs)

    training.__doc__ = docstring(
        "MAAC's own settings (below), and `RoMAConfig.training`'s names for what means the "
        "same (``hidden_dim``, ``num_heads``, ``actor_lr``, ``tau``, ...).", MAAC_SETTINGS)

    def validate(self) -> None:
        check_baseline_settings(self, "MAAC", MAAC_FIXED)
        super().validate()

    def check_env_model_config(self, mc: dict) -> None:
        if mc["continuous"]:
            raise ValueError("MAAC is a soft actor-critic over Discrete actions (Iqbal & "
                             "Sha 2019); this env has Box actions: use RoMA or "
                             "MATD3Attention, or the env's discrete actions")
        super().check_env_model_config(mc)

    def module_classes(self):
        from rllib_roma.algorithms.maac.torch.default_maac_torch_rl_module import (
            MAACAgentModule,
            MAACMultiRLModule,
            MAACSharedModule,
        )

        return MAACSharedModule, MAACAgentModule, MAACMultiRLModule

    def get_default_learner_class(self):
        from rllib_roma.algorithms.maac.torch.maac_torch_learner import MAACTorchLearner

        return MAACTorchLearner


class MAAC(RoMA):
    """Multi-actor-attention-critic on RoMA's replay, runners and join/leave API."""

    @classmethod
    def get_default_config(cls) -> MAACConfig:
        return MAACConfig()
