"""RoMA's RLModules: one ``__shared__`` module, one small module per agent, and the
MultiRLModule that runs them together.

Who owns what (each parameter exactly once, so each is in exactly one optimizer)::

    __shared__ (RoMASharedModule)          green_0, red_1, ... (RoMAAgentModule)
      policy:  token MLP, attention,         policy:  ID embedding e_i (d_e),
               K candidate policy blocks              selector logits ζ_i (K)
      critic:  token MLP, attention (obs),   critic:  ID embedding e^Q_i (d_e),
               2 twins × (action merge,               selector logits ψ_i (K, both twins)
               agent attention, K value blocks)
      + target copies                        + target copies

An agent module holds a plain (unregistered) reference to the shared one, set by
`RoMAMultiRLModule.setup` and `.add_module`: registering it as a child would put the shared
weights into every agent's parameters, optimizer, state and weight sync.

The forward pass never loops over agents: `RoMAMultiRLModule` stacks every agent's
embedding and selector into per-slot tables and runs one batched pass (see
`roma_networks.py` for the network diagram). With ``inference_only=True`` (env runners)
there are no critics and no targets.
"""

from __future__ import annotations

from typing import Any

import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.utils import make_target_network
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI, TargetNetworkAPI
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.annotations import override
from torch import nn
from torch.nn import functional as F

from rllib_roma.algorithms.roma.default_roma_rl_module import (
    NEWCOMER_MODULE_ID,
    NOT_AN_AGENT,
    SHARED_MODULE_ID,
)
from rllib_roma.algorithms.roma.torch.roma_networks import (
    CandidateBlocks,
    CriticNet,
    PolicyNet,
    TokenEncoder,
    TokenFeatures,
    mix_actions,
    mix_policy,
    mix_values,
    per_slot,
)


class _JointTargets(TargetNetworkAPI):
    """`TargetNetworkAPI` for modules whose targets are only evaluated jointly, by
    `RoMAMultiRLModule` (``policy_logits(..., target=True)``, ``critic_inputs(...,
    target=True)``): the learner takes the Polyak pairs from `get_target_network_pairs`."""

    @override(TargetNetworkAPI)
    def forward_target(self, batch, **kwargs):
        raise ValueError("RoMA's target networks run jointly for all agents: call "
                         "RoMAMultiRLModule.policy_logits / critic_inputs with target=True")


class RoMASharedModule(TorchRLModule, InferenceOnlyAPI, _JointTargets):
    """Every weight that all agents share. Never mapped to an agent."""

    def setup(self):
        c = self.model_config
        embed = c["embedding_dim"] if c["use_id_embedding"] else 0
        blocks = c["num_blocks"] if c["ensemble_heads"] else 1   # unused if per-agent heads
        common = dict(token_dim=c["token_dim"], num_actions=c["num_actions"],
                      hidden=c["hidden_dim"], embed_dim=embed, heads=c["num_heads"],
                      num_blocks=blocks, block_hidden=c["block_hidden_dim"])
        precision = c.get("token_encoder_dtype", "float32")      # absent before v0.5
        shared_features = not c.get("per_agent_encoders", False)
        self.policy = PolicyNet(feature_dim=c["policy_feature_dim"], precision=precision,
                                own_features=shared_features, **common)
        if not c["ensemble_heads"]:
            del self.policy.blocks
        if not self.inference_only:
            self.critic_encoder = TokenEncoder(c["token_dim"], c["hidden_dim"], embed,
                                               c["hidden_dim"], c["num_heads"],
                                               extra_dim=c["num_actions"],
                                               precision=precision,
                                               own_features=shared_features)
            twin = {k: v for k, v in common.items() if k != "token_dim"}
            self.critics = nn.ModuleList(
                [CriticNet(feature_dim=c["value_feature_dim"], **twin) for _ in range(2)])
            if not c["ensemble_heads"]:
                for critic in self.critics:
                    del critic.blocks
            self.make_target_networks()
            # Learner bookkeeping that must survive checkpoints: policy/target updates
            # happen every `policy_delay`-th critic update.
            self.register_buffer("critic_update_count", torch.zeros((), dtype=torch.long))

    @override(TargetNetworkAPI)
    def make_target_networks(self) -> None:
        self.target_policy = make_target_network(self.policy)
        self.target_critic_encoder = make_target_network(self.critic_encoder)
        self.target_critics = make_target_network(self.critics)

    @override(TargetNetworkAPI)
    def get_target_network_pairs(self):
        return [(self.policy, self.target_policy),
                (self.critic_encoder, self.target_critic_encoder),
                (self.critics, self.target_critics)]

    def get_non_inference_attributes(self) -> list[str]:
        return ["critic_encoder", "critics", "target_policy", "target_critic_encoder",
                "target_critics", "critic_update_count"]

    def critic_parameters(self) -> list[nn.Parameter]:
        return list(self.critic_encoder.parameters()) + list(self.critics.parameters())

    def own_parameters(self, network: str) -> list[nn.Parameter]:
        """The shared parameters of ``network`` ("policy" or "critic")."""
        return list(self.policy.parameters()) if network == "policy" else \
            self.critic_parameters()

    def _forward(self, batch, **kwargs):
        raise ValueError(f"{SHARED_MODULE_ID!r} holds shared layers only; no agent may be "
                         "mapped to it (use one module id per agent)")


class RoMAAgentModule(TorchRLModule, InferenceOnlyAPI, _JointTargets):
    """One agent's own parameters: ID embeddings and selectors (or heads, if not ensemble)."""

    def setup(self):
        c = self.model_config
        d, K = c["embedding_dim"], c["num_blocks"]
        self._shared = None                       # set by RoMAMultiRLModule (not a child)
        if c["use_id_embedding"]:
            self.policy_embedding = nn.Parameter(torch.randn(d))
            # What the other agents' policies see of it while it is hidden
            # (``hide_newcomer_embedding``, set by the learner): state, never trained.
            self.register_buffer("policy_embedding_shown", torch.zeros(d))
            self.register_buffer("policy_embedding_hidden", torch.zeros((), dtype=torch.bool))
        if c["ensemble_heads"]:
            self.policy_selector = nn.Parameter(torch.zeros(K))    # uniform mix at start
        else:
            self.policy_head = CandidateBlocks(1, c["policy_feature_dim"],
                                               c["block_hidden_dim"], c["num_actions"])
        embed = d if c["use_id_embedding"] else 0
        if c.get("per_agent_encoders", False):          # MATD3Attention: own extractors
            self.policy_features = TokenFeatures(c["token_dim"], c["hidden_dim"], embed)
        if self.inference_only:
            return
        if c.get("per_agent_encoders", False):
            self.critic_features = TokenFeatures(c["token_dim"], c["hidden_dim"], embed,
                                                 extra_dim=c["num_actions"])
        if c["use_id_embedding"]:
            self.critic_embedding = nn.Parameter(torch.randn(d))
        if c["ensemble_heads"]:
            self.critic_selector = nn.Parameter(torch.zeros(K))
        else:
            self.critic_heads = nn.ModuleList(
                [CandidateBlocks(1, c["value_feature_dim"], c["block_hidden_dim"], 1)
                 for _ in range(2)])
        self.make_target_networks()

    @override(TargetNetworkAPI)
    def make_target_networks(self) -> None:
        # The embeddings and selectors are plain parameters of this module: their targets
        # sit in one ParameterDict, keyed by name.
        self.target = make_target_network(self._own_tensors())
        for name in self.OWN_NETWORKS:
            if hasattr(self, name):
                setattr(self, f"target_{name}", make_target_network(getattr(self, name)))

    def _own_tensors(self) -> nn.ParameterDict:
        """This module's own (non-head) parameters, as a module: the same Parameter
        objects, not copies."""
        return nn.ParameterDict(dict(self.named_parameters(recurse=False)))

    @override(TargetNetworkAPI)
    def get_target_network_pairs(self):
        pairs = [(self._own_tensors(), self.target)]
        pairs += [(getattr(self, n), getattr(self, f"target_{n}")) for n in self.OWN_NETWORKS
                  if hasattr(self, n)]
        return pairs

    def get_non_inference_attributes(self) -> list[str]:
        return ["critic_embedding", "critic_selector", "critic_heads", "critic_features",
                "target", *(f"target_{n}" for n in self.OWN_NETWORKS)]

    #: Sub-networks an agent may own (per-agent heads, MATD3Attention's extractors).
    OWN_NETWORKS = ("policy_head", "critic_heads", "policy_features", "critic_features")
    #: Its feature extractors: what a baseline's transfer on a join builds anew.
    ENCODERS = ("policy_features", "critic_features")

    def own_parameters(self, network: str) -> list[nn.Parameter]:
        """This agent's trainable parameters of ``network`` ("policy" or "critic")."""
        return [p for n, p in self.named_parameters()
                if n.split(".")[0].startswith(network)]

    def _forward(self, batch, **kwargs):
        raise ValueError("an agent's RoMA module acts only through RoMAMultiRLModule, which "
                         "gathers every agent's embedding; call the MultiRLModule")


class RoMANewcomerModule(TorchRLModule):
    """The env runners' placeholder (`NEWCOMER_MODULE_ID`) for agents the env started
    before their module exists on the runner. It owns nothing: `RoMAMultiRLModule` runs
    its rows through the shared layers with each row's slot read from its own token
    (``is_self``) and that slot's table rows — zeros (a neutral ID embedding) and zero
    selector logits (a uniform mix of the K blocks) while the slot has no module: a
    policy that reads no type. Once the agent's module arrives, the same rows use it."""

    def setup(self):
        pass

    def _forward(self, batch, **kwargs):
        raise ValueError(f"{NEWCOMER_MODULE_ID!r} acts only through RoMAMultiRLModule")


class RoMAMultiRLModule(MultiRLModule):
    """Runs all agents' policies (and, on learners, critics) in single batched passes."""

    def setup(self):
        super().setup()
        for mid in self._rl_modules:
            self._link(mid)

    def add_module(self, module_id, module, *, override=False):
        super().add_module(module_id, module, override=override)
        self._link(module_id)

    def _link(self, module_id):
        if module_id == SHARED_MODULE_ID:
            for mid, m in self._rl_modules.items():
                if mid not in NOT_AN_AGENT:
                    object.__setattr__(m, "_shared", self._rl_modules[SHARED_MODULE_ID])
        elif module_id != NEWCOMER_MODULE_ID and SHARED_MODULE_ID in self._rl_modules:
            object.__setattr__(self._rl_modules[module_id], "_shared", self.shared)

    # ------------------------------------------------------------------ structure
    @property
    def shared(self) -> RoMASharedModule:
        return self._rl_modules[SHARED_MODULE_ID]

    @property
    def cfg(self) -> dict:
        return self.shared.model_config

    def agent_module_ids(self) -> list[str]:
        return [m for m in self._rl_modules if m not in NOT_AN_AGENT]

    def slot_of(self, module_id: str) -> int:
        try:
            return self.cfg["slot_index"][module_id]
        except KeyError:
            raise ValueError(f"module id {module_id!r} is not an agent slot of the env; "
                             f"allowed: the env's possible_agents") from None

    def slot_has_module(self) -> torch.Tensor:
        """(S,) bool: which agent slots have a module now."""
        has = torch.zeros(self.cfg["num_agent_slots"], dtype=torch.bool)
        has[[self.slot_of(m) for m in self.agent_module_ids()]] = True
        return has

    def _tables(self, network: str, target: bool) -> dict[str, Any]:
        """Per-slot tables of every agent's own parameters, built differentiably.

        Returns {"embedding": (S, d_e) or None, "selector": (S, K) or None,
        "features": {slot: that agent's `TokenFeatures`} (``per_agent_encoders``) or None,
        "head_rows": (S,) row into "heads" (ensemble off), "heads": stacked head weights}.
        Slots without a module get zeros (they are never present).
        """
        c = self.cfg
        mids = self.agent_module_ids()
        S = c["num_agent_slots"]
        device = next(self.shared.parameters()).device
        slots = torch.tensor([self.slot_of(m) for m in mids], dtype=torch.long, device=device)
        mods = [self._rl_modules[m] for m in mids]

        def own(name):
            if target:
                return [m.target[name] for m in mods]
            return [getattr(m, name) for m in mods]

        out: dict[str, Any] = {"embedding": None, "selector": None, "features": None}
        if c.get("per_agent_encoders", False):
            name = ("target_" if target else "") + f"{network}_features"
            out["features"] = {self.slot_of(m): getattr(self._rl_modules[m], name)
                               for m in mids}
        if c["use_id_embedding"]:
            rows = torch.stack(own(f"{network}_embedding"))
            out["embedding"] = torch.zeros(S, rows.shape[-1], device=device).index_put(
                (slots,), rows)
            hidden = [m.policy_embedding_hidden for m in mods] if network == "policy" else []
            if any(bool(h) for h in hidden):       # ``hide_newcomer_embedding`` in a phase
                out["hidden"] = torch.zeros(S, dtype=torch.bool, device=device).index_put(
                    (slots,), torch.stack(hidden))
                out["shown"] = torch.zeros_like(out["embedding"]).index_put(
                    (slots,), torch.stack([m.policy_embedding_shown for m in mods]))
        if c["ensemble_heads"]:
            rows = torch.stack(own(f"{network}_selector"))
            out["selector"] = torch.zeros(S, rows.shape[-1], device=device).index_put(
                (slots,), rows)
        else:
            head_rows = torch.full((S,), 0, dtype=torch.long, device=device)
            head_rows[slots] = torch.arange(len(mids), device=device)
            out["head_rows"] = head_rows
            if network == "policy":
                heads = [(m.target_policy_head if target else m.policy_head) for m in mods]
                out["heads"] = _stack_heads(heads)
            else:
                out["heads"] = [
                    _stack_heads([(m.target_critic_heads if target else m.critic_heads)[i]
                                  for m in mods]) for i in range(2)]
        return out

    # ------------------------------------------------------------------ policy
    def policy_logits(self, tokens, mask, self_slot, token_slot=None, target=False,
                      with_raw=False):
        """Discrete actions: logits (log-probabilities of the mixture) for N observers at
        once, (N, A).

        With ``with_raw=True`` also returns the candidate blocks' raw (pre-softmax)
        outputs, (N, K, A): the actor's regularizer acts on those, not on log-probs.

        tokens (N, T, F), mask (N, T) bool, self_slot (N,) slot of each observer,
        token_slot (T,) slot of each token column (-1 landmark; default: column j is slot
        j for j < S). Token columns no observer can see are dropped before attention.
        """
        raw, weights = self._policy_blocks(tokens, mask, self_slot, token_slot, target)
        logits = mix_policy(raw, weights) if weights is not None else \
            F.log_softmax(raw.squeeze(1), dim=-1)
        return (logits, raw) if with_raw else logits

    def policy_actions(self, tokens, mask, self_slot, token_slot=None, target=False,
                       with_raw=False):
        """Box actions: the deterministic actions μ in [-1, 1]^D for N observers, (N, D)
        (RLlib maps them onto the Box, `normalize_actions`). Arguments and ``with_raw`` as
        in `policy_logits` (raw: the blocks' pre-tanh outputs)."""
        raw, weights = self._policy_blocks(tokens, mask, self_slot, token_slot, target)
        actions = mix_actions(raw, weights) if weights is not None else \
            torch.tanh(raw.squeeze(1))
        return (actions, raw) if with_raw else actions

    def _policy_blocks(self, tokens, mask, self_slot, token_slot, target):
        """The policy network up to the mixture: raw block outputs (N, K, A) and the
        selector weights β (N, K) (None with per-agent heads: K = 1, the agent's own)."""
        S = self.cfg["num_agent_slots"]
        if token_slot is None:
            cols = torch.arange(tokens.shape[1], device=tokens.device)
            token_slot = torch.where(cols < S, cols, torch.full_like(cols, -1))
        keep = mask.any(dim=0)
        tokens, mask, token_slot = tokens[:, keep], mask[:, keep], token_slot[keep]
        # Column of the observer's own token.
        col_of_slot = torch.full((S,), -1, dtype=torch.long, device=tokens.device)
        agent_cols = torch.nonzero(token_slot >= 0).squeeze(-1)
        col_of_slot[token_slot[agent_cols]] = agent_cols
        self_index = col_of_slot[self_slot]
        if (self_index < 0).any():
            raise ValueError("an observer's own token is masked out; its observation is "
                             "not an entity-token observation of this env")
        net = self.shared.target_policy if target else self.shared.policy
        tab = self._tables("policy", target)
        token_emb = None if tab["embedding"] is None else _seen_embeddings(tab, token_slot,
                                                                           self_slot)
        z = net.encoder(tokens, mask, token_emb, self_index,
                        features=_observer_features(tab["features"], self_slot))
        if self.cfg["ensemble_heads"]:
            return net.blocks(z), F.softmax(tab["selector"][self_slot], dim=-1)
        own = CandidateBlocks.apply_own(tab["heads"], z, tab["head_rows"][self_slot])
        return own.unsqueeze(1), None                                       # (N, 1, A)

    # ------------------------------------------------------------------ critics
    def critic_inputs(self, tokens, mask, token_slot, agent_slot, valid, actions_onehot,
                      target=False, tab=None):
        """Per-agent features u_j of (O_j, a_j), (B, A, h), shared by both twins, and the
        per-slot critic tables (built here unless ``tab`` is given).

        token_slot: the slot of each token column, (T,), or (B, T) with equal rows (a
        `JointReplayBuffer` batch: every row has the same columns)."""
        encoder = self.shared.target_critic_encoder if target else self.shared.critic_encoder
        tab = self._tables("critic", target) if tab is None else tab
        token_slot = _same_columns(token_slot)
        B, A = agent_slot.shape
        u = tokens.new_zeros(B, A, encoder.out[0].out_features)
        # Token columns no observer in the batch sees (empty slots up to the capacity) are
        # dropped: the attention masks them anyway, the token MLP would not.
        keep = mask.flatten(0, -2).any(dim=0)
        tokens, mask, token_slot = tokens[..., keep, :], mask[..., keep], token_slot[keep]
        flat = valid.nonzero(as_tuple=True)
        tok, msk = tokens[flat], mask[flat]
        # The observer's own token is the one flagged is_self: u_j is a function of O_j
        # alone, so swapping two agents' (O, a) only matters through their ID embeddings.
        self_index = (tok[..., self.cfg["is_self_feature"]] * msk).argmax(dim=-1)
        token_emb = None if tab["embedding"] is None else _lookup(tab["embedding"],
                                                                   token_slot)
        u[flat] = encoder(tok, msk, token_emb, self_index, extra=actions_onehot[flat],
                          features=_observer_features(tab["features"], agent_slot[flat]))
        return u, tab

    def critic_action_inputs(self, twin, u, actions_onehot, agent_slot, tab, target=False):
        """x_j = f(u_j, a_j, e^Q_j) for every agent column: (B, A, h)."""
        critic = (self.shared.target_critics if target else self.shared.critics)[twin]
        emb = None if tab["embedding"] is None else _lookup(tab["embedding"], agent_slot)
        return critic.agent_inputs(u, actions_onehot, emb)

    def critic_values(self, twin, x, present, agent_slot, tab, target=False):
        critic = (self.shared.target_critics if target else self.shared.critics)[twin]
        return self._values(critic, twin, critic.features(x, _never_empty(present)),
                            agent_slot, tab)

    def critic_own_values(self, twin, x_own, x_rest, present, agent_slot, tab):
        """Q_i of every agent i when i alone has input ``x_own`` and the others keep
        ``x_rest`` (the actor loss; `CriticNet.own_features`): (B, A)."""
        critic = self.shared.critics[twin]
        z = critic.own_features(x_own, x_rest, _never_empty(present))
        return self._values(critic, twin, z, agent_slot, tab)

    def _values(self, critic, twin, z, agent_slot, tab):
        """``critic``'s value heads on value features z (B, A, f): (B, A)."""
        B, A, _ = z.shape
        z = z.reshape(B * A, -1)
        if self.cfg["ensemble_heads"]:
            weights = F.softmax(_lookup(tab["selector"], agent_slot), dim=-1)
            return mix_values(critic.blocks(z), weights.reshape(B * A, -1)).reshape(B, A)
        rows = tab["head_rows"][agent_slot.clamp_min(0)].reshape(-1)
        return CandidateBlocks.apply_own(tab["heads"][twin], z, rows).reshape(B, A)

    # ------------------------------------------------------------------ acting
    def _act(self, batch, explore: bool, t: int | None):
        missing = [m for m in batch if m not in self]
        if missing:
            # Else RLlib fails later with a bare AssertionError
            # (`MultiAgentEpisode.add_env_step`, ray 2.60).
            raise ValueError(
                f"agent(s) {missing} act on this env runner but have no module here: the env "
                "started them on its own, which only RoMA takes (its newcomer placeholder "
                "acts for them until their modules exist); with this algorithm agents must "
                "join through it (algo.add_agents(...) or the env_config schedule)")
        # Slot order, not the batch's: RLlib's connectors order modules by set iteration
        # (string hashes differ per process), and the random draws below go in this order,
        # so a seeded run would otherwise act differently in every process. The
        # placeholder's rows (env-started newcomers) come last.
        mids = sorted((m for m in batch if m not in NOT_AN_AGENT), key=self.slot_of)
        if NEWCOMER_MODULE_ID in batch:
            mids.append(NEWCOMER_MODULE_ID)
        if not mids:
            return {}
        obs = [batch[m][Columns.OBS] for m in mids]
        for m, o in zip(mids, obs, strict=True):
            _check_observation(m, o, self.cfg)
        sizes = [len(o["tokens"]) for o in obs]
        tokens = torch.cat([o["tokens"] for o in obs]).float()
        mask = torch.cat([o["mask"] for o in obs]) > 0.5
        self_slot = torch.cat([
            self.observer_slots(o) if m == NEWCOMER_MODULE_ID else
            torch.full((n,), self.slot_of(m), dtype=torch.long)
            for m, o, n in zip(mids, obs, sizes, strict=True)]).to(tokens.device)
        if self.cfg.get("continuous", False):
            actions = self.policy_actions(tokens, mask, self_slot)
            extra = {}
            if explore:
                actions = self._explore_box(actions, t)
        else:
            logits = self.policy_logits(tokens, mask, self_slot)
            extra = {Columns.ACTION_DIST_INPUTS: logits.split(sizes)}
            actions = self._explore_discrete(logits, t) if explore else logits.argmax(dim=-1)
        out = {}
        for i, (m, a) in enumerate(zip(mids, actions.split(sizes), strict=True)):
            out[m] = {Columns.ACTIONS: a, **{k: v[i] for k, v in extra.items()}}
        return out

    def observer_slots(self, obs) -> torch.Tensor:
        """(N,) the slot of each row's observer, read from its own token (the
        ``is_self`` feature among the agent-slot tokens): the placeholder's rows carry no
        agent id."""
        S, f = self.cfg["num_agent_slots"], self.cfg["is_self_feature"]
        flags = obs["tokens"][:, :S, f].float() * (obs["mask"][:, :S] > 0.5)
        best, slot = flags.max(dim=-1)
        if not (best > 0.5).all():
            raise ValueError("an agent acting through the newcomer placeholder has no own "
                             "token (is_self) among the env's agent slots: the env started "
                             "an agent whose id is not one of its possible_agents")
        return slot.long()

    def _explore_discrete(self, logits, t):
        """ε-greedy around samples of the policy: with probability ε a uniform action."""
        eps = exploration_epsilon(self.cfg, t or 0)
        sampled = torch.distributions.Categorical(logits=logits).sample()
        uniform = torch.randint_like(sampled, logits.shape[-1])
        return torch.where(torch.rand(len(sampled), device=logits.device) < eps,
                           uniform, sampled)

    def _explore_box(self, actions, t):
        """TD3's Gaussian noise on μ (clipped to [-1, 1]); with probability ε (the same
        schedule as Discrete actions) a uniform action instead."""
        eps = exploration_epsilon(self.cfg, t or 0)
        noisy = (actions + self.cfg["exploration_noise"] * torch.randn_like(actions)
                 ).clamp(-1.0, 1.0)
        uniform = torch.rand_like(actions) * 2 - 1
        pick = torch.rand(len(actions), 1, device=actions.device) < eps
        return torch.where(pick, uniform, noisy)

    def _forward_inference(self, batch, **kwargs):
        return self._act(batch, explore=False, t=None)

    def _forward_exploration(self, batch, t=None, **kwargs):
        # A parallel start search plays its episodes greedily (`roster_sync`).
        explore = not getattr(self, "search_acts_greedily", False)
        return self._act(batch, explore=explore, t=t)

    def _forward_train(self, batch, **kwargs):
        # The learner calls the policy/critic methods above itself (joint losses).
        return {}

    def _forward(self, batch, **kwargs):
        return self._act(batch, explore=False, t=None)


def _check_observation(agent: str, obs, cfg: dict) -> None:
    """A user env's observation, before it reaches the networks: the declared token shape
    and finite numbers (else torch fails inside RLlib, or NaNs reach replay and weights)."""
    tokens, mask = obs["tokens"], obs["mask"]
    want = (cfg["num_tokens"], cfg["token_dim"])
    if tuple(tokens.shape[1:]) != want or tuple(mask.shape[1:]) != want[:1]:
        raise ValueError(
            f"observation of agent {agent!r} has tokens of shape {tuple(tokens.shape[1:])} "
            f"and mask {tuple(mask.shape[1:])}; the env's observation space declares "
            f"tokens {want} and mask {want[:1]}: the env must return what its space says")
    if not (torch.isfinite(tokens).all() and torch.isfinite(mask).all()):
        bad = torch.nonzero(~torch.isfinite(tokens))
        where = f" (tokens{tuple(bad[0].tolist()[1:])})" if len(bad) else " (mask)"
        raise ValueError(f"observation of agent {agent!r} holds NaN or inf{where}; RoMA "
                         "needs finite observations: fix the env (or clip its values)")


def exploration_epsilon(cfg: dict, t: int) -> float:
    """Linear decay from ``initial`` to ``final`` over ``exploration_timesteps`` env steps."""
    e0, e1, n = (cfg["exploration_initial_epsilon"], cfg["exploration_final_epsilon"],
                 cfg["exploration_timesteps"])
    frac = 1.0 if n <= 0 else min(1.0, max(0, t) / n)
    return float(e0 + frac * (e1 - e0))


def _observer_features(features_by_slot, observer_slot):
    """Per-agent token features (MATD3Attention), each observer through its own
    `TokenFeatures`; None (shared features) when the model has none."""
    if features_by_slot is None:
        return None
    def features(tokens, token_embeddings, extra):
        rows, fixed = {"tokens": tokens, "extra": extra}, {}
        per_row = token_embeddings is not None and token_embeddings.dim() == 3
        (rows if per_row else fixed)["token_embeddings"] = token_embeddings
        return per_slot(features_by_slot, observer_slot, rows, fixed)

    return features


def _seen_embeddings(tab, token_slot, self_slot):
    """The policy ID embedding of each token column, (T, d_e); while some agent's is
    hidden (``hide_newcomer_embedding``), per observer, (N, T, d_e): every observer but
    its owner sees the hidden one's ``shown`` row (its start) instead of the trained one."""
    seen = _lookup(tab["embedding"], token_slot)
    if "hidden" not in tab:
        return seen
    hidden = tab["hidden"][token_slot.clamp_min(0)] & (token_slot >= 0)          # (T,)
    others = token_slot.unsqueeze(0) != self_slot.unsqueeze(1)                  # (N, T)
    return torch.where((hidden & others).unsqueeze(-1),
                       _lookup(tab["shown"], token_slot), seen)


def _lookup(table, slots):
    """table (S, d) indexed by slots (any shape, -1 → zeros)."""
    safe = slots.clamp_min(0)
    out = table[safe]
    return torch.where((slots >= 0).unsqueeze(-1), out, torch.zeros_like(out))


def _same_columns(token_slot):
    """(T,) token-column slots from (T,) or (B, T) with equal rows."""
    if token_slot.dim() == 1:
        return token_slot
    if not (token_slot == token_slot[:1]).all():
        raise ValueError("token_slot differs between batch rows; the critic needs one "
                         "column layout per batch (as JointReplayBuffer gives): (T,) or "
                         "(B, T) with equal rows")
    return token_slot[0]


def _never_empty(present):
    """Attention over an all-masked row gives NaN; unmask column 0 there (its outputs are
    discarded by the caller's masks)."""
    empty = ~present.any(dim=-1, keepdim=True)
    first = torch.zeros_like(present)
    first[..., 0] = True
    return present | (empty & first)


def _stack_heads(heads: list[CandidateBlocks]):
    return tuple(torch.cat([getattr(h, n) for h in heads]) for n in ("w1", "b1", "w2", "b2"))


__all__ = ["RoMAAgentModule", "RoMAMultiRLModule", "RoMANewcomerModule", "RoMASharedModule",
           "exploration_epsilon"]
