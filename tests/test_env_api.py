"""PettingZoo's own API and determinism tests, with fixed and with changing rosters."""

import pytest
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv


def _changing(env_cls, first_team, first_agent):
    sched = [
        {"at_episode": 1, "join": {first_team: 1}},
        {"at_episode": 1, "at_step": 4, "join": {first_team: 1}},
        {"at_episode": 2, "at_step": 6, "leave": [first_agent]},
    ]
    return lambda: env_cls(dropout_prob=0.4, schedule=sched)


@pytest.mark.parametrize("env_fn", [
    lambda: FindingHomeEnv(),
    lambda: FindingHomeEnv(num_green=4, num_red=3, continuous_actions=True),
    lambda: PredatorPreyEnv(),
    lambda: PredatorPreyEnv(num_predators=6, num_prey=2, num_obstacles=3),
], ids=["fh_2g2r", "fh_4g3r_continuous", "pp_3v1", "pp_6v2"])
def test_parallel_api_and_seed_fixed_roster(env_fn, pettingzoo_checks):
    pettingzoo_checks(env_fn)


@pytest.mark.parametrize("env_fn", [
    _changing(FindingHomeEnv, "green", "green_0"),
    _changing(PredatorPreyEnv, "predator", "predator_0"),
], ids=["fh_changing", "pp_changing"])
def test_parallel_api_and_seed_changing_roster(env_fn, pettingzoo_checks):
    pettingzoo_checks(env_fn)
    # The roster really changed inside the API test's episodes.
    env = env_fn()
    env.reset(seed=0)
    start = len(env.agents)
    env.reset(seed=1)
    assert len(env.members) == start + 1


def test_state_has_fixed_shape_and_marks_presence():
    env = FindingHomeEnv(num_green=1, num_red=2, capacity=4)
    env.reset(seed=0)
    s = env.state()
    assert s.shape == env.state_space.shape == (8 * 5 + 2 * 2,)
    present = s[: 8 * 5].reshape(8, 5)[:, 0]
    assert present.tolist() == [1, 0, 0, 0, 1, 1, 0, 0]
