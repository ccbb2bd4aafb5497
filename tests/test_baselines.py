"""The paper's baselines, MATD3Attention and MAAC: what they share and own, their transfer
on a join (paper VI.C.1), and short learning runs. The tests they share with RoMA are
parametrized over all three algorithms (test_roma_algorithm.py, test_dynamic_agents.py)."""

import numpy as np
import pytest
import torch
from roma_helpers import (
    TINY,
    config_class,
    local_learner,
    snapshot,
    train_until_learning,
    train_until_return,
)

from rllib_roma import SHARED_MODULE_ID

BASELINES = ("MATD3Attention", "MAAC")
FH = {"num_green": 1, "num_red": 1, "capacity": 3}
OLD, NEW = ["green_0", "red_0"], "green_1"


def config(algo, **dynamic):
    return (config_class(algo)().environment("finding_home", env_config=dict(FH))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(few_shot_episodes=8, **dynamic)
            .debugging(seed=0))


def encoder_of(module, name: str) -> bool:
    """Whether parameter ``name`` of an agent module belongs to one of its encoders
    (online or target copy)."""
    top = name.split(".")[0].removeprefix("target_")
    return top in module.ENCODERS


def moved(before, after):
    return {k for k in before if k in after and not torch.equal(before[k], after[k])}


@pytest.mark.parametrize("algo", BASELINES)
def test_what_is_shared_and_what_each_agent_owns(ray_session, algo):
    built = config(algo).build_algo()
    try:
        m = local_learner(built).module
        shared = dict(m[SHARED_MODULE_ID].named_parameters())
        # Shared: the attention layers (with their input/output projections); no token
        # encoder, no head. Each agent: its own encoders and heads, no ID embedding and
        # no selector.
        assert shared
        assert not any(part in n for n in shared
                       for part in ("token_mlp", "merge", "blocks", "head", "encoder.0"))
        for aid in OLD:
            names = [n for n, _ in m[aid].named_parameters()]
            assert any(encoder_of(m[aid], n) for n in names)
            assert any("head" in n for n in names)
            assert not any("embedding" in n or "selector" in n for n in names)
    finally:
        built.stop()


@pytest.mark.parametrize("algo", BASELINES)
def test_transfer_on_join_new_encoders_for_all_frozen_attention_and_old_heads(
        ray_session, algo):
    built = config(algo).build_algo()
    try:
        train_until_learning(built)
        lrn = local_learner(built)
        m = lrn.module
        p_before_join, _ = snapshot(lrn)
        assert built.add_agents("green") == [NEW]
        p0, o0 = snapshot(lrn)
        # Every agent's encoders were built anew (online and target equal), nothing else
        # of the old agents changed.
        for aid in OLD:
            changed_at_join = {n for (mid, n) in moved(p_before_join, p0) if mid == aid}
            encoders = {n for n in m[aid].state_dict() if encoder_of(m[aid], n)}
            assert changed_at_join == encoders
            for name in m[aid].ENCODERS:
                online, target = getattr(m[aid], name), getattr(m[aid], f"target_{name}")
                for a, b in zip(online.parameters(), target.parameters(), strict=True):
                    assert torch.equal(a, b)
        assert not moved({k: v for k, v in p_before_join.items() if k[0] == SHARED_MODULE_ID},
                         p0)
        # requires_grad: exactly the shared layers and the old agents' heads are frozen.
        for mid in m.keys():
            for n, p in m[mid].named_parameters():
                if n.startswith("target"):
                    continue
                trains = mid != SHARED_MODULE_ID and (mid == NEW or encoder_of(m[mid], n))
                assert p.requires_grad == trains, (mid, n)
        assert lrn.frozen_module_ids() == [SHARED_MODULE_ID]

        built.train()                                   # 4 of 8 few-shot episodes
        assert built.dynamic_agents.phase == "few_shot"
        p1, o1 = snapshot(lrn)
        expected = {(mid, n) for (mid, n) in p0 if mid != SHARED_MODULE_ID
                    and (mid == NEW or encoder_of(m[mid], n))}
        assert moved(p0, p1) == expected               # bitwise: exactly these moved
        # The frozen parameters' Adam state is untouched.
        frozen_optim = {k for k in o0 if k[0].startswith(SHARED_MODULE_ID)}
        assert frozen_optim and all(
            torch.equal(torch.as_tensor(o0[k]), torch.as_tensor(o1[k])) for k in frozen_optim)

        for _ in range(3):                              # budget spent: fine-tuning
            built.train()
        assert built.dynamic_agents.phase == "fine_tune"
        assert lrn.frozen_module_ids() == []
        p2, _ = snapshot(lrn)
        built.train()
        p3, _ = snapshot(lrn)
        assert {mid for mid, _ in moved(p2, p3)} == {SHARED_MODULE_ID, *OLD, NEW}
        assert all(torch.isfinite(t).all() for t in p3.values())
    finally:
        built.stop()


def test_maac_acts_by_sampling_its_policy_and_greedy_by_argmax(ray_session):
    built = config("MAAC").build_algo()
    try:
        module = built.env_runner.module
        env = built.config.make_probe_env()
        obs, _ = env.reset(seed=3)
        batch = {a: {"obs": {k: torch.as_tensor(v)[None].repeat(200, *[1] * v.ndim)
                             for k, v in o.items()}} for a, o in obs.items()}
        explore = module.forward_exploration(batch, t=10**9)      # ε = 0 at any t
        greedy = module.forward_inference(batch)
        for a in obs:
            logits = explore[a]["action_dist_inputs"]
            sampled = explore[a]["actions"]
            assert len(set(sampled.tolist())) > 1                 # a sample, not the argmax
            assert torch.equal(greedy[a]["actions"], logits.argmax(-1))
    finally:
        built.stop()


FAST_LEARNING = dict(env_steps_per_cycle=20, train_batch_size_per_learner=256,
                     num_steps_sampled_before_learning_starts=500, exploration_timesteps=3000,
                     tau=0.01, gamma=0.95)


@pytest.mark.parametrize("algo,training", [
    # float32 named: "auto" is bf16 on a CPU with native bfloat16, where this run ended
    # at -21.0 after its 500 iterations (floor -12): a known limit (CHANGELOG).
    ("MATD3Attention", dict(hidden_dim=16, policy_feature_dim=32, value_feature_dim=32,
                            block_hidden_dim=32, token_encoder_dtype="float32")),
    ("MAAC", dict(hidden_dim=64)),
])
def test_short_training_run_raises_finding_home_return(ray_session, algo, training):
    """As RoMA's (test_roma_learns.py): one green agent, untrained → near the scripted
    policy's return (-6.8; random: -27) in 10k env steps."""
    env = {"num_green": 1, "num_red": 0}
    built = (config_class(algo)().environment("finding_home", env_config=env)
             .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
             .training(**FAST_LEARNING, **training).debugging(seed=0)).build_algo()
    try:
        start, end, used = train_until_return(built, env, margin=10.0, floor=-12.0,
                                              budget=500)
    finally:
        built.stop()
    print(f"learned in {used} of 500 iterations: {start:.1f} -> {end:.1f}")
    assert end > start + 10, (start, end, used)
    assert end > -12.0, (start, end, used)


@pytest.mark.parametrize("algo", BASELINES)
def test_predator_prey_3v1_trains_with_finite_losses(ray_session, algo):
    built = (config_class(algo)()
             .environment("predator_prey", env_config={"num_predators": 3, "num_prey": 1})
             .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
             .training(num_steps_sampled_before_learning_starts=50, env_steps_per_cycle=50,
                       train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
             .debugging(seed=0)).build_algo()
    try:
        for _ in range(3):
            result = built.train()
        losses = result["learners"][SHARED_MODULE_ID]
        assert np.isfinite(losses["critic_loss"]) and np.isfinite(losses["actor_loss"])
    finally:
        built.stop()
