"""RoMA's learner: ownership, optimizer stepping, clipping and the TD3 target by hand."""

import numpy as np
import pytest
import torch
from roma_helpers import TINY, local_learner

from rllib_roma import SHARED_MODULE_ID, RoMAConfig


@pytest.fixture(scope="module")
def algo(ray_session):
    cfg = (RoMAConfig().environment("finding_home", env_config={"num_green": 2, "num_red": 2})
           .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
           .training(train_batch_size_per_learner=32, num_steps_sampled_before_learning_starts=150,
                     critic_updates_per_cycle=2, policy_delay=2, env_steps_per_cycle=50,
                     **TINY)
           .debugging(seed=0))
    a = cfg.build_algo()
    yield a
    a.stop()


def test_every_parameter_is_in_exactly_one_optimizer(algo):
    learner = local_learner(algo)
    seen = {}
    for mid in learner.module.keys():
        for _, optim in learner.get_optimizers_for_module(mid):
            for p in (p for g in optim.param_groups for p in g["params"]):
                seen[id(p)] = seen.get(id(p), 0) + 1
    trainable = [p for mid in learner.module.keys() for p in learner.module[mid].parameters()
                 if p.requires_grad]
    assert all(seen.get(id(p)) == 1 for p in trainable)
    assert len(seen) == len({id(p) for p in trainable})
    # Target copies are in no optimizer.
    targets = list(learner.module[SHARED_MODULE_ID].target_critics.parameters())
    assert not any(id(p) in seen for p in targets)


def test_each_shared_parameter_steps_once_per_update(algo):
    learner = local_learner(algo)
    shared = learner.module[SHARED_MODULE_ID]
    while len(algo.replay) < 150:
        algo.train()
    before = shared.critic_update_count.item()
    algo.train()                               # 2 critic updates, 1 policy update
    updates = shared.critic_update_count.item() - before
    assert updates == 2
    total = shared.critic_update_count.item()

    def steps(module_id, network, params):
        optim = learner.get_optimizer(module_id, network)
        return {int(optim.state[p]["step"]) for p in params}

    assert steps(SHARED_MODULE_ID, "critic", shared.critic_parameters()) == {total}
    assert steps(SHARED_MODULE_ID, "policy", list(shared.policy.parameters())) == \
        {total // 2}
    agent = learner.module["red_0"]
    assert steps("red_0", "critic", agent.own_parameters("critic")) == {total}
    assert steps("red_0", "policy", agent.own_parameters("policy")) == {total // 2}


def test_gradient_clipping_applies_to_the_shared_module(algo):
    learner = local_learner(algo)
    shared = learner.module[SHARED_MODULE_ID]
    grads = {learner.get_param_ref(p): torch.full_like(p, 100.0)
             for p in shared.critic_parameters()}
    clipped = learner.postprocess_gradients(grads)
    norm = torch.sqrt(sum((g ** 2).sum() for g in clipped.values()))
    assert norm.item() == pytest.approx(algo.config.grad_clip, rel=1e-4)


def test_td3_target_by_hand(algo):
    learner = local_learner(algo)
    while len(algo.replay) < 8:
        algo.train()
    b = algo.replay.sample(4)
    b["rewards"][:] = np.array([[1.0, 2.0, 3.0, 4.0]] * 4)
    b["terminated"][:] = False
    b["next_present"][:] = True
    b["terminated"][0, 1] = True                 # left: no bootstrap
    b["next_present"][0, 1] = False
    b["terminated"][2, 3] = True
    b["next_present"][2, 3] = False
    batch = {k: torch.as_tensor(v) for k, v in b.items()}
    shared = learner.module[SHARED_MODULE_ID]
    saved = {k: v.clone() for k, v in shared.target_critics.state_dict().items()}
    with torch.no_grad():       # target twins output exactly 2.0 and 3.0, whatever the input
        for twin, value in zip(shared.target_critics, (2.0, 3.0), strict=True):
            twin.blocks.w2.zero_()
            twin.blocks.b2.fill_(value)
    try:
        y = learner.td_targets(batch).numpy()
    finally:
        shared.target_critics.load_state_dict(saved)
    gamma = algo.config.gamma
    expected = np.array([[1.0, 2.0, 3.0, 4.0]] * 4) + gamma * 2.0     # min(2, 3) = 2
    expected[0, 1] = 2.0
    expected[2, 3] = 4.0
    valid = b["agent_slot"] >= 0
    np.testing.assert_allclose(y[valid], expected[valid], rtol=1e-6)


@pytest.mark.parametrize("mode,expected", [
    ("own", [1.0, 2.0, 3.0, 4.0]),
    ("team", [1.5, 1.5, 3.5, 3.5]),            # green_0, green_1 | red_0, red_1
    ("global", [2.5, 2.5, 2.5, 2.5]),
])
def test_reward_modes(algo, mode, expected):
    learner = local_learner(algo)
    slot = torch.tensor([[0, 1, 8, 9]])
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    old = learner.config.reward_mode
    object.__setattr__(learner.config, "reward_mode", mode)
    try:
        out = learner._rewards(r, slot, slot >= 0)
    finally:
        object.__setattr__(learner.config, "reward_mode", old)
    torch.testing.assert_close(out, torch.tensor([expected]))


def test_polyak_pairs_cover_every_target_and_frozen_targets_stay(algo):
    """Targets come from RLlib's TargetNetworkAPI pairs; during a few-shot phase only the
    learning agent's targets move, the rest stay bitwise unchanged."""
    from ray.rllib.core.rl_module.apis import TargetNetworkAPI

    learner = local_learner(algo)
    m = learner.module
    pairs = {}                                          # module id → [(online p, target t)]
    for mid in m.keys():
        assert isinstance(m[mid], TargetNetworkAPI)
        pairs[mid] = [(p, t) for online, target in m[mid].get_target_network_pairs()
                      for p, t in zip(online.parameters(), target.parameters(), strict=True)]
        for p, t in pairs[mid]:
            assert p.shape == t.shape and p is not t and p.requires_grad and not t.requires_grad
        paired = {id(x) for pt in pairs[mid] for x in pt}
        assert paired == {id(p) for p in m[mid].parameters()}, mid   # nothing left out
    saved = {mid: [t.clone() for _, t in ps] for mid, ps in pairs.items()}
    try:
        with torch.no_grad():                           # targets differ from online weights
            for ps in pairs.values():
                for _, t in ps:
                    t.add_(1.0)
        before = {mid: [t.clone() for _, t in ps] for mid, ps in pairs.items()}
        learner.set_trainable_agents(["green_1"])
        learner.update_targets(0.5)
        learner.set_trainable_agents(None)
        for mid, ps in pairs.items():
            for (p, t), t0 in zip(ps, before[mid], strict=True):
                expected = (t0 + p) / 2 if mid == "green_1" else t0
                assert torch.equal(t, expected) if mid != "green_1" else \
                    torch.allclose(t, expected, atol=1e-7), mid
    finally:
        learner.set_trainable_agents(None)
        with torch.no_grad():
            for mid, ps in pairs.items():
                for (_, t), t0 in zip(ps, saved[mid], strict=True):
                    t.copy_(t0)
