"""The README's main job: the environments, then a short RoMA training run.

1. Plays Finding Home (2 green + 2 red) and Predator-Prey (3 predators, 1 prey) with the
   scripted and the random policy, prints mean returns, shows a roster change mid-episode
   and saves a rendered frame of each env.
2. Trains RoMA (paper settings) on Finding Home 2g2r for ``--train-iters`` iterations of
   100 env steps (4 episodes each) on a local, embedded Ray, printing a progress line per
   iteration and the greedy policy's normalized score every 50 iterations (it first dips,
   then passes 0.8 around 1000-1300 episodes in `benchmarks/learn_fixed_team.py`), then
   checks a checkpoint round trip. About 5 minutes on 2 cores.

    python -m rllib_roma.demo [--episodes 20] [--train-iters 350] [--out demo_output]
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
    parser.add_argument("--train-iters", type=int, default=350)
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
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
    if args.train_iters > 0:
        train_demo(args.train_iters, out)
    print("done")


def train_demo(iters: int, out: Path):
    import ray

    from rllib_roma import RoMA, RoMAConfig
    from rllib_roma.anchors import normalized_score
    from rllib_roma.callbacks import ProgressLine
    from rllib_roma.evaluation import evaluate, greedy_actions

    env_config = {"num_green": 2, "num_red": 2}
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    config = (RoMAConfig().environment("finding_home", env_config=env_config)
              .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
              .callbacks(ProgressLine).debugging(seed=0))
    algo = config.build_algo()

    def score():
        r = evaluate(algo.learner_group._learner.module, "finding_home", env_config,
                     episodes=10)["team_return"]["green"]
        return r, normalized_score("finding_home", "2g2r", r)

    r0, s0 = score()
    print(f"== RoMA on finding_home 2g2r: {iters} iterations of 100 env steps")
    for i in range(1, iters + 1):
        algo.train()
        if i % 50 == 0:
            r, sc = score()
            print(f"   after {4 * i} episodes: greedy team return {r:.1f}, normalized {sc:.3f}")
    r1, s1 = score()
    print(f"   greedy team return {r0:.1f} -> {r1:.1f}; normalized score {s0:.3f} -> {s1:.3f} "
          "(0 = random, 1 = scripted)")
    obs, _ = make_env("finding_home", **env_config).reset(seed=3)
    before = greedy_actions(algo.env_runner.module, obs)
    path = algo.save_to_path(str((out / "roma_checkpoint").resolve()))
    algo.stop()
    restored = RoMA.from_checkpoint(path)
    same = greedy_actions(restored.env_runner.module, obs) == before
    restored.stop()
    print(f"   checkpoint {path}: restored, same actions: {same}")
    ray.shutdown()


if __name__ == "__main__":
    main()
