"""A sha256 of every module's weights after a seeded 2g2r run with a join: the proof that a
refactor changed no numerics (run it before and after; the digests must match).

    python scripts/weights_fingerprint.py            # prints {"digest": ..., "modules": ...}

Seeded, ``num_env_runners=0`` (the driver steps the envs: one process, one RNG stream), so
two runs on one machine give bitwise the same weights. Across CPUs the kernels may differ.
"""

import hashlib
import json
import os
import sys

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import numpy as np  # noqa: E402
import ray  # noqa: E402
from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE  # noqa: E402

from rllib_roma import RoMAConfig  # noqa: E402


def fingerprint(iterations_before: int = 6, iterations_after: int = 10) -> dict:
    config = (RoMAConfig()
              .environment("finding_home",
                           env_config={"num_green": 2, "num_red": 2, "capacity": 3})
              .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
              .training(hidden_dim=16, embedding_dim=4, policy_feature_dim=16,
                        value_feature_dim=16, block_hidden_dim=16,
                        train_batch_size_per_learner=64, critic_updates_per_cycle=2,
                        num_steps_sampled_before_learning_starts=200)
              .dynamic_agents(few_shot_episodes=20, init_search_episodes=2)
              .debugging(seed=0))
    algo = config.build_algo()
    try:
        for _ in range(iterations_before):
            algo.train()
        joined = algo.add_agents("green")
        for _ in range(iterations_after):
            algo.train()
        state = algo.learner_group.get_state(
            components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}")
        weights = state[COMPONENT_LEARNER][COMPONENT_RL_MODULE]
        digest = hashlib.sha256()
        for mid in sorted(weights):
            for name in sorted(weights[mid]):
                digest.update(f"{mid}/{name}".encode())
                digest.update(np.asarray(weights[mid][name]).tobytes())
        return {"digest": digest.hexdigest(), "joined": joined, "modules": sorted(weights),
                "phase": algo.dynamic_agents.phase}
    finally:
        algo.stop()


if __name__ == "__main__":
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    print(json.dumps(fingerprint()))
    sys.stdout.flush()
    ray.shutdown()
