"""MAAC's networks (Iqbal & Sha 2019, reference code shariqiqbal2810/MAAC), in plain torch.

Input of every network: agent i's observation as one flat vector, `flat_observation` of
its entity tokens (the tokens and their mask at the env's full capacity, in slot order, as
an MPE observation lists the other entities). Per agent i (its own weights)::

    policy π_i:   o_i → Linear(h) → LeakyReLU → Linear(h) → LeakyReLU → Linear(|A|)
                  [encoder: the first layer; head: the rest]
    critic Q_i:   s_i = state encoder_i(o_i)           Linear(h) → LeakyReLU
                  e_j = state-action encoder_j(o_j, a_j) for every present agent j
                  x_i = shared multi-head attention: query s_i, keys/values e_j, j ≠ i
                  Q_i(o, a_{-i}, ·) = head_i(s_i ⊕ x_i)  Linear(h) → LeakyReLU → Linear(|A|)

The attention (per head: selector/query and key projections without bias, value
projection + LeakyReLU) is the only shared part: `SharedAttention`. Q_i comes for all of
agent i's actions at once; agent i's own action never enters its own Q_i.
"""

from __future__ import annotations

import torch
from torch import nn

from rllib_roma.algorithms.roma.torch.roma_networks import mlp


def flat_observation(tokens, mask, token_slot, num_tokens: int):
    """(..., T_c, F) tokens and (..., T_c) mask → (..., num_tokens·(F + 1)) flat vector:
    each token column at its global position (agent slots by ``token_slot``, landmarks
    — the last columns, ``token_slot`` −1 — at the end), times its mask, then the mask."""
    *lead, Tc, Fdim = tokens.shape
    cols = torch.arange(Tc, device=tokens.device)
    position = torch.where(token_slot >= 0, token_slot, num_tokens - Tc + cols)
    m = mask.unsqueeze(-1).to(tokens.dtype)
    out = tokens.new_zeros(*lead, num_tokens, Fdim + 1)
    out[..., position, :] = torch.cat([tokens * m, m], dim=-1)
    return out.flatten(-2)


def leaky_mlp(sizes: list[int], last_activation: bool = False) -> nn.Sequential:
    """MAAC's MLPs: LeakyReLU between the layers."""
    return mlp(sizes, last_activation, activation=nn.LeakyReLU)


class SharedAttention(nn.Module):
    """MAAC's attention across agents, all heads packed (each head h/H wide)."""

    def __init__(self, hidden: int, heads: int):
        super().__init__()
        self.heads = heads
        self.selector = nn.Linear(hidden, hidden, bias=False)
        self.key = nn.Linear(hidden, hidden, bias=False)
        self.value = nn.Sequential(nn.Linear(hidden, hidden), nn.LeakyReLU())

    def forward(self, s, e, present):
        """s (B, A, h) state encodings (queries), e (B, A, h) state-action encodings,
        present (B, A) bool → (x (B, A, h): agent i's view of the others, scores
        (B, H, A, A): the unscaled attention logits, for MAAC's regularizer)."""
        B, A, h = s.shape
        H, d = self.heads, h // self.heads

        def split(t):
            return t.reshape(B, A, H, d).transpose(1, 2)             # (B, H, A, d)

        q, k, v = split(self.selector(s)), split(self.key(e)), split(self.value(e))
        scores = q @ k.transpose(-1, -2)                               # (B, H, A, A)
        others = present[:, None, None, :] & ~torch.eye(A, dtype=torch.bool,
                                                        device=s.device)
        scaled = (scores / d ** 0.5).masked_fill(~others, float("-inf"))
        weights = torch.softmax(scaled, dim=-1)
        # An agent alone has no one to attend to: its view of the others is zero.
        weights = torch.where(others.any(-1, keepdim=True), weights, torch.zeros_like(weights))
        x = (weights @ v).transpose(1, 2).reshape(B, A, h)
        return x, scores, others.expand(B, H, A, A)
