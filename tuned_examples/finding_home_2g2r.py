"""RoMA on Finding Home, 2 green + 2 red agents, fixed team (paper VI.B settings).

    python tuned_examples/finding_home_2g2r.py --no-tune --stop-iters 300
    python tuned_examples/finding_home_2g2r.py --stop-timesteps 750000   # under Tune

One iteration = 100 env steps (4 episodes), 4 critic updates of 1024 joint rows, policies
and targets on every 2nd. Prints one progress line per iteration.
"""

from rllib_roma import RoMAConfig
from rllib_roma.run_example import example_parser, run

parser = example_parser(default_iters=7500, default_timesteps=750_000)   # 30k episodes

if __name__ == "__main__":
    args = parser.parse_args()
    config = (
        RoMAConfig()
        .environment("finding_home", env_config={"num_green": 2, "num_red": 2, "capacity": 8})
        .env_runners(num_env_runners=1, num_envs_per_env_runner=4)   # samples while learning
        .training(replay_capacity=1_000_000, train_batch_size_per_learner=1024,
                  env_steps_per_cycle=100, critic_updates_per_cycle=4, policy_delay=2,
                  tau=0.01, gamma=0.99)
    )
    run(config, args)
