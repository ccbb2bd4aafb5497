"""The RoMA networks' structural properties (paper IV)."""

import pytest
import torch
from roma_helpers import TINY, all_q, build_module, joint_batch

from rllib_roma import SHARED_MODULE_ID


def _count(module):
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


@pytest.mark.parametrize("ensemble", [True, False])
def test_shared_parameter_count_does_not_depend_on_agents_or_capacity(ensemble):
    counts = set()
    for cfg in ({"num_green": 1, "num_red": 1}, {"num_green": 4, "num_red": 4},
                {"num_green": 2, "num_red": 2, "capacity": 16}):
        m, _ = build_module(env_config=cfg, ensemble_heads=ensemble, **TINY)
        counts.add(_count(m[SHARED_MODULE_ID]))
    assert len(counts) == 1


def test_a_new_agent_owns_exactly_two_embeddings_and_2k_selector_logits():
    m, _ = build_module(**TINY)
    d, K = TINY["embedding_dim"], 2                 # K = number of agent types
    assert _count(m["green_0"]) == 2 * d + 2 * K
    # ... and none of the shared weights: they are not the agent module's parameters.
    shared = {id(p) for p in m[SHARED_MODULE_ID].parameters()}
    assert not shared & {id(p) for p in m["green_0"].parameters()}
    no_emb, _ = build_module(use_id_embedding=False, **TINY)
    assert _count(no_emb["red_1"]) == 2 * K


def test_inference_only_module_has_no_critics_or_targets():
    m, _ = build_module(inference_only=True, **TINY)
    shared = m[SHARED_MODULE_ID]
    assert not hasattr(shared, "critics") and not hasattr(shared, "target_policy")
    assert not hasattr(m["green_0"], "critic_selector")
    # the trained parameters, and what the others see of the embedding (state, not trained)
    assert set(m["green_0"].state_dict()) == {"policy_embedding", "policy_selector",
                                              "policy_embedding_shown",
                                              "policy_embedding_hidden"}
    assert {n for n, _ in m["green_0"].named_parameters()} == {"policy_embedding",
                                                               "policy_selector"}


def test_permuting_agents_with_their_embeddings_permutes_the_outputs():
    m, probe = build_module(env_config={"num_green": 2, "num_red": 2}, **TINY)
    b = joint_batch(probe)
    q = all_q(m, b)
    perm = torch.tensor([2, 0, 3, 1])
    q_perm = all_q(m, b, slot=b["slot"][:, perm], tokens=b["tokens"][:, perm],
                   mask=b["mask"][:, perm], actions=b["actions"][:, perm])
    torch.testing.assert_close(q_perm, q[:, perm])
    # Policy: permuting token columns together with the slot they stand for.
    flat_tok, flat_mask = b["tokens"][:, 0], b["mask"][:, 0]
    self_slot = b["slot"][:, 0]
    logits = m.policy_logits(flat_tok, flat_mask, self_slot, token_slot=b["token_slot"][0])
    cols = torch.randperm(flat_tok.shape[1], generator=torch.Generator().manual_seed(0))
    logits_perm = m.policy_logits(flat_tok[:, cols], flat_mask[:, cols], self_slot,
                                  token_slot=b["token_slot"][0][cols])
    torch.testing.assert_close(logits_perm, logits)


@pytest.mark.parametrize("use_embedding", [True, False])
def test_swapping_two_agents_inputs_changes_a_third_agents_q_only_with_embeddings(
        use_embedding):
    m, probe = build_module(use_id_embedding=use_embedding, **TINY)
    b = joint_batch(probe)
    q = all_q(m, b)
    # Swap (O_2, a_2) and (O_3, a_3) but keep who is who (the slot ids) in place.
    swap = torch.tensor([0, 2, 1, 3])
    q_swapped = all_q(m, b, tokens=b["tokens"][:, swap], mask=b["mask"][:, swap],
                      actions=b["actions"][:, swap])
    change = (q_swapped[:, 0] - q[:, 0]).abs().max().item()
    if use_embedding:
        assert change > 1e-5
    else:
        assert change < 1e-6            # float rounding only: attention is a set function


def test_absent_agents_change_no_ones_output():
    m, probe = build_module(env_config={"num_green": 2, "num_red": 2}, **TINY)
    b = joint_batch(probe)
    # Critic: make column 3 absent, then fill it with garbage: others' Q unchanged.
    valid = b["slot"] >= 0
    valid[:, 3] = False
    q = all_q(m, b, valid=valid)
    garbage_tokens = b["tokens"].clone()
    garbage_tokens[:, 3] = torch.randn_like(garbage_tokens[:, 3]) * 10
    actions = b["actions"].clone()
    actions[:, 3] = (actions[:, 3] + 1) % 5
    q2 = all_q(m, b, tokens=garbage_tokens, actions=actions, valid=valid)
    torch.testing.assert_close(q2[:, :3], q[:, :3])
    # Policy: garbage in masked token columns changes nothing.
    tok, mask, self_slot = b["tokens"][:, 0], b["mask"][:, 0], b["slot"][:, 0]
    logits = m.policy_logits(tok, mask, self_slot)
    tok2 = tok.clone()
    tok2[~mask] = torch.randn_like(tok2[~mask]) * 10
    torch.testing.assert_close(m.policy_logits(tok2, mask, self_slot), logits)
    # ... and a masked-out present agent (mask 0 on its token) is really ignored.
    mask3 = mask.clone()
    mask3[:, b["slot"][0, 3]] = False
    tok3 = tok.clone()
    tok3[:, b["slot"][0, 3]] += 5.0
    torch.testing.assert_close(m.policy_logits(tok3, mask3, self_slot),
                               m.policy_logits(tok, mask3, self_slot))


def test_ensemble_mixture_is_a_probability_mixture():
    from rllib_roma.algorithms.roma.torch.roma_networks import mix_policy

    block_logits = torch.randn(5, 3, 4)
    w = torch.softmax(torch.randn(5, 3), -1)
    mixed = torch.softmax(mix_policy(block_logits, w), -1)
    expected = (w.unsqueeze(-1) * torch.softmax(block_logits, -1)).sum(1)
    torch.testing.assert_close(mixed, expected)


def test_bfloat16_token_encoders_stay_close_to_float32():
    """``token_encoder_dtype="bfloat16"``: same weights, same outputs up to bf16 rounding
    (the encoders' ops run under autocast; their outputs come back as float32)."""
    # float32 named: "auto" (the default) is bfloat16 itself on a CPU with native bf16.
    m32, probe = build_module(env_config={"num_green": 2, "num_red": 2},
                              token_encoder_dtype="float32")
    m16, _ = build_module(env_config={"num_green": 2, "num_red": 2},
                          token_encoder_dtype="bfloat16")
    m16.set_state(m32.get_state())
    b = joint_batch(probe)
    tok, mask, self_slot = b["tokens"][:, 0], b["mask"][:, 0], b["slot"][:, 0]
    l32, l16 = m32.policy_logits(tok, mask, self_slot), m16.policy_logits(tok, mask, self_slot)
    assert l16.dtype == torch.float32 and not torch.equal(l16, l32)     # really bf16 inside
    torch.testing.assert_close(l16, l32, atol=0.05, rtol=0.05)
    torch.testing.assert_close(all_q(m16, b), all_q(m32, b), atol=0.05, rtol=0.05)


def test_per_agent_heads_run_each_row_through_its_own_head_only():
    """`CandidateBlocks.apply_own` (MATD3Attention's per-agent heads): the values of every
    head on every row, kept at the row's own head, and no gradient to any other head."""
    from rllib_roma.algorithms.roma.torch.roma_networks import CandidateBlocks

    torch.manual_seed(0)
    heads = CandidateBlocks(5, 6, 8, 3)
    weights = (heads.w1, heads.b1, heads.w2, heads.b2)
    z = torch.randn(40, 6)
    own = torch.randint(0, 4, (40,))                         # head 4: no row
    out = CandidateBlocks.apply_own(weights, z, own)
    expected = CandidateBlocks.apply_weights(weights, z)[torch.arange(40), own]
    torch.testing.assert_close(out, expected)
    out[own == 2].sum().backward()
    assert heads.w1.grad[2].abs().sum() > 0
    assert all(heads.w1.grad[k].abs().sum() == 0 for k in (0, 1, 3, 4))
