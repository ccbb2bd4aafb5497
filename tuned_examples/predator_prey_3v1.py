"""RoMA on Predator-Prey, 3 predators vs 1 prey, 2 obstacles (mixed: per-team rewards).

    rllib train file tuned_examples/predator_prey_3v1.py --stop '{"training_iteration": 300}'
    python tuned_examples/predator_prey_3v1.py [rllib train's flags]

Predators and prey both learn (each agent its own reward; the centralized critic sees
everyone). K = 2 candidate blocks (two agent types). One progress line per iteration. The
same experiment as `predator_prey_3v1.yaml`.
"""

import sys

from rllib_roma import RoMAConfig

config = (
    RoMAConfig()
    .environment("predator_prey",
                 env_config={"num_predators": 3, "num_prey": 1, "num_obstacles": 2})
    .env_runners(num_env_runners=1, num_envs_per_env_runner=4)   # samples while learning
    .training(train_batch_size_per_learner=1024, env_steps_per_cycle=100,
              critic_updates_per_cycle=4, policy_delay=2, tau=0.01, gamma=0.99,
              reward_mode="own")
)
stop = {"num_env_steps_sampled_lifetime": 1_500_000}            # 60k episodes

if __name__ == "__main__":
    from rllib_roma.cli import main

    sys.exit(main(["train", "file", __file__, *sys.argv[1:]]))
