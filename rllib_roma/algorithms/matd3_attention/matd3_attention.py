"""MATD3 + self-attention, the paper's first baseline (VI.C.1): `MATD3AttentionConfig`.

"To ensure fair comparisons, self-attention is added to MATD3": the same entity-token
feature extractors as RoMA, with no ID embeddings and no ensemble heads. What is whose::

    shared (``__shared__``)                 each agent (green_0, red_1, ...)
      policy: attention over tokens,          policy: token MLP + merge (its feature
              output layer                            encoder), MLP head 128→64→|A|
      critic: attention over tokens,          critic: token MLP + merge on (O, a) (its
              output layer; per twin the              feature encoder), per twin an MLP
              action merge, attention                 head 64→64→1
              across agents, output layer

Everything else is RoMA's: the MATD3 losses (Gumbel-softmax actions, twin critics,
policy delay 2, target smoothing), joint replay, schedule, exploration, env runners,
evaluation and the join/leave API. On a join (`transfer_on_join.py`): new feature
encoders for all agents; the shared layers and the existing agents' heads reused and
frozen for ``few_shot_episodes``; then everything fine-tunes.
"""

from __future__ import annotations

from rllib_roma.algorithms.roma.roma import RoMA, RoMAConfig

#: What defines the baseline; a different value is a different method.
MATD3_ATTENTION_FIXED = dict(use_id_embedding=False, ensemble_heads=False)


class MATD3AttentionConfig(RoMAConfig):
    """Config for `MATD3Attention`: `RoMAConfig`'s settings, names and defaults, except
    the fixed architecture above, ``actor_lr = critic_lr = 3e-3`` (its sweep's best) and
    the join defaults of the paper's transfer
    (``new_agent_init="random"``: a new agent's head starts fresh; ``few_shot_lr=None``:
    the actor/critic rates; ``few_shot_actor_loss="all"``: every agent's new encoder
    learns from its own policy term)."""

    per_agent_encoders = True
    #: Own encoders per agent: no type-agnostic placeholder for env-started joins.
    takes_env_started_joins = False

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or MATD3Attention)
        for k, v in MATD3_ATTENTION_FIXED.items():
            setattr(self, k, v)
        # The parity sweep's best (benchmarks/studies/sweep_baselines.sh, Finding Home 2g2r, seed 0:
        # episodes to 0.8 at lr 3e-4 / 1e-3 / 3e-3 / 1e-2: 1500 / 1252 / 1000 / 1000, final
        # 1.15 / 1.17 / 1.16 / 1.10); RoMA keeps the paper's 1e-3.
        self.actor_lr = self.critic_lr = 3e-3
        self.new_agent_init = "random"
        self.few_shot_lr = None
        self.few_shot_actor_loss = "all"
        self.few_shot_check_episodes = 0
        self.few_shot_lr_half_life_updates = 0     # as their transfer was swept and run

    def validate(self) -> None:
        check_baseline_settings(self, "MATD3Attention", MATD3_ATTENTION_FIXED)
        super().validate()

    def get_default_learner_class(self):
        from rllib_roma.algorithms.matd3_attention.torch.matd3_attention_torch_learner import (
            MATD3AttentionTorchLearner,
        )

        return MATD3AttentionTorchLearner


def check_baseline_settings(config, name: str, fixed: dict) -> None:
    """One clear error for a setting that a baseline does not have."""
    for key, value in fixed.items():
        if getattr(config, key) != value:
            raise ValueError(f"{key}={getattr(config, key)!r} is not allowed for {name}: it "
                             f"is defined with {key}={value!r} (use RoMAConfig for RoMA's "
                             "ID embeddings and ensemble heads)")
    if config.few_shot_trust_radius is not None:
        raise ValueError(f"few_shot_trust_radius={config.few_shot_trust_radius!r} is not "
                         f"allowed for {name}: it bounds RoMA's own ID embeddings and "
                         "selectors, which it does not have; allowed: None")
    if config.few_shot_check_episodes:
        raise ValueError(f"few_shot_check_episodes={config.few_shot_check_episodes!r} is "
                         f"not allowed for {name}: it keeps and restores RoMA's own ID "
                         "embeddings and selectors, which it does not have; allowed: 0")
    if config.new_agent_init != "random":
        raise ValueError(f"new_agent_init={config.new_agent_init!r} is not allowed for {name}: "
                         "in the paper's transfer a new agent's head starts fresh; allowed: "
                         "'random'")


class MATD3Attention(RoMA):
    """MATD3 with RoMA's attention extractors, per-agent encoders and heads."""

    @classmethod
    def get_default_config(cls) -> MATD3AttentionConfig:
        return MATD3AttentionConfig()
