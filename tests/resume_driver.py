"""A small seeded RoMA run in its own process, for tests/test_resume.py (a driver that is
SIGKILLed, a run resumed from a checkpoint in a fresh process).

    python tests/resume_driver.py OUT_DIR --iterations N [--checkpoint-at I ...]
                                  [--checkpoint-every] [--restore CHECKPOINT]
                                  [--no-checkpoint-replay] [--search]

After every iteration it appends one JSON line to OUT_DIR/log.jsonl: the iteration, phase,
few-shot episodes left, frozen modules, replay rows, losses, and the checkpoint written
then (saved to a temporary folder, then renamed: a kill never leaves half a checkpoint).
With ``--restore`` the first line (iteration "restored") describes the restored state
before any training. At the end the learner's weights go to OUT_DIR/weights.npz.
"""

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from roma_helpers import TINY, local_learner  # noqa: E402

#: Learning starts after 3 iterations (300 rows), the join comes after 4, then a long
#: few-shot phase.
SCHEDULE = [{"at_episode": 16, "join": {"green": 1}}]


def config(checkpoint_replay: bool, search: bool = False):
    """``search``: the newcomer's start comes from the default start search (parallel,
    12 episodes: 3 options, 4 episodes each), under way for 3 iterations after the join."""
    from rllib_roma import RoMAConfig

    return (RoMAConfig()
            .environment("finding_home", env_config={"num_green": 1, "num_red": 1,
                                                     "capacity": 3, "schedule": SCHEDULE})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
            .training(num_steps_sampled_before_learning_starts=300,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=1,
                      checkpoint_replay=checkpoint_replay, **TINY)
            .dynamic_agents(few_shot_episodes=400,
                            new_agent_init="search" if search else "all_mean",
                            init_search_total_episodes=12)
            .debugging(seed=3))


def describe(algo, iteration, result=None, checkpoint=None) -> dict:
    dyn = algo.dynamic_agents
    learner = local_learner(algo)
    losses = (result or {}).get("learners", {}).get("__shared__", {})
    return {"iteration": iteration, "phase": dyn.phase, "members": dyn.members,
            "few_shot_episodes_left": dyn.remaining_few_shot_episodes(),
            "episodes": dyn.episodes, "frozen": sorted(learner.frozen_module_ids()),
            "replay_rows": len(algo.replay),
            "critic_updates": int(learner.module.shared.critic_update_count.item()),
            "critic_loss": float(losses["critic_loss"]) if "critic_loss" in losses else None,
            "checkpoint_replay_mb": algo.checkpoint_replay_mb,
            "checkpoint": checkpoint, "pid": os.getpid(),
            "search": None if dyn.search is None else dyn.search.get_state(),
            "init_search": [{k: e.get(k) for k in ("chosen", "returns")}
                            for e in dyn.events if e.get("event") == "init_search"]}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("out")
    p.add_argument("--iterations", type=int, required=True)
    p.add_argument("--checkpoint-at", type=int, nargs="*", default=[])
    p.add_argument("--checkpoint-every", action="store_true")
    p.add_argument("--restore")
    p.add_argument("--no-checkpoint-replay", action="store_true")
    p.add_argument("--search", action="store_true")
    args = p.parse_args()
    import numpy as np
    import torch

    import rllib_roma  # noqa: F401
    from rllib_roma import RoMA
    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(1)
    init_ray(num_cpus=1, logging_level="ERROR", log_to_driver=False)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "log.jsonl"

    def write(line):
        with log.open("a") as f:
            f.write(json.dumps(line) + "\n")

    if args.restore:
        algo = RoMA.from_checkpoint(args.restore)
        write(describe(algo, "restored"))
    else:
        algo = config(not args.no_checkpoint_replay, args.search).build_algo()
    for _ in range(args.iterations):
        result = algo.train()
        it = algo.training_iteration
        checkpoint = None
        if args.checkpoint_every or it in args.checkpoint_at:
            tmp = out / f".tmp_ckpt_{it}"
            algo.save_to_path(str(tmp))
            checkpoint = str(out / f"ckpt_{it}")
            os.rename(tmp, checkpoint)
        write(describe(algo, it, result, checkpoint))
    state = local_learner(algo).module.get_state()
    np.savez(out / "weights.npz", **{f"{m}/{k}": v for m, sd in state.items()
                                    for k, v in sd.items()})
    algo.stop()


if __name__ == "__main__":
    main()
