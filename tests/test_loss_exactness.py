"""The optimised losses equal plain reference implementations kept here (issue 9).

The learner computes the actor loss's Q_i (agent i acting by its policy, every other agent
as replayed) for all i in one O(A²) pass (`CriticNet.own_features`). The reference below
is the direct version: A copies of the joint input, copy i with agent i's action replaced,
the full critic on each, row i kept. Both see the same Gumbel noise (same seed, same draw
order); losses and every gradient must agree to 1e-5, on a batch with absent agents, an
agent that joined (absent in the first rows) and one that left (absent in the last rows).
"""

import numpy as np
import pytest
import torch
from roma_helpers import TINY, local_learner
from torch.nn import functional as F

from rllib_roma import SHARED_MODULE_ID, RoMAConfig


@pytest.fixture(scope="module")
def learner_and_batch(ray_session):
    cfg = (RoMAConfig().environment("finding_home",
                                    env_config={"num_green": 2, "num_red": 2, "capacity": 3})
           .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
           .training(num_steps_sampled_before_learning_starts=10_000, **TINY)
           .debugging(seed=0))
    algo = cfg.build_algo()
    try:
        while len(algo.replay) < 64:
            algo.train()
        b = algo.replay.sample(16)
        slot = b["agent_slot"]
        assert (slot >= 0).all()                  # 2g2r: all four present everywhere
        joined, left = 1, 3                       # columns: green_1 joined, red_1 left
        slot[:5, joined] = -1                     # not there yet in the first rows
        slot[-5:, left] = -1                      # gone in the last rows
        b["next_present"][-6, left] = False       # its last step
        batch = {k: torch.as_tensor(v) for k, v in b.items()}
        yield local_learner(algo), batch
    finally:
        algo.stop()


def reference_actor_loss(learner, c, acting):
    """MADDPG's actor loss the direct way: A replicas of every row; the ``acting``
    agents' terms count."""
    m, cfg = learner.module, learner.config
    slot, valid, onehot, tok, msk = c["slot"], c["valid"], c["action_vecs"], c["tok"], c["msk"]
    token_slot = c["token_slot"]
    B, A = slot.shape
    tab = {k: (v.detach() if isinstance(v, torch.Tensor) else v) for k, v in c["tab"].items()}
    flat = acting.nonzero(as_tuple=True)
    logits, raw = m.policy_logits(tok[flat], msk[flat], slot[flat],
                                  token_slot=token_slot[0], with_raw=True)
    a_pi = F.gumbel_softmax(logits, tau=cfg.gumbel_temperature, hard=True)
    actions_pi = onehot.index_put(flat, a_pi)
    u = c["u"].detach()
    x_replay = m.critic_action_inputs(0, u, onehot, slot, tab).detach()
    u_pi, _ = m.critic_inputs(tok, msk, token_slot, slot, valid, actions_pi, tab=tab)
    x_pi = m.critic_action_inputs(0, u_pi, actions_pi, slot, tab)
    q_own = torch.zeros(B, A)
    for i in range(A):
        x = x_replay.clone()
        x[:, i] = x_pi[:, i]
        q_own[:, i] = m.critic_values(0, x, valid, slot, tab)[:, i]
    return -q_own[acting].mean() + cfg.policy_regularization * (raw ** 2).mean()


def policy_grads(learner, loss):
    params = [p for _, p in learner.trainable_parameters("policy")]
    return torch.autograd.grad(loss, params, allow_unused=True)


@pytest.mark.parametrize("few_shot_slots", [None, [3]],
                         ids=["all agents", "few-shot: red_0 (slot 3) only"])
def test_actor_loss_and_gradients_equal_the_replica_reference(learner_and_batch,
                                                              few_shot_slots):
    learner, batch = learner_and_batch
    c = learner._critic_pass(batch)
    assert (~c["valid"]).any() and c["valid"].any()
    acting = c["valid"]
    if few_shot_slots is not None:
        acting = acting & torch.isin(c["slot"], torch.tensor(few_shot_slots))
        assert acting.any() and (acting != c["valid"]).any()
    learner._few_shot_slots = None if few_shot_slots is None else torch.tensor(few_shot_slots)
    try:
        torch.manual_seed(123)
        fast = learner._actor_loss(c["tok"], c["msk"], c["token_slot"], c["slot"],
                                   c["valid"], c["action_vecs"], c["u"].detach(), c["tab"])
    finally:
        learner._few_shot_slots = None
    fast_grads = policy_grads(learner, fast)
    torch.manual_seed(123)
    ref = reference_actor_loss(learner, c, acting)
    ref_grads = policy_grads(learner, ref)
    assert fast.item() == pytest.approx(ref.item(), abs=1e-5)
    assert sum(g is not None for g in ref_grads) > 0
    for f, r in zip(fast_grads, ref_grads, strict=True):
        assert (f is None) == (r is None)
        if r is not None:
            np.testing.assert_allclose(f.numpy(), r.numpy(), atol=1e-5, rtol=1e-4)


def test_own_features_equal_one_full_pass_per_agent(learner_and_batch):
    """The network-level identity, on random inputs with absent agents."""
    critic = learner_and_batch[0].module[SHARED_MODULE_ID].critics[0]
    torch.manual_seed(0)
    B, A, h = 6, 5, critic.with_action.out_features
    x_own, x_rest = torch.randn(B, A, h), torch.randn(B, A, h)
    present = torch.rand(B, A) > 0.3
    present[:, 0] = True
    fast = critic.own_features(x_own, x_rest, present)
    for i in range(A):
        x = x_rest.clone()
        x[:, i] = x_own[:, i]
        full = critic.features(x, present)[:, i]
        np.testing.assert_allclose(fast[:, i].detach().numpy(), full.detach().numpy(),
                                   atol=1e-5)


def test_single_query_attention_equals_torch_multihead_attention():
    from torch import nn

    from rllib_roma.algorithms.roma.torch.roma_networks import single_query_attention

    torch.manual_seed(0)
    att = nn.MultiheadAttention(8, 2, batch_first=True)
    tokens, query = torch.randn(7, 5, 8), torch.randn(7, 8)
    mask = torch.rand(7, 5) > 0.4
    mask[:, 2] = True
    expected, _ = att(query.unsqueeze(1), tokens, tokens, key_padding_mask=~mask,
                      need_weights=False)
    np.testing.assert_allclose(single_query_attention(att, query, tokens, mask).detach(),
                               expected.squeeze(1).detach(), atol=1e-6)


def test_critic_inputs_ignore_token_columns_nobody_sees(learner_and_batch):
    """Empty slots (up to the capacity) are dropped before the token MLP: extra columns of
    garbage that every observer has masked out change nothing."""
    learner, b = learner_and_batch
    m = learner.module
    c = learner._critic_pass(b)
    B, A, T, F_ = c["tok"].shape
    garbage = torch.randn(B, A, 3, F_) * 10
    tok = torch.cat([c["tok"], garbage], dim=2)
    msk = torch.cat([c["msk"], torch.zeros(B, A, 3, dtype=torch.bool)], dim=2)
    token_slot = torch.cat([c["token_slot"], torch.full((B, 3), -1)], dim=1)
    u, _ = m.critic_inputs(c["tok"], c["msk"], c["token_slot"], c["slot"], c["valid"],
                           c["action_vecs"])
    u_padded, _ = m.critic_inputs(tok, msk, token_slot, c["slot"], c["valid"], c["action_vecs"])
    np.testing.assert_allclose(u_padded.detach(), u.detach(), atol=1e-6)
