# RoMA on Finding Home with a changing team: 2g2r, then a green and a red agent join
# (few-shot phase of 500 episodes: only their ID embeddings and selectors train, then
# fine-tuning), then two more (4g4r), then red_1 leaves. The same experiment as
# finding_home_join.py.
#   rllib train -f tuned_examples/finding_home_join.yaml
finding_home_join:
    run: RoMA
    env: finding_home
    stop:
        dynamic_agents/episodes: 4500
    config:
        env_config:
            num_green: 2
            num_red: 2
            capacity: 8
            schedule:
                - {at_episode: 1500, join: {green: 1, red: 1}}
                - {at_episode: 2500, join: {green: 1, red: 1}}
                - {at_episode: 3500, leave: [red_1]}
        num_env_runners: 1
        num_envs_per_env_runner: 4
        dynamic_agents:
            few_shot_episodes: 500
            init_search_episodes: 20
            adaptation_mode: few_shot_fine_tune
