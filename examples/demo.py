"""The README's main job: the environments, then a short RoMA training run.

1. Plays Finding Home (2 green + 2 red) and Predator-Prey (3 predators, 1 prey) with the
   scripted and the random policy, prints mean returns, shows a roster change mid-episode
   and saves a rendered frame of each env.
2. Trains RoMA (paper settings) on Finding Home on a local, embedded Ray while the team
   changes: 2g2r for ``--initial-episodes``, then a green and a red agent join (3g3r),
   then two more (4g4r), then red_1 leaves, ``--stage-episodes`` apart; each join runs a
   few-shot phase of ``--few-shot-episodes`` (only the new agents' embeddings and
   selectors train), then fine-tunes everything (`join_stages.py` beside this file). A progress
   line per iteration shows phase, roster and return; the greedy policy's score is printed
   at every roster change. Then a checkpoint round trip (same roster, same actions).
   About 5 minutes on 2 cores (measured: 4 min 38 s in v0.5, which samples on a remote env
   runner while learning; 6 min 41 s in v0.3).

    python examples/demo.py [--episodes 20] [--initial-episodes 1400] [--out demo_output]

With ``RAY_ADDRESS`` set it trains on that cluster instead of a local Ray.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from rllib_roma.envs import make_env
from rllib_roma.envs.policies import random_actions, run_episode, scripted_actions


def _mean_returns(env, policies, episodes):
    runs = [run_episode(env, policies, seed=s) for s in range(episodes)]
    means = {t: float(np.mean([r["team_return"][t] for r in runs])) for t in env.TEAMS}
    return means, float(np.mean([r["touches"] for r in runs]))


def _save_frame(env, path: Path, steps: int = 12):
    env.reset(seed=7)
    for _ in range(steps):
        env.step(scripted_actions(env))
    frame = env.render()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.imsave(path, frame)
    return frame.shape


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", default="demo_output")
    parser.add_argument("--initial-episodes", type=int, default=1400,
                        help="episodes at 2g2r before the first join (0: skip training)")
    parser.add_argument("--stage-episodes", type=int, default=150)
    parser.add_argument("--few-shot-episodes", type=int, default=100)
    parser.add_argument("--init-search-episodes", type=int, default=5,
                        help="the default 'search' start: episodes per option")
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")   # Ray on 127.0.0.1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    for name, kwargs in [("finding_home", {"num_green": 2, "num_red": 2}),
                         ("predator_prey", {"num_predators": 3, "num_prey": 1})]:
        env = make_env(name, render_mode="rgb_array", **kwargs)
        print(f"== {name} {kwargs}: {args.episodes} episodes per policy")
        for label, policy in [("scripted", scripted_actions), ("random", random_actions)]:
            means, touches = _mean_returns(env, dict.fromkeys(env.TEAMS, policy), args.episodes)
            extra = f"  touches/episode {touches:.2f}" if name == "predator_prey" else ""
            print(f"   {label:9s} mean team return: "
                  + ", ".join(f"{t} {v:8.2f}" for t, v in means.items()) + extra)
        shape = _save_frame(env, out / f"{name}.png")
        print(f"   saved a rendered frame {shape} to {out / f'{name}.png'}")

    env = make_env("finding_home", num_green=2, num_red=2)
    env.reset(seed=0)
    for t in range(25):
        if t == 8:
            new = env.add_agent("green", mid_episode=True)
            print(f"== roster change: step {t}: {new} joins mid-episode -> {env.agents}")
        if t == 16:
            env.remove_agent("red_1")
            print(f"== roster change: step {t}: red_1 leaves -> reported terminated next step")
        _, _, term, _, _ = env.step(scripted_actions(env))
        if any(term.values()):
            print(f"   step {t + 1}: terminated {[a for a, d in term.items() if d]}; "
                  f"present now {env.agents}")
    if args.initial_episodes > 0:
        train_demo(args, out)
    print("done")


def train_demo(args, out: Path):
    import ray
    from join_stages import JoinStages, run_join

    from rllib_roma import RoMA
    from rllib_roma.evaluation import greedy_actions
    from rllib_roma.ray_setup import init_ray

    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    stages = JoinStages(args.initial_episodes, args.stage_episodes, args.few_shot_episodes,
                        args.init_search_episodes)
    print(f"== RoMA on finding_home, team changes at episodes {stages.boundaries()[:3]}")
    algo = run_join(stages, num_envs=4, seed=0)
    members = algo.dynamic_agents.members
    obs, _ = make_env("finding_home", capacity=8, members=members).reset(seed=3)
    before = greedy_actions(algo.env_runner.module, obs)
    path = algo.save_to_path(str((out / "roma_checkpoint").resolve()))
    algo.stop()
    restored = RoMA.from_checkpoint(path)
    same = greedy_actions(restored.env_runner.module, obs) == before
    print(f"   checkpoint {path}: restored with roster {restored.dynamic_agents.members} "
          f"(phase {restored.dynamic_agents.phase}), same actions: {same}")
    restored.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
