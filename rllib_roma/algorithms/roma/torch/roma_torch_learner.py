"""RoMA's MATD3 losses on joint batches, in torch (paper III.C, VI.B).

Per update (one batch of joint rows, every present agent side by side):

* critics: y_i = r_i + γ · min_{twin} Q'_i(O', a'), no bootstrap for agents that left; loss
  Σ_twin mean_i (Q_i(O, a) − y_i)². a'_j: target policy smoothing — for Discrete actions a
  hard Gumbel-softmax sample of agent j's *target* policy, for Box actions (TD3 proper)
  clip(μ'_j(O'_j) + clip(N(0, σ'), −c, c), −1, 1) (``target_noise``, ``target_noise_clip``);
* every ``policy_delay``-th update also the policies: for each agent i, its action is
  replaced by its policy's — a straight-through Gumbel-softmax sample (Discrete) or μ_i
  itself (Box) — all other agents keep the replayed actions (MADDPG's per-agent
  gradient), loss −mean_i Q1_i + reg · mean(raw²) (raw: the candidate blocks' outputs
  before softmax / tanh); then Polyak-averaged targets (τ).

Critic inputs carry an action as a vector: one-hot (Discrete) or the action in [-1, 1]^D.

Few-shot (paper V): `set_trainable_agents(ids)` sets ``requires_grad`` so that only those
agents' own parameters (ID embeddings, selectors) train; the shared layers and every other
agent stay bitwise unchanged, their Adam state included (no gradient → no step), and their
Polyak targets stay put too. `set_trainable_agents(None)` trains everything again.

Gradients: the critic loss is differentiated w.r.t. critic parameters only and the actor
loss w.r.t. policy parameters only (`torch.autograd.grad`), so no `.grad` is ever left on a
parameter that should not move, and an optimizer whose parameters got no gradient does
not step (Adam skips parameters whose grad is None; its moments stay put).
"""

from __future__ import annotations

import torch
from ray.rllib.core.learner.learner import Learner
from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.core.rl_module.apis import TargetNetworkAPI
from ray.rllib.utils.annotations import override
from torch.nn import functional as F

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roma_learner import (
    ACTOR_LOSS_KEY,
    CRITIC_LOSS_KEY,
    Q_MEAN_KEY,
    TARGET_MEAN_KEY,
    RoMALearner,
)
from rllib_roma.algorithms.roma.torch import learner_sync

NETWORKS = ("policy", "critic")
#: The learner state's entry of each learning agent's updates in a few-shot phase.
PHASE_UPDATES = "few_shot_phase_updates"
#: The learner state's entry of each learning agent's trust-region centre.
TRUST_CENTRES = "few_shot_trust_centres"
#: ... each learning agent's kept (best checked) own parameters and its lr factor.
KEPT = "few_shot_kept"
BACKOFF = "few_shot_lr_backoff"


class RoMATorchLearner(RoMALearner, TorchLearner):
    #: Slots of the agents that learn in a few-shot phase (None: not in one).
    _few_shot_slots: torch.Tensor | None = None
    #: The phase's lr for its learning agents (None: their normal rates) and each one's
    #: learner updates in the phase so far (``few_shot_lr_warmup_updates``; checkpointed).
    _phase_lr: float | None = None
    _phase_updates: dict[str, int] | None = None
    #: ``few_shot_trust_radius``: each learning agent's own parameters as it started
    #: learning, {agent: {parameter name: tensor}} (checkpointed).
    _trust_centres: dict[str, dict[str, torch.Tensor]] | None = None
    #: ``few_shot_check_episodes``: each learning agent's own parameters at its best check
    #: and the factor its phase lr was cut to by its restores (both checkpointed).
    _kept: dict[str, dict[str, torch.Tensor]] | None = None
    _backoff: dict[str, float] | None = None

    # ------------------------------------------------------------------ several learners
    @override(TorchLearner)
    def _make_modules_ddp_if_necessary(self) -> None:
        """No DDP wrapper (see `learner_sync.py`): the first learner's weights instead."""
        self.share_first_learners_weights()

    @override(TorchLearner)
    def _uncompiled_update(self, batch, **kwargs):
        """`TorchLearner._uncompiled_update` (ray 2.60) without its DDP ``no_sync``
        contexts, which need DDP-wrapped modules (there are none: `learner_sync.py`)."""
        self._compute_off_policyness(batch)
        fwd_out = self.module.forward_train(batch)
        loss_per_module = self.compute_losses(fwd_out=fwd_out, batch=batch)
        gradients = self.compute_gradients(loss_per_module)
        self.apply_gradients(self.postprocess_gradients(gradients))
        return fwd_out, loss_per_module, {}

    #: Bytes this learner took part in broadcasting (`learner_sync`; 0 with one learner).
    bytes_broadcast: int = 0

    @override(RoMALearner)
    def share_first_learners_weights(self) -> None:
        self.bytes_broadcast += learner_sync.broadcast_modules(
            self.module[m] for m in self.module.keys())

    @override(TorchLearner)
    def add_module(self, *, module_id, module_spec, config_overrides=None,
                   new_should_module_be_updated=None):
        """`Learner.add_module` and the device, as `TorchLearner.add_module` does (ray 2.60)
        but without its DDP wrapper (`learner_sync.py`; its compile branches are moot:
        RoMA refuses ``torch_compile_learner``); the new module starts from the first
        learner's weights."""
        spec = Learner.add_module(self, module_id=module_id, module_spec=module_spec,
                                  config_overrides=config_overrides,
                                  new_should_module_be_updated=new_should_module_be_updated)
        self._module[module_id].to(self._device)
        self.bytes_broadcast += learner_sync.broadcast_modules([self._module[module_id]])
        self._log_trainable_parameters()
        return spec

    # ------------------------------------------------------------------ optimizers
    @override(Learner)
    def configure_optimizers_for_module(self, module_id, config=None):
        """Two optimizers per module, "policy" and "critic": each parameter in exactly one."""
        config = config or self.config
        module = self.module[module_id]
        groups = {n: module.own_parameters(n) for n in NETWORKS}
        for name, params in groups.items():
            if not params:
                continue
            lr = self._network_lr(name, config)
            if module_id == SHARED_MODULE_ID:
                self.register_optimizer(module_id=module_id, optimizer_name=name,
                                        optimizer=torch.optim.Adam(params, lr=lr),
                                        params=params, lr_or_lr_schedule=lr)
                continue
            # Agent modules: selectors may learn faster (`selector_lr`); each group keeps
            # its rate as "base_lr". No RLlib lr schedule: `after_gradient_based_update`
            # would reset the rate every update (`Learner.after_gradient_based_update`,
            # ray 2.60), and a few-shot phase sets its own (`set_trainable_agents`).
            selectors = [p for n, p in module.named_parameters()
                         if n.endswith("_selector") and any(p is q for q in params)]
            others = [p for p in params if not any(p is q for q in selectors)]
            sel_lr = config.selector_lr if config.selector_lr is not None else lr
            param_groups = [{"params": ps, "lr": r, "base_lr": r}
                            for ps, r in ((others, lr), (selectors, sel_lr)) if ps]
            self.register_optimizer(module_id=module_id, optimizer_name=name,
                                    optimizer=torch.optim.Adam(param_groups), params=params)

    @staticmethod
    def _network_lr(network: str, config) -> float:
        """The base rate of a network's optimizer (`selector_lr` may raise selectors')."""
        return config.actor_lr if network == "policy" else config.critic_lr

    def _optimizer_params(self, module_id, network: str | None = None):
        """(ref, param) held by ``module_id``'s optimizers (only ``network``'s if given)."""
        for name, optimizer in self.get_optimizers_for_module(module_id):
            if network is None or name == network:
                for group in optimizer.param_groups:
                    for p in group["params"]:
                        yield self.get_param_ref(p), p

    def _named_optimizer_params(self, module_id):
        """(parameter name in its module, param) held by ``module_id``'s optimizers."""
        names = {id(p): n for n, p in self.module[module_id].named_parameters()}
        return [(names[id(p)], p) for _, p in self._optimizer_params(module_id)]

    def trainable_parameters(self, network: str):
        """(ref, param) of every parameter of ``network`` that may move now."""
        return [(ref, p) for module_id in self.module.keys()
                for ref, p in self._optimizer_params(module_id, network) if p.requires_grad]

    # ------------------------------------------------------------------ few-shot
    def set_trainable_agents(self, agent_ids=None, lr: float | None = None) -> bool:
        """Only the own parameters of ``agent_ids`` train (few-shot); None: everything.

        Acts on ``requires_grad`` of exactly the parameters the optimizers hold (targets
        are never trainable), which `trainable_parameters` then filters on. ``lr``: the
        learning rate of those agents' optimizers meanwhile (None: ``actor_lr`` /
        ``critic_lr``); every other agent module gets its normal rates back. Returns whether
        a hidden embedding was shown or revealed (`hide_embeddings`).
        """
        allowed = None if agent_ids is None else set(agent_ids)
        slot_index = self.module.cfg["slot_index"]
        self._few_shot_slots = None if allowed is None else torch.tensor(
            sorted(slot_index[a] for a in allowed), dtype=torch.long)
        for module_id in self.module.keys():
            for name, p in self._named_optimizer_params(module_id):
                p.requires_grad_(allowed is None or self.trains_in_phase(
                    module_id, name, allowed))
        # An agent that stays in the learning set keeps its update count (a restore
        # applies the same set again); one that starts learning counts from 0.
        counts = self._phase_updates or {}
        self._phase_lr = lr if allowed is not None else None
        self._phase_updates = {a: counts.get(a, 0) for a in sorted(allowed or ())}
        # Kept parameters and lr cuts (`keep_or_restore`) go with the learning set too.
        self._kept = {a: p for a, p in (self._kept or {}).items() if a in (allowed or ())}
        self._backoff = {a: f for a, f in (self._backoff or {}).items()
                         if a in (allowed or ())}
        self._set_agent_rates()
        self._bounded_agents = allowed if self.config.newcomer_embedding_bound != "none" \
            else None
        self.bound_embeddings()
        self._set_trust_centres(allowed)
        return self.hide_embeddings(allowed)

    @torch.no_grad()
    def keep_or_restore(self, keep=(), restore=()) -> None:
        """``few_shot_check_episodes``: each agent in ``keep`` keeps its own parameters as
        they are now (online and target; its best check); each in ``restore`` gets back
        the ones it kept, a fresh Adam state for them (the moments that walked it away
        would walk it there again) and its phase lr times
        ``few_shot_restore_lr_factor``."""
        self._kept = self._kept or {}
        self._backoff = self._backoff or {}
        for agent in keep:
            self._kept[agent] = self._own_parameters(agent)
        for agent in restore:
            if agent not in self._kept:
                raise RuntimeError(f"{agent} has no kept parameters to restore")
            params = dict(self.module[agent].unwrapped().named_parameters())
            for name, kept in self._kept[agent].items():
                params[name].copy_(kept)
            for _, optimizer in self.get_optimizers_for_module(agent):
                for p in params.values():
                    optimizer.state.pop(p, None)
            self._backoff[agent] = self._backoff.get(agent, 1.0) * \
                self.config.few_shot_restore_lr_factor
        if restore:
            self._set_agent_rates()
            self.bound_embeddings()           # what is put back obeys the phase's bounds
            self.keep_in_trust_region()

    @torch.no_grad()
    def _set_trust_centres(self, learning: set | None) -> None:
        """Each agent that starts learning now is centred where it stands (after its start
        search); one that stays in the learning set keeps its centre (a restore applies
        the same set again)."""
        if self.config.few_shot_trust_radius is None or not learning:
            self._trust_centres = None
            return
        old = self._trust_centres or {}
        self._trust_centres = {
            a: old.get(a) or self._own_parameters(a) for a in sorted(learning)}

    def _own_parameters(self, agent: str) -> dict[str, torch.Tensor]:
        """A copy of every parameter of ``agent``'s module (online and target)."""
        return {n: p.detach().clone() for n, p in
                self.module[agent].unwrapped().named_parameters()}

    @torch.no_grad()
    def keep_in_trust_region(self) -> None:
        """``few_shot_trust_radius``: every own parameter of a learning agent (ID
        embeddings, selector logits; online and target) := clamped into its centre ±
        the radius, per coordinate: the phase refines the start its search found and
        cannot walk it away (Adam steps each coordinate by about the lr)."""
        radius = self.config.few_shot_trust_radius
        if not self._trust_centres or radius is None:
            return
        for agent, centre in self._trust_centres.items():
            for name, p in self.module[agent].unwrapped().named_parameters():
                c = centre.get(name)
                if c is not None:
                    p.copy_(torch.clamp(p, c - radius, c + radius))

    def _set_agent_rates(self) -> None:
        """Every agent module's optimizer rates: the phase's lr for its learning agents,
        warmed up over their first ``few_shot_lr_warmup_updates`` updates and halved every
        ``few_shot_lr_half_life_updates``; the normal ("base_lr") rates for every other
        agent."""
        warmup = self.config.few_shot_lr_warmup_updates
        half_life = self.config.few_shot_lr_half_life_updates
        updates = self._phase_updates or {}
        for module_id in self.module.keys():
            if module_id == SHARED_MODULE_ID:
                continue
            rate = None
            if self._phase_lr is not None and module_id in updates:
                u = updates[module_id]
                rate = self._phase_lr * (min(1.0, (u + 1) / warmup) if warmup else 1.0) \
                    * (0.5 ** (u / half_life) if half_life else 1.0) \
                    * (self._backoff or {}).get(module_id, 1.0)
            for _, optimizer in self.get_optimizers_for_module(module_id):
                for group in optimizer.param_groups:
                    group["lr"] = group["base_lr"] if rate is None else rate

    def _count_phase_update(self) -> None:
        """One more learner update for every learning agent; their warm-up and decay
        move on."""
        if not self._phase_updates:
            return
        moving = self._phase_lr is not None and (
            self.config.few_shot_lr_half_life_updates > 0 or any(
                n + 1 < self.config.few_shot_lr_warmup_updates
                for n in self._phase_updates.values()))
        self._phase_updates = {a: n + 1 for a, n in self._phase_updates.items()}
        if moving:
            self._set_agent_rates()

    @override(TorchLearner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        """RLlib's, plus each learning agent's updates in the phase (its warm-up)."""
        state = super().get_state(components, not_components=not_components, **kwargs)
        if self._check_component(PHASE_UPDATES, components, not_components):
            state[PHASE_UPDATES] = dict(self._phase_updates or {})
        if self._check_component(TRUST_CENTRES, components, not_components):
            state[TRUST_CENTRES] = _to_numpy(self._trust_centres)
        if self._check_component(KEPT, components, not_components):
            state[KEPT] = _to_numpy(self._kept)
            state[BACKOFF] = dict(self._backoff or {})
        return state

    @override(TorchLearner)
    def set_state(self, state) -> None:
        super().set_state(state)
        if PHASE_UPDATES in state:
            self._phase_updates = dict(state[PHASE_UPDATES])
        if state.get(TRUST_CENTRES):
            self._trust_centres = _to_tensors(state[TRUST_CENTRES], self._device)
        if KEPT in state:
            self._kept = _to_tensors(state[KEPT], self._device)
            self._backoff = dict(state.get(BACKOFF) or {})
            self._set_agent_rates()

    @torch.no_grad()
    def bound_embeddings(self) -> None:
        """``newcomer_embedding_bound="old_agents_range"``, in a few-shot phase: each
        learning agent's ID embeddings (online and target) := clamped into the
        per-dimension [min, max] of the other agents' — every such embedding is a token
        embedding in the frozen agents' inputs, so they never get one from outside the
        range they were trained with. A no-op otherwise."""
        learning = getattr(self, "_bounded_agents", None)
        if not learning:
            return
        agents = {m: self.module[m].unwrapped() for m in self.module.keys()
                  if m != SHARED_MODULE_ID}
        for name in ("policy_embedding", "critic_embedding"):
            old = [getattr(m, name) for a, m in agents.items()
                   if a not in learning and hasattr(m, name)]
            if not old:
                continue
            lo, hi = torch.stack(old).aminmax(dim=0)
            for a in learning & agents.keys():
                if hasattr(agents[a], name):
                    getattr(agents[a], name).clamp_(lo, hi)
                    agents[a].target[name].clamp_(lo, hi)

    @torch.no_grad()
    def hide_embeddings(self, learning: set | None) -> bool:
        """``hide_newcomer_embedding``: each agent that learns in a few-shot phase shows
        the others its policy ID embedding as it is when it starts learning (kept while it
        stays in the learning set, e.g. across a restore); every other agent, and all once
        the phase ends, show their own; with ``reveal_newcomer_embedding=False`` one that
        is hidden stays hidden for good. A no-op without the setting (nothing hidden).
        Returns whether what any agent shows changed (the runners must get it now)."""
        hide = set(learning or ()) if self.config.hides_newcomer_embedding else set()
        changed = False
        for module_id in self.module.keys():
            m = self.module[module_id].unwrapped()
            if module_id == SHARED_MODULE_ID or not hasattr(m, "policy_embedding_hidden"):
                continue
            if not self.config.reveal_newcomer_embedding and bool(m.policy_embedding_hidden):
                continue
            if bool(m.policy_embedding_hidden) == (module_id in hide):
                continue
            if module_id in hide:
                m.policy_embedding_shown.copy_(m.policy_embedding)
            changed = True
            m.policy_embedding_hidden.fill_(module_id in hide)
        return changed

    def trains_in_phase(self, module_id: str, parameter_name: str, learning: set) -> bool:
        """Whether a parameter trains during a few-shot phase in which the ``learning``
        agents adapt. RoMA: exactly their own parameters (ID embeddings, selectors)."""
        return module_id in learning

    def start_join(self, agent_ids, reference_ids) -> None:
        """New agents' modules were just built: set their start (RoMA: the mean of the
        ``reference_ids`` agents' own parameters, `init_agent_modules`)."""
        self.init_agent_modules(agent_ids, reference_ids)

    def frozen_module_ids(self) -> list[str]:
        """Modules none of whose parameters may train now."""
        return [mid for mid in self.module.keys()
                if not any(p.requires_grad for _, p in self._optimizer_params(mid))]

    @torch.no_grad()
    def identity_signatures(self, candidates, observer: str, tokens, mask) -> dict:
        """Each candidate's behaviour as one vector: its policy's action probabilities
        (Box: actions) when ``observer`` wears the candidate's own parameters, on the same
        observations of ``observer`` (N, T, F tokens, (N, T) mask). ``observer``'s own
        parameters are restored bitwise afterwards. For label-free option clusters
        (`identity_clusters.py`)."""
        m = self.module
        own = dict(m[observer].named_parameters())
        saved = {n: p.clone() for n, p in own.items()}
        device = next(m.shared.parameters()).device
        tok = torch.as_tensor(tokens, dtype=torch.float32, device=device)
        msk = torch.as_tensor(mask, device=device) > 0.5
        slot = torch.full((len(tok),), m.slot_of(observer), dtype=torch.long, device=device)
        out = {}
        try:
            for candidate in candidates:
                theirs = dict(m[candidate].named_parameters())
                for n, p in own.items():
                    p.copy_(theirs[n])
                act = m.policy_actions(tok, msk, slot) if m.cfg.get("continuous", False) \
                    else m.policy_logits(tok, msk, slot).exp()
                out[candidate] = act.double().cpu().numpy().ravel()
        finally:
            for n, p in own.items():
                p.copy_(saved[n])
        return out

    @torch.no_grad()
    def init_agent_modules(self, agent_ids, reference_ids) -> None:
        """New agents' own parameters (online and target) := the mean of the
        ``reference_ids`` agents' (the caller picks them: all agents, or teammates).
        No reference: left as built (embedding ~ N(0, 1), selectors 0 = uniform mix)."""
        refs = [self.module[r] for r in reference_ids]
        if not refs:
            return
        for aid in agent_ids:
            for name, p in self.module[aid].named_parameters():
                p.copy_(torch.stack([dict(r.named_parameters())[name] for r in refs]).mean(0))

    # ------------------------------------------------------------------ losses
    def _critic_pass(self, b) -> dict:
        """The critics on a joint batch: TD targets, both twins' Q, the critic loss, and
        the inputs the actor loss reuses."""
        m = self.module
        slot = self._present_slots(b["agent_slot"].long())
        valid = slot >= 0
        tok, msk = b["obs_tokens"].float(), b["obs_mask"].bool()
        token_slot = b["token_slot"].long()
        action_vecs = self.action_vectors(b["actions"])
        y = self.td_targets(b, slot)
        u, tab = m.critic_inputs(tok, msk, token_slot, slot, valid, action_vecs)
        qs = [self._q(twin, u, tab, slot, valid, action_vecs) for twin in range(2)]
        loss = sum(((q - y)[valid] ** 2).mean() for q in qs)
        return {"slot": slot, "valid": valid, "tok": tok, "msk": msk,
                "token_slot": token_slot, "action_vecs": action_vecs, "y": y, "u": u, "tab": tab,
                "qs": qs, "loss": loss}

    @override(Learner)
    def compute_losses(self, *, fwd_out, batch, **kwargs):
        b = batch[SHARED_MODULE_ID]
        cfg = self.config
        shared = self.module.shared
        c = self._critic_pass(b)
        critic_loss, qs, y, valid = c["loss"], c["qs"], c["y"], c["valid"]

        # ---- policies, every policy_delay-th critic update
        self._actor_step = int(shared.critic_update_count.item() + 1) % cfg.policy_delay == 0
        actor_loss = None
        if self._actor_step:
            actor_loss = self._actor_loss(c["tok"], c["msk"], c["token_slot"], c["slot"],
                                          valid, c["action_vecs"], c["u"].detach(), c["tab"])

        self._loss_parts = {"critic": critic_loss, "policy": actor_loss}
        self.metrics.log_value((SHARED_MODULE_ID, CRITIC_LOSS_KEY), critic_loss.detach(),
                               window=1)
        self.metrics.log_value((SHARED_MODULE_ID, Q_MEAN_KEY), qs[0][valid].mean().detach(),
                               window=1)
        self.metrics.log_value((SHARED_MODULE_ID, TARGET_MEAN_KEY), y[valid].mean(), window=1)
        if actor_loss is not None:
            self.metrics.log_value((SHARED_MODULE_ID, ACTOR_LOSS_KEY), actor_loss.detach(),
                                   window=1)
        total = critic_loss + (actor_loss if actor_loss is not None else 0.0)
        return {SHARED_MODULE_ID: total}

    def action_vectors(self, actions):
        """Replayed actions as critic inputs, (B, A, width): one-hot (Discrete; an empty
        column's -1 reads as action 0, masked later) or the Box actions themselves."""
        if self.module.cfg.get("continuous", False):
            return actions.float()
        return F.one_hot(actions.long().clamp_min(0), self.module.cfg["num_actions"]).float()

    def smoothed_target_actions(self, tokens, mask, slot, token_slot):
        """a' of TD3's target policy smoothing, one row per observer (see the top)."""
        m, cfg = self.module, self.config
        if m.cfg.get("continuous", False):
            mu = m.policy_actions(tokens, mask, slot, token_slot=token_slot, target=True)
            noise = (cfg.target_noise * torch.randn_like(mu)).clamp(
                -cfg.target_noise_clip, cfg.target_noise_clip)
            return (mu + noise).clamp(-1.0, 1.0)
        logits = m.policy_logits(tokens, mask, slot, token_slot=token_slot, target=True)
        return F.gumbel_softmax(logits, tau=cfg.gumbel_temperature, hard=True)

    @torch.no_grad()
    def td_targets(self, b, slot=None):
        """y_i = r_i + γ · min_twin Q'_i(O', a') for agents still present after the step
        (a'_j: `smoothed_target_actions`), y_i = r_i otherwise.
        ``slot``: the batch's agent slots after `_present_slots` (computed if not given)."""
        m, cfg = self.module, self.config
        if slot is None:
            slot = self._present_slots(b["agent_slot"].long())
        valid = slot >= 0
        ntok, nmsk = b["next_tokens"].float(), b["next_mask"].bool()
        token_slot = b["token_slot"].long()
        rewards = self._rewards(b["rewards"].float(), slot, valid)
        next_valid = valid & b["next_present"].bool()
        bootstrap = next_valid & ~b["terminated"].bool()
        a_next = torch.zeros(*slot.shape, m.cfg["num_actions"], device=ntok.device)
        flat = next_valid.nonzero(as_tuple=True)
        if len(flat[0]):
            a_next[flat] = self.smoothed_target_actions(ntok[flat], nmsk[flat], slot[flat],
                                                        token_slot[0])
        u_next, tab_next = m.critic_inputs(ntok, nmsk, token_slot, slot, next_valid, a_next,
                                           target=True)
        q_next = torch.stack([self._q(twin, u_next, tab_next, slot, next_valid, a_next,
                                      target=True) for twin in range(2)]).min(0)[0]
        return rewards + cfg.gamma * torch.where(bootstrap, q_next, torch.zeros_like(q_next))

    def _present_slots(self, slot):
        """Replay columns of agents whose module was removed (`remove_module` after a long
        absence) read as empty: their rows stay usable, with that agent masked out."""
        has = self.module.slot_has_module().to(slot.device)
        return torch.where(has[slot.clamp_min(0)] & (slot >= 0), slot, torch.full_like(slot, -1))

    def _q(self, twin, u, tab, slot, present, action_vecs, target=False):
        m = self.module
        x = m.critic_action_inputs(twin, u, action_vecs, slot, tab, target=target)
        return m.critic_values(twin, x, present, slot, tab, target=target)

    def _actor_loss(self, tok, msk, token_slot, slot, valid, action_vecs, u, tab):
        """u: the critic's features of (O, replayed a), detached; tab: its per-slot tables.

        The agents whose policy terms count: every present agent, or in a few-shot phase
        only the learning ones (``few_shot_actor_loss="own"``). MADDPG moves agent i's own
        parameters with its own Q_i; with all terms (``"all"``, v0.3), a newcomer's
        embedding (a token embedding in everyone's observation) is also pushed to steer
        the *frozen* old agents' policies toward what the frozen critic rates high.
        """
        m, cfg = self.module, self.config
        acting = self.acting_agents(slot, valid)
        if not acting.any():
            return None
        tab = {k: _detached(v) for k, v in tab.items()}       # critic weights stay out
        flat = acting.nonzero(as_tuple=True)
        if m.cfg.get("continuous", False):
            a_pi, raw = m.policy_actions(tok[flat], msk[flat], slot[flat],
                                         token_slot=token_slot[0], with_raw=True)
        else:
            logits, raw = m.policy_logits(tok[flat], msk[flat], slot[flat],
                                          token_slot=token_slot[0], with_raw=True)
            a_pi = F.gumbel_softmax(logits, tau=cfg.gumbel_temperature, hard=True)  # ST
        actions_pi = action_vecs.index_put(flat, a_pi)             # the others as replayed
        with torch.no_grad():
            x_replay = m.critic_action_inputs(0, u, action_vecs, slot, tab)
        # Only the acting agents' features change: u_pi is computed for them alone.
        u_pi, _ = m.critic_inputs(tok, msk, token_slot, slot, acting, actions_pi, tab=tab)
        x_pi = m.critic_action_inputs(0, u_pi, actions_pi, slot, tab)
        # Q_i with agent i acting by its policy and every other agent as replayed, for all
        # i in one pass (O(A²) per row; `CriticNet.own_features`).
        q_own = m.critic_own_values(0, x_pi, x_replay, valid, slot, tab)       # (B, A)
        # MADDPG's regularizer on the raw network outputs (not on the mixture's log-probs,
        # which would pull every policy toward uniform).
        return -q_own[acting].mean() + cfg.policy_regularization * (raw ** 2).mean()

    def acting_agents(self, slot, valid):
        """(B, A) bool: the agents whose policy terms the actor loss counts — every present
        agent, or in a few-shot phase with ``few_shot_actor_loss="own"`` only the
        learning ones."""
        if self._few_shot_slots is None or self.config.few_shot_actor_loss != "own":
            return valid
        return valid & torch.isin(slot, self._few_shot_slots.to(slot.device))

    def _rewards(self, rewards, slot, valid):
        """``reward_mode``: each agent's own reward, its team's mean, or the global mean."""
        mode = self.config.reward_mode
        r = torch.where(valid, rewards, torch.zeros_like(rewards))
        if mode == "own":
            return r
        if mode == "global":
            mean = r.sum(1, keepdim=True) / valid.sum(1, keepdim=True).clamp_min(1)
            return mean.expand_as(r)
        types = torch.tensor(self.module.cfg["slot_types"], device=r.device)[slot.clamp_min(0)]
        onehot = F.one_hot(types, len(self.module.cfg["agent_types"])).float() \
            * valid.unsqueeze(-1)
        team_sum = (onehot * r.unsqueeze(-1)).sum(1)                      # (B, n_types)
        team_mean = team_sum / onehot.sum(1).clamp_min(1)
        return (onehot * team_mean.unsqueeze(1)).sum(-1)

    # ------------------------------------------------------------------ gradients
    @override(TorchLearner)
    def compute_gradients(self, loss_per_module, **kwargs):
        for module_id in self.module.keys():
            for _, optimizer in self.get_optimizers_for_module(module_id):
                optimizer.zero_grad(set_to_none=True)
        grads = {}
        for network, loss in self._loss_parts.items():
            params = self.trainable_parameters(network) if loss is not None else []
            if not params or not loss.requires_grad:
                continue
            gs = torch.autograd.grad(loss, [p for _, p in params], allow_unused=True)
            grads.update({ref: g for (ref, _), g in zip(params, gs, strict=True)
                          if g is not None})
        if learner_sync.world_size() > 1:          # every network: the same set everywhere
            grads = learner_sync.all_reduce_gradients(self._named_trainable(), grads)
        return grads

    def _named_trainable(self):
        """((module id, parameter name), param) of every parameter that may move now, named
        alike on every learner (the order of `learner_sync.all_reduce_gradients`)."""
        return [((module_id, name), p) for module_id in self.module.keys()
                for name, p in self._named_optimizer_params(module_id) if p.requires_grad]

    # ------------------------------------------------------------------ targets
    @override(Learner)
    def after_gradient_based_update(self, *, timesteps):
        super().after_gradient_based_update(timesteps=timesteps)
        shared = self.module.shared
        shared.critic_update_count += 1
        if getattr(self, "_actor_step", False):
            self.update_targets(self.config.tau)
        self._count_phase_update()
        self.bound_embeddings()
        self.keep_in_trust_region()

    @torch.no_grad()
    def update_targets(self, tau: float) -> None:
        """Polyak: target ← (1 − τ)·target + τ·online, over every module's
        `TargetNetworkAPI.get_target_network_pairs`; targets of frozen (few-shot)
        parameters stay as they are. (RLlib's `update_target_network` averages the whole
        state dict (ray 2.60), which would pull a frozen parameter's target toward it during
        a few-shot phase.)"""
        for module_id in self.module.keys():
            module = self.module[module_id].unwrapped()
            if not isinstance(module, TargetNetworkAPI) or module.inference_only:
                continue
            for online, target in module.get_target_network_pairs():
                for p, t in zip(online.parameters(), target.parameters(), strict=True):
                    if p.requires_grad:
                        t.lerp_(p, tau)


def _to_numpy(per_agent) -> dict:
    """{agent: {parameter name: tensor}} as numpy, for the learner's state."""
    return {a: {n: t.cpu().numpy() for n, t in c.items()} for a, c in (per_agent or {}).items()}


def _to_tensors(per_agent, device) -> dict:
    return {a: {n: torch.as_tensor(t, device=device) for n, t in c.items()}
            for a, c in per_agent.items()}


def _detached(value):
    if isinstance(value, torch.Tensor):
        return value.detach()
    if isinstance(value, (list, tuple)):
        return type(value)(_detached(v) for v in value)
    return value
