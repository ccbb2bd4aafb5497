"""RoMA's networks (paper IV), top to bottom, in plain torch.

Policy network of agent i (paper Fig. 2b)::

    O_i = entity tokens (T, F) + mask (T,)
      │  token MLP (shared, hidden h=32)                  per token
      │  ⊕ ID embedding e_j of token j's agent (0 for landmarks)
      │  Linear → h
      │  2-head self-attention over the present tokens (query: i's own token)
      │  Linear → policy feature z_i (128), ReLU
      ▼
    K candidate policy blocks (shared MLPs 128→64→|A|)    π(z_i; θ^k), k = 1..K
      │  mixed by β_i = softmax(ζ_i)  (ζ_i: agent i's K selector logits), eq. 2
      ▼
    log π_i = log Σ_k β_i^k softmax(π(z_i; θ^k))            → action logits of agent i
    (Box actions: μ_i = Σ_k β_i^k tanh(π(z_i; θ^k)) ∈ [-1, 1]^D, deterministic, TD3)

Value network, one pass for all agents (paper Fig. 2a; twin heads for TD3)::

    for each present agent j:  (O_j, a_j)
      │  a_j (one-hot, or the Box action) appended to every token of O_j (the extractor
      │  sees (O_j, a_j) jointly)
      │  a token encoder like the policy's (own weights, shared by both twins) → u_j (h)
      │  ⊕ one-hot a_j ⊕ critic ID embedding e^Q_j → Linear → x_j (h), ReLU   [per twin]
      ▼
    2-head self-attention across the present agents (mask: who is present)
      │  x_j + attn_j → Linear → value feature z_j (64), ReLU
      ▼
    K candidate value blocks (shared MLPs 64→64→1)         q(z_j; w^k)
      │  mixed by α_j = softmax(ψ_j), eq. 1
      ▼
    q_j for every agent j at once

Every weight here is shared by all agents. What is agent-specific — the ID embeddings and
the selector logits (or, with ``ensemble_heads=False``, a whole head per agent) — is passed
in as tensors gathered from the per-agent RLModules, so the parameter count of this file
depends on neither the number of agents nor the capacity.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from rllib_roma.algorithms.roma.torch.precision import uses_bfloat16


def mlp(sizes: list[int], last_activation: bool = False,
        activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_activation:
            layers.append(activation())
    return nn.Sequential(*layers)


class TokenFeatures(nn.Module):
    """Per-token features of one observer's tokens (the part of the extractor before
    attention): token MLP on token ⊕ extra, then merge with the token's ID embedding.

    ``extra_dim``: a per-observer vector appended to every token (the critic's action).
    Appending it *before* the token MLP matters: the value of an action depends on where
    things are relative to the observer (e.g. its home), and a product of the two is easy
    for a token MLP that sees both, slow to learn after attention has pooled the tokens
    (measured: correlation of Q(a) with the home direction 0.2 vs 0.8 after 1.5k fits).

    RoMA shares one (inside `TokenEncoder`); MATD3Attention gives every agent its own
    (``per_agent_encoders``), applied per observer by `per_slot`.
    """

    def __init__(self, token_dim: int, hidden: int, embed_dim: int, extra_dim: int = 0):
        super().__init__()
        self.token_mlp = mlp([token_dim + extra_dim, hidden, hidden], last_activation=True)
        self.merge = nn.Linear(hidden + embed_dim, hidden)

    def forward(self, tokens, token_embeddings=None, extra=None):
        """tokens (N, T, F), token_embeddings (T, d_e) or (N, T, d_e) or None, extra (N, E)
        or None → (N, T, h)."""
        # Both concatenations of the diagram (token ⊕ extra before the token MLP, feature ⊕
        # embedding before the merge) are computed as sums of split linear layers: the
        # parts that are per observer (extra) or per column (embedding) are projected once
        # instead of being copied into every token (exact; saves two (N, T, ·) copies).
        first = self.token_mlp[0]
        F_in = tokens.shape[-1]
        pre = F.linear(tokens, first.weight[:, :F_in], first.bias)
        if extra is not None:
            pre = pre + F.linear(extra, first.weight[:, F_in:]).unsqueeze(1)
        h = self.token_mlp[2:](F.relu(pre))
        hidden = h.shape[-1]
        merged = F.linear(h, self.merge.weight[:, :hidden], self.merge.bias)
        if token_embeddings is not None:
            merged = merged + F.linear(token_embeddings, self.merge.weight[:, hidden:])
        return F.relu(merged)


def per_slot(modules_by_slot: dict, slots, rows: dict, fixed: dict | None = None):
    """``modules_by_slot[s](**rows_of_s, **fixed)`` for every row, one call per distinct
    slot (rows regrouped, then put back in order). ``rows``: keyword inputs whose first
    dimension is the row (or None); ``fixed``: passed to every call unchanged."""
    order = torch.argsort(slots, stable=True)
    values, counts = torch.unique_consecutive(slots[order], return_counts=True)
    chunks, start = [], 0
    for s, n in zip(values.tolist(), counts.tolist(), strict=True):
        idx = order[start:start + n]
        start += n
        chunks.append(modules_by_slot[s](
            **{k: None if x is None else x[idx] for k, x in rows.items()}, **(fixed or {})))
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(len(order), device=order.device)
    return torch.cat(chunks)[inverse]


class TokenEncoder(TokenFeatures):
    """Entity tokens of one observer → one feature vector (paper IV.A–C): `TokenFeatures`,
    then one attention layer read at the observer's own token, then a Linear + ReLU.

    ``own_features=False`` (MATD3Attention): the token features come from each agent's
    own `TokenFeatures`, passed to `forward` as ``features``; this encoder then holds
    only the shared attention and output layers.
    """

    def __init__(self, token_dim: int, hidden: int, embed_dim: int, out_dim: int, heads: int,
                 extra_dim: int = 0, precision: str = "float32", own_features: bool = True):
        super().__init__(token_dim, hidden, embed_dim, extra_dim)
        if not own_features:
            del self.token_mlp, self.merge
        # bfloat16 autocast for this encoder's ops (``token_encoder_dtype``: "auto",
        # "bfloat16" or "float32", `precision.py`): it does most of an update's work,
        # memory-bound over N·T tokens.
        self.precision = precision
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.out = mlp([hidden, out_dim], last_activation=True)

    def forward(self, tokens, mask, token_embeddings, self_index, extra=None, features=None):
        """tokens (N, T, F), mask (N, T) bool, token_embeddings (T, d_e) — the same
        columns for every observer — or (N, T, d_e) or None, self_index (N,), extra (N, E)
        or None, features: a callable like `TokenFeatures.forward` (default: this
        encoder's own) → (N, out_dim)."""
        if self._bfloat16_on(tokens.device.type):
            with torch.autocast(tokens.device.type, dtype=torch.bfloat16):
                return self._encode(tokens, mask, token_embeddings, self_index, extra,
                                    features).float()
        return self._encode(tokens, mask, token_embeddings, self_index, extra, features)

    def _bfloat16_on(self, device_type: str) -> bool:
        # Cached on the module: a plain dict lookup that torch.compile traces (it breaks
        # its graph on `uses_bfloat16`'s functools cache).
        cache = self.__dict__.setdefault("_bfloat16_by_device", {})
        if device_type not in cache:
            cache[device_type] = uses_bfloat16(self.precision, device_type)
        return cache[device_type]

    def _encode(self, tokens, mask, token_embeddings, self_index, extra, features):
        h = (features or super().forward)(tokens, token_embeddings, extra)
        rows = torch.arange(h.shape[0], device=h.device)
        own = h[rows, self_index]                                      # (N, h)
        # One attention layer read at the observer's own token: computing only that query
        # row is exactly the self-attention output there, at O(T) instead of O(T²).
        return self.out(own + single_query_attention(self.attention, own, h, mask))


def single_query_attention(attention: nn.MultiheadAttention, query, tokens, mask):
    """``attention(query, tokens, tokens)`` for one query per row, with its own weights:
    query (N, h), tokens (N, T, h), mask (N, T) bool (True = attend) → (N, h).

    Keys and values are never formed. Per head j, q_j·(W_k,j t + b_k,j) =
    (W_k,j^T q_j)·t + const, and Σ_t w_t (W_v,j t + b_v,j) = W_v,j (Σ_t w_t t) + b_v,j
    (the weights sum to 1), so the query is mapped into token space and the tokens are
    pooled before the value projection: two passes over the (N, T, h) tokens, no
    (N, T, 2h) key-value tensor. Measured fwd+bwd at the 8g8r size (N = 16384, T = 18):
    134 ms, against 447 ms for per-token keys and values and 400 ms for PyTorch's
    scaled_dot_product_attention; the result is the same (`tests/test_loss_exactness.py`).
    """
    N, T, h = tokens.shape
    H = attention.num_heads
    d = h // H
    w_q, w_k, w_v = attention.in_proj_weight.split([h, h, h])
    b_q, _, b_v = attention.in_proj_bias.split([h, h, h])     # b_k: constant over t
    q = F.linear(query, w_q, b_q).reshape(N, H, d).transpose(0, 1) * d ** -0.5  # (H, N, d)
    q_in_token_space = torch.bmm(q, w_k.reshape(H, d, h)).permute(1, 2, 0)      # (N, h, H)
    scores = torch.bmm(tokens, q_in_token_space)                                # (N, T, H)
    scores = scores.masked_fill(~mask.unsqueeze(-1), float("-inf"))
    weights = torch.softmax(scores, dim=1)
    pooled = torch.bmm(weights.transpose(1, 2), tokens).transpose(0, 1)         # (H, N, h)
    values = torch.baddbmm(b_v.reshape(H, 1, d), pooled,
                           w_v.reshape(H, d, h).transpose(1, 2))                # (H, N, d)
    return attention.out_proj(values.transpose(0, 1).reshape(N, h))


def _in_projections(attention: nn.MultiheadAttention):
    """``attention``'s query projection and its packed key-value projection (→ 2h)."""
    h = attention.embed_dim
    w_q, w_kv = attention.in_proj_weight.split([h, 2 * h])
    b_q, b_kv = attention.in_proj_bias.split([h, 2 * h])
    return (lambda x: F.linear(x, w_q, b_q)), (lambda x: F.linear(x, w_kv, b_kv))


class CandidateBlocks(nn.Module):
    """K MLPs ``in → hidden → out`` evaluated at once (batched weights): (N, in) → (N, K, out)."""

    def __init__(self, num_blocks: int, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.w1 = nn.Parameter(torch.empty(num_blocks, in_dim, hidden))
        self.b1 = nn.Parameter(torch.zeros(num_blocks, hidden))
        self.w2 = nn.Parameter(torch.empty(num_blocks, hidden, out_dim))
        self.b2 = nn.Parameter(torch.zeros(num_blocks, out_dim))
        for w in (self.w1, self.w2):               # nn.Linear's default init, per block
            for k in range(num_blocks):
                nn.init.kaiming_uniform_(w.data[k].T, a=5 ** 0.5)

    def forward(self, z):
        return self.apply_weights((self.w1, self.b1, self.w2, self.b2), z)

    @staticmethod
    def apply_weights(weights, z):
        """The K blocks given as stacked (w1, b1, w2, b2), e.g. one head per agent."""
        w1, b1, w2, b2 = weights
        h = F.relu(torch.einsum("ni,kih->nkh", z, w1) + b1)
        return torch.einsum("nkh,kho->nko", h, w2) + b2

    @staticmethod
    def apply_own(weights, z, block_of_row):
        """Row n through block ``block_of_row[n]`` alone: (N, in), (N,) → (N, out). The
        per-agent heads (ensemble off): `apply_weights` on every head would cost M times
        the work for M agents, every row but its own head's thrown away (measured at 8g8r:
        0.80 s against 0.065 s a critic-head pass, forward and backward; the same values,
        rounded differently: ≤ 2.4e-7)."""
        w1, b1, w2, b2 = weights
        blocks = {k: (lambda z, k=k: F.relu(z @ w1[k] + b1[k]) @ w2[k] + b2[k])
                  for k in range(len(w1))}
        return per_slot(blocks, block_of_row, {"z": z})


def mix_policy(block_logits, block_weights):
    """log Σ_k β^k softmax(l^k): the mixture of the K candidate policies, as logits.

    block_logits (N, K, A), block_weights (N, K) summing to 1 → (N, A).
    """
    log_w = torch.log(block_weights.clamp_min(1e-12)).unsqueeze(-1)
    return torch.logsumexp(log_w + F.log_softmax(block_logits, dim=-1), dim=1)


def mix_actions(block_outputs, block_weights):
    """Σ_k β^k tanh(μ^k): the mixture of K deterministic candidate policies (Box actions),
    each in [-1, 1], so the mixture is too. (N, K, D), (N, K) → (N, D)."""
    return (torch.tanh(block_outputs) * block_weights.unsqueeze(-1)).sum(dim=1)


def mix_values(block_values, block_weights):
    """Σ_k α^k q^k: (N, K, 1), (N, K) → (N,)."""
    return (block_values.squeeze(-1) * block_weights).sum(dim=-1)


class PolicyNet(nn.Module):
    def __init__(self, token_dim, num_actions, hidden, embed_dim, feature_dim, heads,
                 num_blocks, block_hidden, precision="float32", own_features=True):
        super().__init__()
        self.encoder = TokenEncoder(token_dim, hidden, embed_dim, feature_dim, heads,
                                    precision=precision, own_features=own_features)
        self.blocks = CandidateBlocks(num_blocks, feature_dim, block_hidden, num_actions)

    def forward(self, tokens, mask, token_embeddings, self_index, block_weights):
        z = self.encoder(tokens, mask, token_embeddings, self_index)
        return mix_policy(self.blocks(z), block_weights)


class CriticNet(nn.Module):
    """One of the twin centralized critics: every agent's Q in one pass.

    Its input u_j comes from `TokenEncoder` (the observation part), which both twins
    share, as pixel-based TD3/SAC share their encoder: the twins still differ in
    everything from the action on, and observation encoding is the costly part.
    """

    def __init__(self, num_actions, hidden, embed_dim, feature_dim, heads, num_blocks,
                 block_hidden):
        super().__init__()
        self.with_action = nn.Linear(hidden + num_actions + embed_dim, hidden)
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.out = mlp([hidden, feature_dim], last_activation=True)
        self.blocks = CandidateBlocks(num_blocks, feature_dim, block_hidden, 1)

    def agent_inputs(self, u, actions_onehot, agent_embeddings):
        """x_j from u_j, a_j and e^Q_j: (..., h), (..., |A|), (..., d_e) or None."""
        parts = [u, actions_onehot] + ([agent_embeddings] if agent_embeddings is not None
                                       else [])
        return F.relu(self.with_action(torch.cat(parts, dim=-1)))

    def features(self, x, present):
        """Attention across the present agents: x (B, A, h), present (B, A) bool →
        value features z (B, A, value_feature_dim)."""
        attended, _ = self.attention(x, x, x, key_padding_mask=~present, need_weights=False)
        return self.out(x + attended)

    def own_features(self, x_own, x_rest, present):
        """z_i of every agent i when agent i alone has input ``x_own[:, i]`` and every
        other agent j keeps ``x_rest[:, j]`` (the actor loss: i acts with its policy, the
        others as replayed). Equal to ``features`` on A such inputs, one per agent, keeping
        row i of the i-th, at O(A²) per sample instead of O(A³): the attention scores are
        q_i·k_j with k_j from ``x_rest`` off the diagonal and from ``x_own`` on it, and the
        same for the values. Uses ``self.attention``'s own weights. (B, A, h) ×2 → (B, A, f).
        """
        att = self.attention
        B, A, h = x_own.shape
        H = att.num_heads
        query_proj, key_value_proj = _in_projections(att)

        def heads(t):                                              # (B, A, h) → (B, H, A, h/H)
            return t.reshape(B, A, H, h // H).transpose(1, 2)

        def keys_values(x):
            return (heads(t) for t in key_value_proj(x).chunk(2, dim=-1))

        q = heads(query_proj(x_own)) * (h // H) ** -0.5
        k_own, v_own = keys_values(x_own)
        k_rest, v_rest = keys_values(x_rest)
        scores = q @ k_rest.transpose(-1, -2)                      # (B, H, A, A)
        diagonal = (q * k_own).sum(-1)                             # (B, H, A)
        eye = torch.eye(A, dtype=torch.bool, device=x_own.device)
        scores = torch.where(eye, diagonal.unsqueeze(-1), scores)
        scores = scores.masked_fill(~present[:, None, None, :], float("-inf"))
        weights = torch.softmax(scores, dim=-1)
        mixed = weights @ v_rest + weights.diagonal(dim1=-2, dim2=-1).unsqueeze(-1) * (
            v_own - v_rest)
        attended = att.out_proj(mixed.transpose(1, 2).reshape(B, A, h))
        return self.out(x_own + attended)
