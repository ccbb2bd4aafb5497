"""``sample_while_learning``: a remote env runner samples during the updates, with weights
exactly one cycle old; synchronous again while a few-shot phase runs (issue 9)."""

import torch
from ray.rllib.callbacks.callbacks import RLlibCallback
from roma_helpers import TINY, local_learner

from rllib_roma import SHARED_MODULE_ID, RoMAConfig

CHECKSUM = "acting_policy_checksum"


def policy_checksum(multi_module) -> float:
    """Sum of every policy weight: the shared policy's and each agent's own."""
    total = sum(p.detach().double().sum()
                for p in multi_module[SHARED_MODULE_ID].policy.parameters())
    for mid in multi_module.keys():
        if mid != SHARED_MODULE_ID:
            total += sum(p.detach().double().sum()
                         for n, p in multi_module[mid].named_parameters()
                         if n.startswith("policy_"))
    return float(total)


class RecordActingWeights(RLlibCallback):
    """On the env runner: which shared policy weights the sample was played with."""

    def on_sample_end(self, *, env_runner, metrics_logger, samples, **kwargs):
        metrics_logger.log_value(CHECKSUM, policy_checksum(env_runner.module),
                                 reduce="mean", window=1)


def build(sample_while_learning):
    return (RoMAConfig()
            .environment("finding_home", env_config={"num_green": 1, "num_red": 1,
                                                     "capacity": 2})
            .env_runners(num_env_runners=1, num_envs_per_env_runner=2)
            .training(sample_while_learning=sample_while_learning,
                      num_steps_sampled_before_learning_starts=50, env_steps_per_cycle=50,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            # No checks: they sample again inside an iteration (greedy, and after a
            # restore with other weights); these tests read one sample per iteration.
            .dynamic_agents(few_shot_episodes=1000, new_agent_init="all_mean",
                            few_shot_check_episodes=0)
            .callbacks(RecordActingWeights)
            .debugging(seed=0)).build_algo()


def acting_vs_learner_weights(algo, iterations):
    """[(checksum the iteration's samples were played with, learner checksums after
    each earlier iteration)]."""
    module = local_learner(algo).module
    after = []                                   # learner weights after iteration j
    seen = []
    for _ in range(iterations):
        result = algo.train()
        seen.append(result["env_runners"][CHECKSUM])
        after.append(policy_checksum(module))
    return seen, after


def test_overlapped_samples_are_played_with_weights_one_cycle_old(ray_session):
    for overlap, lag in ((False, 1), (True, 2)):
        algo = build(overlap)
        try:
            seen, after = acting_vs_learner_weights(algo, 7)
            assert len(set(after[2:])) == len(after[2:])        # weights move every cycle
            # Iteration j's samples were played with the weights after iteration j - lag.
            for j in range(4, 7):
                assert seen[j] == after[j - lag], (overlap, j)
                assert seen[j] != after[j - 1 if lag == 2 else j - 2], (overlap, j)
            assert algo._sampler.in_flight == (1 if overlap else 0)
        finally:
            algo.stop()


def test_a_join_collects_what_is_in_flight_and_the_few_shot_phase_samples_in_sync(
        ray_session):
    algo = build(True)
    try:
        acting_vs_learner_weights(algo, 3)
        assert algo._sampler.in_flight == 1
        rows = algo.replay.num_added
        new = algo.add_agents("red")
        assert algo._sampler.in_flight == 0 and algo.replay.num_added > rows  # collected
        assert new[0] in local_learner(algo).module.keys()
        seen, after = acting_vs_learner_weights(algo, 4)
        assert algo.dynamic_agents.phase == "few_shot"
        assert algo._sampler.in_flight == 0
        assert len(set(after[1:])) == 3               # the newcomer's weights move
        assert seen[1:] == after[:-1]                 # synchronous: the latest weights
        newcomer = local_learner(algo).module[new[0]]
        assert torch.isfinite(newcomer.policy_embedding).all()
    finally:
        algo.stop()
