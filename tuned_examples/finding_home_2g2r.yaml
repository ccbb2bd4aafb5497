# RoMA on Finding Home, 2 green + 2 red agents, fixed team (paper VI.B settings); the same
# experiment as finding_home_2g2r.py.
#   rllib train -f tuned_examples/finding_home_2g2r.yaml
finding_home_2g2r:
    run: RoMA
    env: finding_home
    stop:
        num_env_steps_sampled_lifetime: 750000     # 30k episodes
    config:
        env_config: {num_green: 2, num_red: 2, capacity: 8}
        num_env_runners: 1                         # samples while learning
        num_envs_per_env_runner: 4
        replay_capacity: 1000000
        train_batch_size_per_learner: 1024
        env_steps_per_cycle: 100
        critic_updates_per_cycle: 4
        policy_delay: 2
        tau: 0.01
        gamma: 0.99
