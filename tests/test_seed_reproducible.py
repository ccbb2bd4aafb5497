"""A seeded build gives the same weights in every process: modules are built (and the
baselines' encoders rebuilt on a join) in slot order from the seeded torch RNG, not in the
order of a Python set, which changes with PYTHONHASHSEED. Before the fix, MATD3Attention's
2g2r modules came out as green_1, green_0, red_1, red_0 under one hash seed and green_1,
red_0, green_0, red_1 under another, and so did different weights."""

import json
import os
import subprocess
import sys

import pytest

BUILD = r"""
import hashlib, json, sys
import torch
import rllib_roma

cfg = (getattr(rllib_roma, sys.argv[1])()
       .environment("finding_home", env_config={"num_green": 2, "num_red": 2, "capacity": 3})
       .training(**json.loads(sys.argv[2])))
cfg.validate()
torch.manual_seed(0)
module = cfg.get_multi_rl_module_spec().build()
h = hashlib.sha256()
for mid in sorted(module.keys()):
    for name, t in sorted(module[mid].state_dict().items()):
        h.update(mid.encode() + name.encode() + t.numpy().tobytes())
print(json.dumps({"order": list(module.keys()), "digest": h.hexdigest()}))
"""

TINY = {"hidden_dim": 16, "embedding_dim": 4, "policy_feature_dim": 16, "value_feature_dim": 16,
        "block_hidden_dim": 16}


def build(config_class: str, hash_seed: int) -> dict:
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    out = subprocess.run([sys.executable, "-c", BUILD, config_class, json.dumps(TINY)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("config_class", ["RoMAConfig", "MATD3AttentionConfig"])
def test_the_same_seed_builds_the_same_modules_under_any_hash_seed(config_class):
    runs = [build(config_class, s) for s in (1, 2)]
    assert runs[0]["order"] == ["__shared__", "green_0", "green_1", "red_0", "red_1"]
    assert all(r == runs[0] for r in runs), runs


def test_a_second_seeded_algorithm_in_one_process_plays_the_same_episodes(ray_session):
    """Env copies are numbered on RLlib's env context (`rllib_adapter.copy_index`), not by
    how many envs the process built before: a join run that followed another in one process
    gave other results (MATD3Attention 3g3r seed 10: weights digest 71413658 against
    92d4aa6a in a fresh process)."""
    import numpy as np
    from rllib_roma.envs import make_rllib_env

    import rllib_roma

    def first_observations():
        algo = (rllib_roma.RoMAConfig()
                .environment("finding_home",
                             env_config={"num_green": 2, "num_red": 2, "capacity": 3})
                .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
                .training(**TINY).debugging(seed=5)).build_algo()
        try:
            runner = algo.env_runner
            obs, _ = runner.env.reset(seed=runner._seed)       # as its first sample does
            return [np.concatenate([np.ravel(o["tokens"]) for _, o in sorted(copy.items())])
                    for copy in obs]
        finally:
            algo.stop()

    first = first_observations()
    make_rllib_env("finding_home", {})        # the process builds other envs in between
    second = first_observations()
    assert len(first) == 2 and not np.array_equal(first[0], first[1])   # copies differ
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))
