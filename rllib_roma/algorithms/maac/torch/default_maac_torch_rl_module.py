"""MAAC's RLModules in RoMA's layout: ``__shared__`` holds the attention across agents (the
only shared weights), each agent's module its policy, its critic encoders and its critic
head (`maac_networks.py` has the diagram). `MAACMultiRLModule` runs them jointly; acting
(`_act`: a sample of each policy, the argmax when greedy) is RoMA's, with ε = 0.
"""

from __future__ import annotations

import torch
from ray.rllib.core.learner.utils import make_target_network
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI, TargetNetworkAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.annotations import override
from torch import nn
from torch.nn import functional as F

from rllib_roma.algorithms.maac.torch.maac_networks import (
    SharedAttention,
    flat_observation,
    leaky_mlp,
)
from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.torch.default_roma_torch_rl_module import (
    RoMAMultiRLModule,
    _JointTargets,
)
from rllib_roma.algorithms.roma.torch.roma_networks import per_slot


def _observation_size(c: dict) -> int:
    return c["num_tokens"] * (c["token_dim"] + 1)


class MAACSharedModule(TorchRLModule, InferenceOnlyAPI, _JointTargets):
    """The critic's attention across agents; nothing on env runners (policies are
    per agent)."""

    def setup(self):
        c = self.model_config
        if self.inference_only:
            return
        self.attention = SharedAttention(c["hidden_dim"], c["num_heads"])
        self.make_target_networks()
        self.register_buffer("critic_update_count", torch.zeros((), dtype=torch.long))

    @override(TargetNetworkAPI)
    def make_target_networks(self) -> None:
        self.target_attention = make_target_network(self.attention)

    @override(TargetNetworkAPI)
    def get_target_network_pairs(self):
        return [(self.attention, self.target_attention)]

    def get_non_inference_attributes(self) -> list[str]:
        return ["attention", "target_attention", "critic_update_count"]

    def own_parameters(self, network: str) -> list[nn.Parameter]:
        return list(self.attention.parameters()) if network == "critic" else []

    def _forward(self, batch, **kwargs):
        raise ValueError(f"{SHARED_MODULE_ID!r} holds shared layers only; no agent may be "
                         "mapped to it (use one module id per agent)")


class MAACAgentModule(TorchRLModule, InferenceOnlyAPI, _JointTargets):
    """One agent's policy and, on learners, its critic encoders and head."""

    NETWORKS = ("policy_encoder", "policy_head", "critic_state_encoder",
                "critic_sa_encoder", "critic_head")
    #: What the paper's transfer on a join builds anew for every agent.
    ENCODERS = ("policy_encoder", "critic_state_encoder", "critic_sa_encoder")

    def setup(self):
        c = self.model_config
        D, h, n_act = _observation_size(c), c["hidden_dim"], c["num_actions"]
        self._shared = None                       # set by the MultiRLModule (not a child)
        self.policy_encoder = leaky_mlp([D, h], last_activation=True)
        self.policy_head = leaky_mlp([h, h, n_act])
        if self.inference_only:
            return
        self.critic_state_encoder = leaky_mlp([D, h], last_activation=True)
        self.critic_sa_encoder = leaky_mlp([D + n_act, h], last_activation=True)
        self.critic_head = leaky_mlp([2 * h, h, n_act])
        self.make_target_networks()

    @override(TargetNetworkAPI)
    def make_target_networks(self) -> None:
        for name in self.NETWORKS:
            setattr(self, f"target_{name}", make_target_network(getattr(self, name)))

    @override(TargetNetworkAPI)
    def get_target_network_pairs(self):
        return [(getattr(self, n), getattr(self, f"target_{n}")) for n in self.NETWORKS]

    def get_non_inference_attributes(self) -> list[str]:
        return [n for n in self.NETWORKS if n.startswith("critic")] + \
            [f"target_{n}" for n in self.NETWORKS]

    def own_parameters(self, network: str) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if n.split(".")[0].startswith(network)]

    def network(self, name: str, target: bool = False) -> nn.Module:
        return getattr(self, f"target_{name}" if target else name)

    def _forward(self, batch, **kwargs):
        raise ValueError("an agent's MAAC module acts only through MAACMultiRLModule; "
                         "call the MultiRLModule")


class MAACMultiRLModule(RoMAMultiRLModule):
    """All agents' MAAC policies and critics in joint passes (per-agent weights applied
    to each agent's rows by `per_slot`)."""

    def _by_slot(self, *names, target=False):
        """{slot: the agent's sub-networks ``names`` chained}."""
        return {self.slot_of(m): nn.Sequential(*(self._rl_modules[m].network(n, target)
                                                 for n in names))
                for m in self.agent_module_ids()}

    def policy_logits(self, tokens, mask, self_slot, token_slot=None, target=False,
                      with_raw=False):
        """Log-probabilities of N observers' policies: tokens (N, T, F), mask (N, T),
        self_slot (N,); ``with_raw``: also the raw outputs (N, 1, A) (MAAC's regularizer)."""
        if token_slot is None:
            token_slot = _default_token_slot(tokens, self.cfg["num_agent_slots"])
        obs = flat_observation(tokens, mask.float(), token_slot, self.cfg["num_tokens"])
        raw = per_slot(self._by_slot("policy_encoder", "policy_head", target=target),
                       self_slot, {"input": obs})
        logits = F.log_softmax(raw, dim=-1)
        return (logits, raw.unsqueeze(1)) if with_raw else logits

    def critic_all_q(self, tokens, mask, token_slot, agent_slot, valid, actions_onehot,
                     target=False):
        """Q_i(o, a_{-i}, ·) for all of each agent's actions: (B, A, |A|); plus the
        attention logits and their valid entries (for the regularizer). tokens
        (B, A, T, F), mask (B, A, T), token_slot (T,), agent_slot (B, A), valid (B, A),
        actions_onehot (B, A, |A|)."""
        c = self.cfg
        attention = self.shared.target_attention if target else self.shared.attention
        B, A = agent_slot.shape
        h = c["hidden_dim"]
        flat = valid.nonzero(as_tuple=True)
        obs = flat_observation(tokens[flat], mask[flat].float(), token_slot, c["num_tokens"])
        slots = agent_slot[flat]
        s = tokens.new_zeros(B, A, h).index_put(flat, per_slot(
            self._by_slot("critic_state_encoder", target=target), slots, {"input": obs}))
        e = tokens.new_zeros(B, A, h).index_put(flat, per_slot(
            self._by_slot("critic_sa_encoder", target=target), slots,
            {"input": torch.cat([obs, actions_onehot[flat]], dim=-1)}))
        x, scores, attended = attention(s, e, valid)
        q = tokens.new_zeros(B, A, c["num_actions"]).index_put(flat, per_slot(
            self._by_slot("critic_head", target=target), slots,
            {"input": torch.cat([s[flat], x[flat]], dim=-1)}))
        return q, scores, attended & valid[:, None, :, None]


def _default_token_slot(tokens, num_slots):
    cols = torch.arange(tokens.shape[-2], device=tokens.device)
    return torch.where(cols < num_slots, cols, torch.full_like(cols, -1))


__all__ = ["MAACAgentModule", "MAACMultiRLModule", "MAACSharedModule"]
