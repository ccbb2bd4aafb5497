"""RoMA on a real two-node Ray cluster, on loopback: env runners on the second node, agents
join and leave, and the second node's runners hold every module, the learner's weights and
the roster.

The cluster is `ray.cluster_utils.Cluster` (a head and a worker raylet, 1 CPU and a custom
resource each) in a child process: the test session's own Ray (conftest.py) cannot share a
process with a second Ray. The child prints one JSON line that the test checks.
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

SECOND_NODE = "second_node"


def child() -> dict:
    import numpy as np
    import ray
    from ray.cluster_utils import Cluster
    from roma_helpers import TINY, local_learner

    from rllib_roma import RoMAConfig
    from rllib_roma.ray_setup import init_ray

    t0 = time.perf_counter()
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "resources": {"head_node": 1}, "include_dashboard": False})
    second = cluster.add_node(num_cpus=1, resources={SECOND_NODE: 1})
    cluster.wait_for_nodes()
    # As a user's script would: RAY_ADDRESS names the cluster, and the sizes that
    # `ray.init` refuses for a running cluster are dropped (`init_ray`).
    os.environ["RAY_ADDRESS"] = cluster.address
    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    t_up = time.perf_counter() - t0
    out = {"address": cluster.address, "second_node": second.node_id,
           "address_file": ray._common.utils.get_ray_address_file(None),
           "node_ips": sorted({n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]}),
           "num_nodes": sum(n["Alive"] for n in ray.nodes())}
    algo = (RoMAConfig()
            .environment("finding_home", env_config={"num_green": 1, "num_red": 1,
                                                     "capacity": 4})
            .env_runners(num_env_runners=1, num_envs_per_env_runner=2,
                         custom_resources_per_env_runner={SECOND_NODE: 1})
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(few_shot_episodes=4, new_agent_init="all_mean")
            .debugging(seed=0)).build_algo()
    t_build = time.perf_counter() - t0 - t_up
    try:
        t1 = time.perf_counter()
        while len(algo.replay) < 100:
            algo.train()
        joined = algo.add_agents("green")
        algo.train()
        algo.remove_agents(["red_0"], mid_episode=False)
        algo.train()
        t_train = time.perf_counter() - t1

        def on_runner(runner):
            import ray as _ray

            envs = [e.unwrapped.par_env for e in runner.env.envs]
            return {"node": _ray.get_runtime_context().get_node_id(),
                    "modules": sorted(runner.module.keys()),
                    "weights": {m: {k: v.detach().numpy().copy()
                                    for k, v in runner.module[m].state_dict().items()}
                                for m in runner.module.keys()},
                    "members": [sorted(e.members) for e in envs]}

        runners = algo.env_runner_group.foreach_env_runner(on_runner, local_env_runner=False)
        learner = local_learner(algo).module
        same = all(
            np.array_equal(w, learner[m].state_dict()[k].detach().numpy())
            for r in runners for m, ws in r["weights"].items() for k, w in ws.items()
            if k in learner[m].state_dict())
        out.update({
            "joined": joined, "learner_modules": sorted(learner.keys()),
            "runners": [{k: v for k, v in r.items() if k != "weights"} for r in runners],
            "runner_weights_equal_learner": bool(same),
            "roster": algo.dynamic_agents.members,
            "seconds": {"cluster_up": round(t_up, 1), "build_algo": round(t_build, 1),
                        "train_join_leave": round(t_train, 1)}})
    finally:
        t2 = time.perf_counter()
        algo.stop()
        ray.shutdown()
        cluster.shutdown()
        out.setdefault("seconds", {})["teardown"] = round(time.perf_counter() - t2, 1)
    return out


def test_env_runners_on_a_second_node_get_joins_leaves_and_weights(tmp_path):
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent),
                                          os.environ.get("PYTHONPATH", "")])}
    env.pop("RAY_ADDRESS", None)
    # `ray.cluster_utils.Cluster` (ray 2.60) writes its address to
    # $RAY_TMPDIR/ray/ray_current_cluster, and while it runs every `ray.init()` on this
    # machine joins it: the suite's other worker (pytest -n 2) or a benchmark would. A
    # private temp dir (short: Ray's socket paths must stay under ~107 characters) keeps
    # the cluster to itself.
    env["RAY_TMPDIR"] = private_tmp = tempfile.mkdtemp(prefix="roma-cluster-", dir="/tmp")
    try:
        proc = subprocess.run([sys.executable, __file__], capture_output=True, text=True,
                              timeout=420, env=env, cwd=tmp_path)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"the cluster run took over 420 s: {e.stderr[-3000:] if e.stderr else ''}")
    finally:
        shutil.rmtree(private_tmp, ignore_errors=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and lines, proc.stderr[-4000:]
    out = json.loads(lines[-1])
    print(json.dumps(out["seconds"]))

    assert out["num_nodes"] == 2 and out["node_ips"] == ["127.0.0.1"]     # loopback only
    assert out["address"].startswith("127.0.0.1:")
    assert out["address_file"].startswith(private_tmp + os.sep)   # not the machine's /tmp/ray
    (runner,) = out["runners"]
    assert runner["node"] == out["second_node"]           # placed by the custom resource
    assert out["joined"] == ["green_1"]
    # Runners also hold the env-started newcomers' placeholder (no learner twin).
    assert runner["modules"] == sorted([*out["learner_modules"], "__newcomer__"])
    assert "green_1" in runner["modules"]
    assert out["runner_weights_equal_learner"]
    assert out["roster"] == ["green_0", "green_1"]
    assert runner["members"] and all(m == ["green_0", "green_1"] for m in runner["members"])


if __name__ == "__main__":
    print(json.dumps(child()))
