"""RoMA on Finding Home with a changing team: trains at 2g2r, grows to 3g3r, then to 4g4r,
then one red agent (red_1) leaves — without rebuilding anything.

    rllib train file tuned_examples/finding_home_join.py     # 1500 + 3 x 1000 episodes
    python tuned_examples/finding_home_join.py [rllib train's flags]

The schedule is in ``env_config``; RoMA applies it from the driver. Each join creates the
new agents' module ids on the learner and the env runner, pushes the learner's weights,
freezes everything but the new agents' ID embeddings and selectors for
``few_shot_episodes`` (paper: 1k), then fine-tunes everything. One progress line per
iteration shows the phase (train / few-shot / fine-tune), the roster and the return. The
same experiment as `finding_home_join.yaml`; `examples/demo.py` runs it short, with the
greedy score at every change.
"""

import sys

from rllib_roma import RoMAConfig

config = (
    RoMAConfig()
    .environment("finding_home", env_config={
        "num_green": 2, "num_red": 2, "capacity": 8,
        "schedule": [{"at_episode": 1500, "join": {"green": 1, "red": 1}},
                     {"at_episode": 2500, "join": {"green": 1, "red": 1}},
                     {"at_episode": 3500, "leave": ["red_1"]}]})
    .env_runners(num_env_runners=1, num_envs_per_env_runner=4)
    .dynamic_agents(few_shot_episodes=500, init_search_episodes=20,
                    adaptation_mode="few_shot_fine_tune")
)
stop = {"dynamic_agents/episodes": 4500}

if __name__ == "__main__":
    from rllib_roma.cli import main

    sys.exit(main(["train", "file", __file__, *sys.argv[1:]]))
