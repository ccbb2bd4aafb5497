"""RoMA on Finding Home with a changing team: trains at 2g2r, grows to 3g3r, then to 4g4r,
then one red agent (red_1) leaves — without rebuilding anything.

    python tuned_examples/finding_home_join.py                       # 1500 + 3 x 1000 episodes
    python tuned_examples/finding_home_join.py --initial-episodes 1400 --stage-episodes 150 \\
        --few-shot-episodes 100 --init-search-episodes 5             # the README's short run

Each join creates the new agents' module ids on the learner and the env runner, pushes the
learner's weights, freezes everything but the new agents' ID embeddings and selectors for
``--few-shot-episodes`` (paper: 1k), then fine-tunes everything. One progress line per
iteration shows the phase (train / few-shot / fine-tune), the roster and the return; the
greedy policy's score is printed at every roster change and at the end of a few-shot phase.
"""

import argparse

import ray

from rllib_roma.join_example import JoinStages, run_join

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--initial-episodes", type=int, default=1500)
parser.add_argument("--stage-episodes", type=int, default=1000)
parser.add_argument("--few-shot-episodes", type=int, default=500)
parser.add_argument("--init-search-episodes", type=int, default=20)
parser.add_argument("--num-envs-per-env-runner", type=int, default=4)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--num-cpus", type=int, default=2)

if __name__ == "__main__":
    args = parser.parse_args()
    ray.init(num_cpus=args.num_cpus, include_dashboard=False, logging_level="ERROR")
    stages = JoinStages(args.initial_episodes, args.stage_episodes, args.few_shot_episodes,
                        args.init_search_episodes)
    algo = run_join(stages, num_envs=args.num_envs_per_env_runner, seed=args.seed)
    print("events:", *algo.dynamic_agents.events, sep="\n  ")
    algo.stop()
