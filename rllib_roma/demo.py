"""The README's main job: both environments under the reference policies.

Plays Finding Home (2 green + 2 red) and Predator-Prey (3 predators, 1 prey, 2 obstacles)
with the scripted and the random policy, prints mean returns, shows a roster change
mid-episode, and saves one rendered frame of each env.

    python -m rllib_roma.demo [--episodes 20] [--out demo_output]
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
    print("done")


if __name__ == "__main__":
    main()
