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
