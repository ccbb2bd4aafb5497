# RoMA on Predator-Prey, 3 predators vs 1 prey, 2 obstacles (per-team rewards); the same
# experiment as predator_prey_3v1.py.
#   rllib train -f tuned_examples/predator_prey_3v1.yaml
predator_prey_3v1:
    run: RoMA
    env: predator_prey
    stop:
        num_env_steps_sampled_lifetime: 1500000    # 60k episodes
    config:
        env_config: {num_predators: 3, num_prey: 1, num_obstacles: 2}
        num_env_runners: 1
        num_envs_per_env_runner: 4
        train_batch_size_per_learner: 1024
        env_steps_per_cycle: 100
        critic_updates_per_cycle: 4
        policy_delay: 2
        tau: 0.01
        gamma: 0.99
        reward_mode: own
