"""MAAC's soft actor-critic losses for discrete actions, on RoMA's joint batches
(MAAC paper eqs. 4–6; reference code `algorithms/attention_sac.py`).

Per update (every update steps both, MAAC's ``policy_delay=1``):

* critic: y_i = r_i + γ · (Q'_i(o', a'_{-i}, a'_i) − α log π'_i(a'_i | o'_i)) for agents
  still present after the step (a' sampled from the *target* policies, α = 1 /
  ``reward_scale``), y_i = r_i otherwise; loss mean_i (Q_i(o, a) − y_i)² + the attention
  regularizer (mean squared attention logits × ``attention_regularization``);
* policies: a_j ~ π_j for every agent (MAAC's update uses the current policies' samples
  for all agents), advantage A_i = Q_i(o, a_{-i}, a_i) − Σ_b π_i(b) Q_i(o, a_{-i}, b),
  loss mean_i log π_i(a_i) · (α log π_i(a_i) − A_i) (the bracket without gradient) +
  ``policy_regularization`` · mean(raw outputs²);
* then Polyak targets (τ).

Gradient clipping as MAAC: each agent's critic at ``critic_grad_clip`` (MAAC clips its
summed-over-agents critic at 10·N; this loss is the mean over agents, so 10), policies
at ``grad_clip``. Freezing, optimizers, targets and the transfer on a join are RoMA's
learner's and `transfer_on_join.py`.
"""

from __future__ import annotations

import torch
from ray.rllib.core.learner.learner import Learner
from ray.rllib.utils.annotations import override
from torch.nn import functional as F

from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.algorithms.roma.roma_learner import (
    ACTOR_LOSS_KEY,
    CRITIC_LOSS_KEY,
    Q_MEAN_KEY,
    TARGET_MEAN_KEY,
)
from rllib_roma.algorithms.roma.torch.roma_torch_learner import RoMATorchLearner
from rllib_roma.algorithms.transfer_on_join import TransferOnJoinLearner


class MAACTorchLearner(TransferOnJoinLearner, RoMATorchLearner):
    @override(Learner)
    def compute_losses(self, *, fwd_out, batch, **kwargs):
        b = batch[SHARED_MODULE_ID]
        m, cfg = self.module, self.config
        slot = self._present_slots(b["agent_slot"].long())
        valid = slot >= 0
        tok, msk = b["obs_tokens"].float(), b["obs_mask"].bool()
        token_slot = b["token_slot"].long()[0]
        onehot = F.one_hot(b["actions"].long().clamp_min(0), m.cfg["num_actions"]).float()

        y = self.td_targets(b, slot)
        q_all, scores, attended = m.critic_all_q(tok, msk, token_slot, slot, valid, onehot)
        q = (q_all * onehot).sum(-1)
        critic_loss = ((q - y)[valid] ** 2).mean() + \
            cfg.attention_regularization * _masked_mean(scores ** 2, attended)

        self._actor_step = int(m.shared.critic_update_count.item() + 1) % cfg.policy_delay == 0
        actor_loss = self._policy_loss(tok, msk, token_slot, slot, valid) \
            if self._actor_step else None
        self._loss_parts = {"critic": critic_loss, "policy": actor_loss}
        self.metrics.log_value((SHARED_MODULE_ID, CRITIC_LOSS_KEY), critic_loss.detach(),
                               window=1)
        self.metrics.log_value((SHARED_MODULE_ID, Q_MEAN_KEY), q[valid].mean().detach(),
                               window=1)
        self.metrics.log_value((SHARED_MODULE_ID, TARGET_MEAN_KEY), y[valid].mean(), window=1)
        if actor_loss is not None:
            self.metrics.log_value((SHARED_MODULE_ID, ACTOR_LOSS_KEY), actor_loss.detach(),
                                   window=1)
        return {SHARED_MODULE_ID: critic_loss + (actor_loss if actor_loss is not None else 0)}

    @torch.no_grad()
    def td_targets(self, b, slot=None):
        m, cfg = self.module, self.config
        if slot is None:
            slot = self._present_slots(b["agent_slot"].long())
        valid = slot >= 0
        ntok, nmsk = b["next_tokens"].float(), b["next_mask"].bool()
        token_slot = b["token_slot"].long()[0]
        rewards = self._rewards(b["rewards"].float(), slot, valid)
        next_valid = valid & b["next_present"].bool()
        bootstrap = next_valid & ~b["terminated"].bool()
        a_next = torch.zeros(*slot.shape, m.cfg["num_actions"], device=ntok.device)
        log_pi = torch.zeros(slot.shape, device=ntok.device)
        flat = next_valid.nonzero(as_tuple=True)
        if len(flat[0]):
            logits = m.policy_logits(ntok[flat], nmsk[flat], slot[flat], token_slot=token_slot,
                                     target=True)
            sampled = torch.distributions.Categorical(logits=logits).sample()
            a_next[flat] = F.one_hot(sampled, m.cfg["num_actions"]).float()
            log_pi[flat] = logits.gather(-1, sampled.unsqueeze(-1)).squeeze(-1)
        q_all, _, _ = m.critic_all_q(ntok, nmsk, token_slot, slot, next_valid, a_next,
                                     target=True)
        soft_value = (q_all * a_next).sum(-1) - log_pi / cfg.reward_scale
        return rewards + cfg.gamma * torch.where(bootstrap, soft_value,
                                                 torch.zeros_like(soft_value))

    def _policy_loss(self, tok, msk, token_slot, slot, valid):
        """MAAC's policy loss over the `acting_agents` (by default every present agent:
        the transfer trains every agent's new encoder)."""
        m, cfg = self.module, self.config
        acting = self.acting_agents(slot, valid)
        if not acting.any():
            return None
        flat = valid.nonzero(as_tuple=True)
        logits, raw = m.policy_logits(tok[flat], msk[flat], slot[flat], token_slot=token_slot,
                                      with_raw=True)
        with torch.no_grad():
            sampled = torch.distributions.Categorical(logits=logits).sample()
            actions = torch.zeros(*slot.shape, m.cfg["num_actions"], device=tok.device)
            actions[flat] = F.one_hot(sampled, m.cfg["num_actions"]).float()
            q_all, _, _ = m.critic_all_q(tok, msk, token_slot, slot, valid, actions)
            q_all = q_all[flat]
            probs = logits.exp()
            advantage = q_all.gather(-1, sampled.unsqueeze(-1)).squeeze(-1) - \
                (q_all * probs).sum(-1)
        log_pi = logits.gather(-1, sampled.unsqueeze(-1)).squeeze(-1)
        weight = (log_pi / cfg.reward_scale - advantage).detach()
        counts = acting[flat]
        return (log_pi * weight)[counts].mean() + \
            cfg.policy_regularization * (raw[counts] ** 2).mean()

    @override(Learner)
    def postprocess_gradients_for_module(self, *, module_id, config=None,
                                         module_gradients_dict):
        config = config or self.config
        out = {}
        for name, optimizer in self.get_optimizers_for_module(module_id):
            grads = self.filter_param_dict_for_optimizer(param_dict=module_gradients_dict,
                                                         optimizer=optimizer)
            clip = config.critic_grad_clip if name == "critic" else config.grad_clip
            if clip and grads:
                self._get_clip_function()(grads, grad_clip=clip, grad_clip_by="global_norm")
            out.update(grads)
        return out


def _masked_mean(x, mask):
    return x[mask].mean() if mask.any() else x.sum() * 0.0
