"""Box actions (issue 14, part 3): RoMA as TD3 proper — a deterministic tanh policy,
Gaussian exploration, target-policy smoothing with clipped noise — joins with the few-shot
freeze bitwise and checkpoints as with Discrete actions (that it learns:
tests/test_roma_learns.py). Bad action spaces are one clear error."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from rllib_roma.envs import make_env
from roma_helpers import TINY, changed, local_learner, snapshot, train_until_learning
from test_entity_token_contract import Depot

from rllib_roma import MAACConfig, MATD3AttentionConfig, RoMA, RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID
from rllib_roma.evaluation import greedy_actions

BOX = {"continuous_actions": True}
FH = {"num_green": 1, "num_red": 1, "capacity": 3, **BOX}


def config(env_config=None, **dynamic):
    return (RoMAConfig().environment("finding_home", env_config=env_config or dict(FH))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            # No checks: these tests count a phase's episodes (the checks' own tests:
            # tests/test_few_shot.py).
            .dynamic_agents(**{"few_shot_episodes": 8, "new_agent_init": "all_mean",
                               "few_shot_check_episodes": 0, **dynamic})
            .debugging(seed=0))


def test_box_actions_are_deterministic_greedy_and_noisy_exploring(ray_session):
    algo = config().build_algo()
    try:
        train_until_learning(algo, iters=1)
        module = algo.env_runner.module
        obs, _ = make_env("finding_home", **FH).reset(seed=3)
        batch = {a: {"obs": {k: torch.as_tensor(np.stack([v] * 64)) for k, v in o.items()}}
                 for a, o in obs.items()}
        with torch.no_grad():
            greedy = module.forward_inference(batch)["green_0"]["actions"]
            explore = module.forward_exploration(batch, t=10**9)["green_0"]["actions"]
        assert greedy.shape == (64, 5) and greedy.dtype == torch.float32
        # Deterministic μ: 64 copies of one observation give one action. Up to float
        # rounding: a batched matmul may round rows in different tiles differently (seen
        # after other tests changed which weights this seeded run trains).
        row_spread = (greedy - greedy[:1]).abs().max().item()
        assert row_spread <= 1e-6, row_spread
        assert (explore.abs() <= 1).all() and not torch.equal(explore, greedy)
        spread = (explore - greedy).std().item()                       # ε = 0.05 here
        assert 0.05 < spread < 0.3, spread                             # σ = 0.1, clipped
        # Replay rows hold the [-1, 1] actions (RLlib's connector maps them onto the
        # env's Box(0, 1) only for the env).
        actions = algo.replay._data["actions"][: len(algo.replay)]
        assert actions.shape[-1] == 5 and actions.dtype == np.float32
        assert actions.min() < 0 and np.abs(actions).max() <= 1
        # Evaluation outside RLlib maps them onto the Box the same way.
        env_actions = greedy_actions(module, obs)
        space = make_env("finding_home", **FH).action_space("green_0")
        assert all(space.contains(a) for a in env_actions.values())
    finally:
        algo.stop()


@pytest.mark.parametrize("noise,clip", [(0.0, 0.5), (10.0, 0.3)])
def test_target_policy_smoothing_adds_noise_clipped_to_the_bound(ray_session, noise, clip):
    algo = config().training(target_noise=noise, target_noise_clip=clip).build_algo()
    try:
        train_until_learning(algo, iters=1)
        lrn = local_learner(algo)
        b = {k: torch.as_tensor(v) for k, v in algo.replay.sample(64).items()}
        flat = (b["agent_slot"] >= 0).nonzero(as_tuple=True)
        args = (b["next_tokens"][flat].float(), b["next_mask"][flat].bool(),
                b["agent_slot"][flat].long(), b["token_slot"][0].long())
        with torch.no_grad():
            mu = lrn.module.policy_actions(*args[:3], token_slot=args[3], target=True)
            smoothed = lrn.smoothed_target_actions(*args)
        gap = (smoothed - mu).abs()
        assert (smoothed.abs() <= 1).all()
        if noise == 0:
            assert torch.equal(smoothed, mu)
        else:            # σ' = 10: nearly every draw is cut at ±clip (P(|n| < 0.3) = 2.4 %)
            inside = mu.abs() < 1 - clip                  # there the [-1, 1] clip does not cut
            assert (gap <= clip + 1e-6).all()
            at_clip = torch.isclose(gap[inside], torch.tensor(clip)).float().mean()
            assert at_clip > 0.9, at_clip
    finally:
        algo.stop()


def test_a_join_with_box_actions_freezes_the_shared_weights_bitwise(ray_session):
    algo = config().build_algo()
    try:
        train_until_learning(algo)
        assert algo.add_agents("green") == ["green_1"]
        lrn = local_learner(algo)
        p0, _ = snapshot(lrn)
        result = algo.train()
        assert result["dynamic_agents"]["phase"] == "few_shot"
        p1, _ = snapshot(lrn)
        assert changed(p0, p1) == ["green_1"]              # only the newcomer's own
        slot = lrn.module.cfg["slot_index"]["green_1"]
        rows = algo.replay.rows_with_slots([slot])
        assert len(rows) > 0                               # its Box actions are replayed
        cols = algo.replay._data["agent_slot"][rows] == slot
        newcomer = algo.replay._data["actions"][rows][cols]
        assert newcomer.shape[-1] == 5 and np.abs(newcomer).max() <= 1
        algo.train()
        result = algo.train()
        assert result["dynamic_agents"]["phase"] == "fine_tune"
        p2, _ = snapshot(lrn)
        algo.train()
        assert SHARED_MODULE_ID in changed(p2, snapshot(lrn)[0])
    finally:
        algo.stop()


def test_a_checkpoint_with_box_actions_restores_weights_replay_and_actions(ray_session,
                                                                          tmp_path):
    algo = config().training(checkpoint_replay=True).build_algo()
    try:
        train_until_learning(algo)
        algo.add_agents("green")
        algo.train()
        obs, _ = make_env("finding_home", **{**FH, "members": ["green_0", "green_1",
                                                               "red_0"]}).reset(seed=5)
        before = greedy_actions(algo.env_runner.module, obs)
        rows = len(algo.replay)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = RoMA.from_checkpoint(path)
    try:
        after = greedy_actions(restored.env_runner.module, obs)
        assert before.keys() == after.keys() == {"green_0", "green_1", "red_0"}
        for a in before:
            np.testing.assert_array_equal(before[a], after[a])
        assert restored.dynamic_agents.phase == "few_shot"
        assert len(restored.replay) == rows
        assert restored.replay._data["actions"].shape[-1] == 5
        restored.train()
    finally:
        restored.stop()


def test_matd3_attention_trains_with_box_actions(ray_session):
    algo = (MATD3AttentionConfig().environment("mpe2_simple_spread",
                                               env_config={"N": 3, **BOX})
            .env_runners(num_env_runners=0)
            .training(num_steps_sampled_before_learning_starts=50,
                      train_batch_size_per_learner=16, **TINY)
            .debugging(seed=0)).build_algo()
    try:
        train_until_learning(algo)
        lrn = local_learner(algo)
        assert int(lrn.module.shared.critic_update_count) > 0
        assert algo.replay._data["actions"].shape[-1] == 5
    finally:
        algo.stop()


def _depot_with_actions(spaces):
    return type("DepotActions", (Depot,), {"__init__": lambda self, config=None: (
        Depot.__init__(self, config), setattr(self, "action_spaces", spaces))[0]})


@pytest.mark.parametrize("spaces,needle", [
    ({"scout_0": gym.spaces.Discrete(5), "scout_1": gym.spaces.Box(-1, 1, (2,)),
      "hauler_0": gym.spaces.Box(-1, 1, (2,))},
     r"mixed action spaces: \['scout_0'\] are Discrete, \['scout_1', 'hauler_0'\] are "
     r"Box; RoMA's agents share their candidate blocks"),
    ({a: gym.spaces.Box(-np.inf, np.inf, (2,)) for a in ("scout_0", "scout_1", "hauler_0")},
     r"action space of 'scout_0' is Box\(-inf, inf, \(2,\), float32\); a Box needs finite "
     r"bounds"),
    ({"scout_0": gym.spaces.Box(-1, 1, (2,)), "scout_1": gym.spaces.Box(-1, 1, (3,)),
      "hauler_0": gym.spaces.Box(-1, 1, (2,))},
     r"Box action spaces must be 1-D and of one shape for every slot"),
    ({a: gym.spaces.MultiDiscrete([3, 3]) for a in ("scout_0", "scout_1", "hauler_0")},
     r"action space of 'scout_0' is MultiDiscrete\(\[3 3\]\); RoMA supports Discrete\(n\) "
     r"and 1-D Box action spaces"),
])
def test_bad_action_spaces_are_one_clear_error(spaces, needle):
    with pytest.raises(ValueError, match=needle):
        RoMAConfig().environment(_depot_with_actions(spaces)).training(**TINY).validate()


@pytest.mark.parametrize("make,needle", [
    (lambda: MAACConfig().environment("finding_home", env_config=BOX),
     r"MAAC is a soft actor-critic over Discrete actions"),
    (lambda: RoMAConfig().environment("finding_home", env_config=BOX)
     .environment(normalize_actions=False),
     r"normalize_actions=False is not allowed with Box actions"),
    (lambda: RoMAConfig().environment("finding_home", env_config=BOX)
     .training(target_noise=-0.1), r"target_noise=-0.1 is not allowed; it must be a number"),
])
def test_box_action_settings_that_cannot_work_are_refused(make, needle):
    with pytest.raises(ValueError, match=needle):
        make().validate()
