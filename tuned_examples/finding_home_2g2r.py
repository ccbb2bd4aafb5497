"""RoMA on Finding Home, 2 green + 2 red agents, fixed team (paper VI.B settings).

    rllib train file tuned_examples/finding_home_2g2r.py
    rllib train file tuned_examples/finding_home_2g2r.py --stop '{"training_iteration": 300}'
    python tuned_examples/finding_home_2g2r.py [rllib train's flags]

One iteration = 100 env steps (4 episodes), 4 critic updates of 1024 joint rows, policies
and targets on every 2nd. Prints one progress line per iteration. The same experiment as
`finding_home_2g2r.yaml`.
"""

import sys

from rllib_roma import RoMAConfig

config = (
    RoMAConfig()
    .environment("finding_home", env_config={"num_green": 2, "num_red": 2, "capacity": 8})
    .env_runners(num_env_runners=1, num_envs_per_env_runner=4)   # samples while learning
    .training(replay_capacity=1_000_000, train_batch_size_per_learner=1024,
              env_steps_per_cycle=100, critic_updates_per_cycle=4, policy_delay=2,
              tau=0.01, gamma=0.99)
)
stop = {"num_env_steps_sampled_lifetime": 750_000}              # 30k episodes

if __name__ == "__main__":
    from rllib_roma.cli import main

    sys.exit(main(["train", "file", __file__, *sys.argv[1:]]))
