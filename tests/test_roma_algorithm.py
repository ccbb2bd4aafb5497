"""RoMA and the baselines as RLlib Algorithms: build, checkpoint, Tune, ablations and bad
input. Tests marked with ``algo`` run for RoMA, MATD3Attention and MAAC."""

import numpy as np
import pytest
from roma_helpers import (
    ALGORITHMS,
    TINY,
    algorithm_class,
    config_class,
    local_learner,
    tune_two_iterations,
)

from rllib_roma import SHARED_MODULE_ID, RoMA, RoMAConfig
from rllib_roma.evaluation import greedy_actions

FAST = dict(train_batch_size_per_learner=32, num_steps_sampled_before_learning_starts=50,
            env_steps_per_cycle=50, critic_updates_per_cycle=2, **TINY)


def _config(algo="RoMA", **training):
    return (config_class(algo)()
            .environment("finding_home", env_config={"num_green": 2, "num_red": 2})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(**{**FAST, **training}).debugging(seed=0))


def _obs(seed=5):
    from rllib_roma import make_env

    env = make_env("finding_home")
    obs, _ = env.reset(seed=seed)
    return obs


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_policies_are_one_module_per_agent_plus_shared(ray_session, algo):
    algo = _config(algo).build_algo()
    try:
        assert set(algo.config.policies) == {SHARED_MODULE_ID, "green_0", "green_1", "red_0",
                                            "red_1"}
        assert algo.config.policy_mapping_fn("red_1", None) == "red_1"
        # Runners are inference-only: no critic and no target weights there.
        for mid in algo.config.policies:
            runner_keys = set(algo.env_runner.module[mid].state_dict())
            learner_keys = set(local_learner(algo).module[mid].state_dict())
            assert not any("critic" in k or "target" in k for k in runner_keys), mid
            assert any("critic" in k for k in learner_keys), mid
            assert runner_keys < learner_keys
    finally:
        algo.stop()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_checkpoint_round_trip_gives_identical_actions(ray_session, tmp_path, algo):
    name, algo = algo, _config(algo).build_algo()
    try:
        for _ in range(3):
            algo.train()
        assert local_learner(algo).module[SHARED_MODULE_ID].critic_update_count > 0
        obs = _obs()
        before = greedy_actions(algo.env_runner.module, obs)
        count = int(local_learner(algo).module[SHARED_MODULE_ID].critic_update_count)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = algorithm_class(name).from_checkpoint(path)
    try:
        assert type(restored) is algorithm_class(name)
        after = greedy_actions(restored.env_runner.module, obs)
        learner_after = greedy_actions(local_learner(restored).module, obs)
        assert before == after == learner_after
        shared = local_learner(restored).module[SHARED_MODULE_ID]
        assert int(shared.critic_update_count) == count       # policy_delay phase kept
        restored.train()                                      # and it trains on
    finally:
        restored.stop()


@pytest.mark.parametrize("algo,trainable", [("RoMA", RoMA), *((a, a) for a in ALGORITHMS)],
                         ids=["RoMA-class", *(f"{a}-registered_name" for a in ALGORITHMS)])
def test_tune_runs_each_algorithm(ray_session, tmp_path, algo, trainable):
    config = _config(algo, num_steps_sampled_before_learning_starts=50)
    results = tune_two_iterations(trainable, config, tmp_path)
    assert not results.errors
    assert results[0].metrics["training_iteration"] == 2
    assert np.isfinite(results[0].metrics["learners"][SHARED_MODULE_ID]["critic_loss"])


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_tune_finds_each_algorithm_by_its_registered_name(algo):
    from ray.tune.registry import TRAINABLE_CLASS, _global_registry

    assert _global_registry.get(TRAINABLE_CLASS, algo) is algorithm_class(algo)


@pytest.mark.parametrize("ablation", [{"use_id_embedding": False}, {"ensemble_heads": False}])
def test_ablations_build_and_train(ray_session, ablation):
    algo = _config(**ablation).build_algo()
    try:
        for _ in range(3):
            result = algo.train()
        losses = result["learners"][SHARED_MODULE_ID]
        assert np.isfinite(losses["critic_loss"])
        agent = local_learner(algo).module["green_0"]
        if "ensemble_heads" in ablation:
            assert hasattr(agent, "policy_head") and not hasattr(agent, "policy_selector")
        else:
            assert not hasattr(agent, "policy_embedding")
    finally:
        algo.stop()


@pytest.mark.parametrize("training,needle", [
    ({"num_blocks": 0}, "num_blocks=0"),
    ({"embedding_dim": 0}, "embedding_dim=0"),
    ({"train_batch_size_per_learner": 2048, "replay_capacity": 1000},
     "train_batch_size_per_learner=2048 × 1 learner(s) is larger than replay_capacity=1000"),
    ({"tau": 0.0}, "tau=0.0"),
    ({"reward_mode": "shared"}, "reward_mode='shared'"),
    ({"hidden_dim": 7, "num_heads": 2}, "divisible by num_heads"),
    ({"sample_while_learning": True}, "sample_while_learning=True needs num_env_runners >= 1"),
    ({"sample_while_learning": 1}, "sample_while_learning=1 is not allowed"),
    ({"token_encoder_dtype": "float16"}, "token_encoder_dtype='float16' is not allowed"),
    ({"checkpoint_replay": "yes"}, "checkpoint_replay='yes' is not allowed"),
])
def test_bad_config_values(training, needle):
    with pytest.raises(ValueError) as err:
        _config(**training).validate()
    assert needle in str(err.value)


@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("training,needle", [
    ({"tau": 0.0}, "tau=0.0"),
    ({"actor_lr": -1}, "actor_lr=-1"),
    ({"train_batch_size_per_learner": 2048, "replay_capacity": 1000},
     "train_batch_size_per_learner=2048 × 1 learner(s) is larger than replay_capacity=1000"),
])
def test_bad_shared_config_values_in_every_algorithm(algo, training, needle):
    with pytest.raises(ValueError) as err:
        _config(algo, **training).validate()
    assert needle in str(err.value)


@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("framework,needle", [
    ({"torch_compile_learner": True, "torch_compile_learner_dynamo_backend": "inductor"},
     "torch_compile_learner=True is not allowed; RoMA's update calls its shared networks "
     "directly, not through forward_train"),
    ({"torch_compile_worker": True}, "torch_compile_worker=True is not allowed; RLlib 2.60's "
     "env runners (new API stack) never read"),
])
def test_compile_options_are_refused_not_ignored(algo, framework, needle):
    """An accepted setting is honoured: RLlib's compile options would silently do nothing
    for RoMA's update (and nothing at all on 2.60's env runners), so validate() says so."""
    with pytest.raises(ValueError) as err:
        _config(algo).framework(**framework).validate()
    assert needle in str(err.value)
    _config(algo).framework(torch_compile_learner=False).validate()     # the default


@pytest.mark.parametrize("algo,training,dynamic,needle", [
    ("MATD3Attention", {"use_id_embedding": True}, {}, "use_id_embedding=True is not allowed "
     "for MATD3Attention"),
    ("MAAC", {"ensemble_heads": True}, {}, "ensemble_heads=True is not allowed for MAAC"),
    ("MATD3Attention", {}, {"new_agent_init": "search"}, "new_agent_init='search' is not "
     "allowed for MATD3Attention"),
    ("MAAC", {}, {"few_shot_trust_radius": 0.25}, "few_shot_trust_radius=0.25 is not "
     "allowed for MAAC"),
    ("MATD3Attention", {}, {"few_shot_trust_radius": 0.25}, "few_shot_trust_radius=0.25 is "
     "not allowed for MATD3Attention"),
    ("MATD3Attention", {}, {"few_shot_check_episodes": 4}, "few_shot_check_episodes=4 is "
     "not allowed for MATD3Attention"),
    ("MAAC", {}, {"few_shot_check_episodes": 4}, "few_shot_check_episodes=4 is not allowed "
     "for MAAC"),
    ("MAAC", {"reward_scale": 0}, {}, "reward_scale=0 is not allowed"),
    ("MAAC", {"attention_regularization": -1.0}, {}, "attention_regularization=-1.0"),
])
def test_bad_baseline_settings(algo, training, dynamic, needle):
    with pytest.raises(ValueError) as err:
        _config(algo, **training).dynamic_agents(**dynamic).validate()
    assert needle in str(err.value)


def test_observation_space_that_is_not_entity_tokens():
    import gymnasium as gym
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    class FlatEnv(MultiAgentEnv):
        def __init__(self, config=None):
            super().__init__()
            self.possible_agents = self.agents = ["a_0", "b_0"]
            self.observation_spaces = {a: gym.spaces.Box(-1, 1, (6,)) for a in self.agents}
            self.action_spaces = {a: gym.spaces.Discrete(5) for a in self.agents}

    with pytest.raises(ValueError, match="RoMA needs entity tokens"):
        RoMAConfig().environment(FlatEnv).training(**TINY).validate()


def test_mixed_predator_prey_trains_with_two_agent_types(ray_session):
    config = (RoMAConfig()
              .environment("predator_prey", env_config={"num_predators": 3, "num_prey": 1})
              .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
              .training(**FAST).debugging(seed=0))
    algo = config.build_algo()
    try:
        for _ in range(3):
            result = algo.train()
        assert np.isfinite(result["learners"][SHARED_MODULE_ID]["critic_loss"])
        module = local_learner(algo).module
        assert module.cfg["agent_types"] == ["predator", "prey"]
        assert module["prey_0"].policy_selector.shape == (2,)        # K = number of types
        # Per-agent rewards reach the learner as they are (mixed setting): prey and
        # predators get different rewards in the same rows.
        b = algo.replay.sample(16)
        slots = b["agent_slot"]
        prey_col = slots == module.cfg["slot_index"]["prey_0"]
        pred_col = slots == module.cfg["slot_index"]["predator_0"]
        assert not np.allclose(b["rewards"][prey_col], b["rewards"][pred_col])
    finally:
        algo.stop()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_remote_env_runner_gets_every_module_including_shared(ray_session, algo):
    import torch

    algo = _config(algo).env_runners(num_env_runners=1).build_algo()
    try:
        for _ in range(3):
            algo.train()
        learner_state = local_learner(algo).module.get_state(inference_only=True)

        def runner_state(r):
            return r.module.get_state()

        remote = algo.env_runner_group.foreach_env_runner(runner_state,
                                                          local_env_runner=False)[0]
        # __shared__ included; RoMA's runners also hold the newcomer placeholder (empty).
        placeholder = {"__newcomer__"} if algo.config.takes_env_started_joins else set()
        assert set(remote) == set(learner_state) | placeholder
        assert all(not remote[m] for m in placeholder)
        for mid, state in learner_state.items():
            assert set(remote[mid]) == set(state)                  # inference-only keys
            for k, v in state.items():
                torch.testing.assert_close(torch.as_tensor(remote[mid][k]),
                                           torch.as_tensor(v))
    finally:
        algo.stop()
