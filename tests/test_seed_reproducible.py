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


def _make_without_context(cfg):
    """A user's own env creator that hands the adapter the runner's index but not RLlib's
    env context (as `test_fault_tolerance` does): its seeds come from its arguments only
    (both copies here salt with (0, 0): no ``vector_index`` is given)."""
    from rllib_roma.envs import make_env
    from rllib_roma.envs.rllib_adapter import RLlibTeamEnv

    return RLlibTeamEnv(make_env("finding_home", **dict(cfg)),
                        worker_index=getattr(cfg, "worker_index", 0))


def _weights_digest(algo, parameters_only=False) -> str:
    """All learner modules' state (weights, targets, counters), or only their parameters."""
    import hashlib

    from roma_helpers import local_learner

    module = local_learner(algo).module
    h = hashlib.sha256()
    for mid in sorted(module.keys()):
        tensors = (dict(module[mid].named_parameters()) if parameters_only
                   else module[mid].state_dict())
        for name, t in sorted(tensors.items()):
            h.update(mid.encode() + name.encode() + t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("env", ["finding_home", "finding_home_without_context"])
def test_a_seeded_run_trains_the_same_weights_whatever_the_process_built_before(
        ray_session, env):
    """The first, second and third seeded build of one process train bitwise the same
    weights, with other envs and adapters built in between: env seeds come from the config
    seed, the runner's index and the copy's, never from a per-process count. Before the fix
    an adapter built without RLlib's env context took its copy number from such a count
    (``_instance_counter``), and ``finding_home_without_context`` trained other weights in
    each build."""
    from ray.tune.registry import register_env
    from rllib_roma.envs import make_env, make_rllib_env
    from rllib_roma.envs.rllib_adapter import RLlibParallelEnv

    import rllib_roma

    register_env("finding_home_without_context", _make_without_context)

    def seeded_run() -> tuple[str, str, str]:
        algo = (rllib_roma.RoMAConfig()
                .environment(env, env_config={"num_green": 2, "num_red": 2, "capacity": 3})
                .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
                .training(train_batch_size_per_learner=32,
                          num_steps_sampled_before_learning_starts=50, env_steps_per_cycle=50,
                          critic_updates_per_cycle=2, **TINY)
                .debugging(seed=7)).build_algo()
        try:
            built = _weights_digest(algo, parameters_only=True)
            for _ in range(3):
                algo.train()
            return built, _weights_digest(algo, parameters_only=True), _weights_digest(algo)
        finally:
            algo.stop()

    runs = []
    for _ in range(3):
        runs.append(seeded_run())
        make_rllib_env("finding_home", {})                  # other envs in between, which
        RLlibParallelEnv(make_env("finding_home"))          # a per-process count would see
        RLlibParallelEnv(make_env("finding_home"), worker_index=1)
    (built, trained, _), *_ = runs
    assert trained != built                                 # the learner did update
    assert runs[0] == runs[1] == runs[2], runs


def test_an_adapter_without_env_context_seeds_from_its_arguments_only():
    """Built without RLlib's env context, an adapter derives its env seeds from
    ``worker_index`` and ``vector_index`` alone: the same arguments give the same seeds
    however many adapters the process built before, other arguments other seeds."""
    from rllib_roma.envs import make_env, make_rllib_env
    from rllib_roma.envs.rllib_adapter import RLlibParallelEnv, RLlibTeamEnv

    def seed_of(cls=RLlibTeamEnv, **indices):
        return cls(make_env("finding_home"), **indices)._derive_seed(11)

    first = seed_of(worker_index=2, vector_index=1)
    for _ in range(3):
        seed_of()
        seed_of(RLlibParallelEnv, worker_index=2, vector_index=1)
        make_rllib_env("finding_home", {})
    assert seed_of(worker_index=2, vector_index=1) == first
    assert seed_of(RLlibParallelEnv, worker_index=2, vector_index=1) == first
    assert seed_of() == seed_of(worker_index=0, vector_index=0)
    others = {seed_of(worker_index=2), seed_of(worker_index=1, vector_index=1),
              seed_of(worker_index=2, vector_index=2)}
    assert first not in others and len(others) == 3
