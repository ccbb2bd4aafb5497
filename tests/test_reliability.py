"""Bad inputs that reach a running algorithm (issue 13, part 5; the full table with every
row's test is docs/reliability.md): a user env's bad observations and checkpoints that do
not fit. Each gets one ValueError that names the bad value; a refused restore changes
nothing."""

import numpy as np
import pytest
from ray.tune.registry import register_env
from rllib_roma.envs.finding_home import FindingHomeEnv
from rllib_roma.envs.rllib_adapter import RLlibTeamEnv
from roma_helpers import TINY, local_learner

from rllib_roma import MAACConfig, RoMA, RoMAConfig


class BadObservationAt(FindingHomeEnv):
    """Finding Home whose observations go bad from step 3 on: ``bad`` is "nan" (one token
    feature of green_0) or "shape" (a token short)."""

    def __init__(self, bad: str, **kwargs):
        super().__init__(**kwargs)
        self.bad = bad

    def step(self, actions):
        obs, *rest = super().step(actions)
        if self.steps >= 3 and "green_0" in obs:
            o = dict(obs["green_0"])
            if self.bad == "nan":
                o["tokens"] = o["tokens"].copy()
                o["tokens"][1, 2] = np.nan
            else:
                o["tokens"], o["mask"] = o["tokens"][:-1], o["mask"][:-1]
            obs = {**obs, "green_0": o}
        return (obs, *rest)


def _register(bad):
    name = f"finding_home_bad_obs_{bad}"
    register_env(name, lambda cfg: RLlibTeamEnv(BadObservationAt(bad, **dict(cfg))))
    return name


def config(env="finding_home", capacity=3):
    return (RoMAConfig().environment(env, env_config={"num_green": 1, "num_red": 1,
                                                      "capacity": capacity})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
            .training(num_steps_sampled_before_learning_starts=50,
                      train_batch_size_per_learner=16, **TINY)
            .debugging(seed=0))


@pytest.mark.parametrize("bad,needle", [
    ("nan", r"observation of agent 'green_0' holds NaN or inf \(tokens\(1, 2\)\)"),
    ("shape", r"observation of agent 'green_0' has tokens of shape \(\d+, \d+\) and mask "
              r"\(\d+,\); the env's observation space declares tokens"),
])
def test_a_user_envs_bad_observation_gets_one_clear_error(ray_session, bad, needle):
    algo = config(_register(bad)).build_algo()
    try:
        with pytest.raises(ValueError, match=needle):
            algo.train()
        assert len(algo.replay) == 0          # nothing of the bad episode reached replay
    finally:
        algo.stop()


@pytest.fixture(scope="module")
def checkpoints(ray_session, tmp_path_factory):
    """A MAAC checkpoint, and a RoMA one whose roster (3 green) needs capacity 3."""
    root = tmp_path_factory.mktemp("ckpts")
    maac = (MAACConfig().environment("finding_home", env_config={"num_green": 1,
                                                                 "num_red": 1})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
            .training(train_batch_size_per_learner=16)).build_algo()
    maac.save_to_path(str(root / "maac"))
    maac.stop()
    big = config(capacity=3).build_algo()
    big.add_agents("green", 2)
    big.save_to_path(str(root / "three_green"))
    big.stop()
    (root / "a_file").write_text("not a checkpoint")
    (root / "empty").mkdir()
    return root


@pytest.mark.parametrize("name,needle", [
    ("missing", r"checkpoint path '.*missing' does not exist"),
    ("a_file", r"checkpoint path '.*a_file' is a file; a checkpoint is the folder"),
    ("empty", r"'.*empty' is not an RLlib checkpoint of the new API stack: it has no "
              r"class_and_ctor_args.pkl"),
    ("maac", r"the checkpoint at '.*maac' is of algorithm MAAC, not RoMA; restore it with "
             r"MAAC.from_checkpoint"),
])
def test_from_checkpoint_refuses_what_is_not_a_roma_checkpoint(checkpoints, name, needle):
    with pytest.raises(ValueError, match=needle):
        RoMA.from_checkpoint(str(checkpoints / name))


@pytest.mark.parametrize("name,needle", [
    ("maac", r"is of algorithm MAAC, not RoMA"),
    ("three_green", r"the checkpoint's roster \['green_0', 'green_1', 'green_2', 'red_0'\] "
                    r"does not fit this algorithm's env \(slots per team: \{'green': 2, "
                    r"'red': 2\}\): unknown agent id 'green_2'"),
])
def test_a_refused_restore_changes_nothing_and_training_goes_on(checkpoints, name, needle):
    algo = config(capacity=2).build_algo()
    try:
        algo.train()
        before = {m: {k: np.array(v, copy=True) for k, v in s.items()} for m, s in
                  local_learner(algo).module.get_state().items()}
        with pytest.raises(ValueError, match=needle):
            algo.restore_from_path(str(checkpoints / name))
        after = local_learner(algo).module.get_state()
        assert sorted(after) == sorted(before)
        assert all(np.array_equal(before[m][k], after[m][k]) for m in before
                   for k in before[m])
        assert algo.dynamic_agents.members == ["green_0", "red_0"]
        algo.train()
    finally:
        algo.stop()


@pytest.mark.parametrize("order", ["env_config first", "dynamic_agents first"])
def test_a_schedule_given_twice_is_refused_by_the_second_builder_call(order):
    entry = [{"at_episode": 5, "join": {"green": 1}}]
    cfg = RoMAConfig().training(**TINY)
    steps = [lambda c: c.environment("finding_home", env_config={"schedule": entry}),
             lambda c: c.dynamic_agents(agent_schedule=entry)]
    first, second = steps if order == "env_config first" else steps[::-1]
    first(cfg)
    with pytest.raises(ValueError, match=r"a roster schedule is given twice "
                                         r"\(env_config\['schedule'\] and "
                                         r"dynamic_agents\(agent_schedule=...\)\); give one"):
        second(cfg)


@pytest.mark.parametrize("overlap", [True, False], ids=["sample_while_learning", "synchronous"])
def test_a_remote_runners_error_in_sample_stops_the_run_with_its_message(ray_session, overlap):
    """With a remote runner, RLlib's fault tolerance would log the error, restart the
    runner and go on without its sample; the run stops with the runner's message."""
    from rllib_roma.algorithms.roma.data.cycle_sampler import EnvRunnerSampleError

    algo = config(_register("nan")).env_runners(num_env_runners=1).training(
        sample_while_learning=overlap).build_algo()
    try:
        with pytest.raises(EnvRunnerSampleError,
                           match=r"env runner 1 failed while sampling: ValueError: observation "
                                 r"of agent 'green_0' holds NaN or inf \(tokens\(1, 2\)\)"):
            algo.train()
        assert len(algo.replay) == 0
        assert algo.env_runner_group.num_remote_worker_restarts() == 0
    finally:
        algo.stop()
