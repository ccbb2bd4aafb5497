"""Env runners that crash during a few-shot phase, after agents joined: training goes on,
and the restarted runner holds every module, the learner's weights and the current roster
before it samples again; no replay row comes from a half episode (issue 13, part 2)."""

import time

import numpy as np
import ray
from ray.rllib.callbacks.callbacks import RLlibCallback
from rllib_roma.envs.finding_home import FindingHomeEnv
from roma_helpers import TINY, changed, local_learner, snapshot, train_until_learning

from rllib_roma import SHARED_MODULE_ID, RoMAConfig

FH = {"num_green": 1, "num_red": 1, "capacity": 4}
RESTARTS: list = []
#: Ray restarts the actor process; a loaded 2-core machine took up to 2-3 min.
RECOVERY_LIMIT_S = 300


def runner_view(runner):
    """What a runner holds: its node-local modules, weights and each env's roster."""
    return {"modules": sorted(runner.module.keys()),
            "weights": {m: {k: v.detach().numpy().copy()
                            for k, v in runner.module[m].state_dict().items()}
                        for m in runner.module.keys()},
            "members": [sorted(e.unwrapped.par_env.members) for e in runner.env.envs],
            "config_members": list(runner.config.env_config.get("members", [])),
            "acts_greedily": bool(getattr(runner.module, "search_acts_greedily", False)),
            "reset_seeds": [getattr(e.unwrapped.par_env, "_fixed_reset_seed", None)
                            for e in runner.env.envs]}


class RecordRestarts(RLlibCallback):
    """Runs after RLlib (and RoMA) restored a restarted runner, before it samples again."""

    def on_env_runners_recreated(self, *, algorithm, env_runner_group, env_runner_indices,
                                 is_evaluation, **kwargs):
        learner = local_learner(algorithm).module
        RESTARTS.append((env_runner_group.foreach_env_runner(
            runner_view, remote_worker_ids=list(env_runner_indices), local_env_runner=False),
            {m: {k: v.detach().numpy().copy() for k, v in learner[m].state_dict().items()}
             for m in learner.keys()}))


class StepFailsOnce(FindingHomeEnv):
    """Finding Home whose step raises once per process, at step 20, once ``armed`` (a class
    attribute, set inside the runner's process by the test)."""

    armed = False

    def step(self, actions):
        if self.steps == 20 and StepFailsOnce.armed:
            StepFailsOnce.armed = False
            raise RuntimeError("a user env's step failed")
        return super().step(actions)


def arm(runner):
    StepFailsOnce.armed = True


def build(env="finding_home", env_config=None, env_steps_per_cycle=100, **dynamic):
    return (RoMAConfig().environment(env, env_config=env_config or dict(FH))
            .env_runners(num_env_runners=1, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      env_steps_per_cycle=env_steps_per_cycle,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(**{"few_shot_episodes": 400, "new_agent_init": "all_mean",
                               **dynamic})
            .fault_tolerance(delay_between_env_runner_restarts_s=0.0)
            .callbacks(RecordRestarts)
            .debugging(seed=0)).build_algo()


def _rows_are_whole_episodes(algo):
    """Each replay row's step index is consistent: rows come from whole 25-step episodes
    (a half episode would leave a remainder)."""
    return len(algo.replay) % 25 == 0


def test_a_killed_env_runner_restarts_with_modules_weights_and_roster(ray_session):
    """Killed inside a parallel start search (greedy episodes on common reset seeds): the
    restarted runner also acts greedily and replays the search's seeds."""
    RESTARTS.clear()
    # A search long enough to outlast the restart.
    algo = build(new_agent_init="search", init_search_design="parallel",
                 init_search_total_episodes=5000)
    try:
        assert algo.config.restart_failed_env_runners                  # RoMA's default
        train_until_learning(algo)
        joined = algo.add_agents("green")
        algo.train()
        assert algo.dynamic_agents.phase == "few_shot"
        assert algo.dynamic_agents.search is not None
        lrn = local_learner(algo)
        frozen = {SHARED_MODULE_ID, "green_0", "red_0"}
        before, _ = snapshot(lrn)
        rows_before = len(algo.replay)

        (actor,) = algo.env_runner_group._worker_manager._actors.values()
        t0 = time.perf_counter()
        ray.kill(actor, no_restart=False)                            # Ray restarts it
        while not RESTARTS and time.perf_counter() - t0 < RECOVERY_LIMIT_S:
            algo.train()
        assert RESTARTS, f"the killed runner was not restored within {RECOVERY_LIMIT_S} s"
        print(f"recovered {time.perf_counter() - t0:.1f} s after the kill")
        (view,), learner_weights = RESTARTS[0]
        # Runners also hold the env-started newcomers' placeholder (no learner twin).
        assert view["modules"] == sorted([*lrn.module.keys(), "__newcomer__"])
        assert joined[0] in view["modules"]
        for m, ws in view["weights"].items():            # the learner's weights at that time
            for k, w in ws.items():
                np.testing.assert_array_equal(w, learner_weights[m][k])
        members = algo.dynamic_agents.members
        assert view["config_members"] == members
        assert view["members"] and all(m == members for m in view["members"])
        assert algo.dynamic_agents.search is not None                 # still searching
        assert view["acts_greedily"]
        seed = algo.dynamic_agents.search_runner_settings()["reset_seed"]
        assert view["reset_seeds"] == [seed + 1000 + k for k in range(2)]   # runner 1

        for _ in range(3):
            algo.train()                                              # training goes on
        assert len(algo.replay) > rows_before
        assert algo.dynamic_agents.phase == "few_shot"
        after, _ = snapshot(lrn)
        assert [m for m in changed(before, after) if m in frozen] == []   # bitwise frozen
        assert algo.env_runner_group.num_healthy_remote_workers() == 1
    finally:
        algo.stop()


def test_an_env_step_that_raises_rebuilds_the_env_and_drops_its_half_episode(ray_session):
    from ray.tune.registry import register_env
    from rllib_roma.envs.rllib_adapter import RLlibTeamEnv

    def make(cfg):
        return RLlibTeamEnv(StepFailsOnce(**dict(cfg)),
                            worker_index=getattr(cfg, "worker_index", 0))

    register_env("finding_home_step_fails_once", make)
    # 15 steps per env and cycle: step 20 is never in the cycle that began the episode, so
    # the failed env leaves a half episode on the driver, to be dropped, not replayed.
    algo = build("finding_home_step_fails_once", env_steps_per_cycle=30)
    try:
        train_until_learning(algo)
        algo.add_agents("green")
        algo.train()
        algo.env_runner_group.foreach_env_runner(arm, local_env_runner=False)
        failures = dropped = 0
        for _ in range(40):
            result = algo.train()
            failures = result["env_runners"].get("num_env_step_failures", failures)
            dropped = result["dropped_incomplete_episodes"]
            if dropped:
                break
        assert failures >= 1                                  # the step did raise
        assert algo.dynamic_agents.phase == "few_shot"
        assert dropped >= 1                                   # counted, not replayed
        assert _rows_are_whole_episodes(algo)
        assert algo.env_runner_group.num_healthy_remote_workers() == 1
        members = algo.dynamic_agents.members                 # rebuilt with today's roster
        (view,) = algo.env_runner_group.foreach_env_runner(runner_view, local_env_runner=False)
        assert all(m == members for m in view["members"]) and len(members) == 3
    finally:
        algo.stop()
