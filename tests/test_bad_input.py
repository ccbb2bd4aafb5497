"""Every bad input raises one ValueError naming the bad value, and the env stays usable."""

import pytest
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv, make_env


def _still_usable(env):
    before = list(env.members)
    obs, _ = env.reset(seed=0)
    assert env.agents == before and set(obs) == set(before)
    env.step({a: 0 for a in env.agents})


@pytest.mark.parametrize("kwargs,needle", [
    ({"num_green": 9}, "capacity 8"),
    ({"num_red": 3, "capacity": 2}, "exceeds its capacity 2"),
    ({"num_green": -1}, "-1"),
    ({"num_green": 0, "num_red": 0}, "no agent"),
    ({"capacity": 0}, "capacity for team 'green' is 0"),
    ({"capacity": {"blue": 3}}, "unknown team(s) ['blue']"),
    ({"max_cycles": 0}, "max_cycles is 0"),
    ({"dropout_prob": 1.5}, "dropout_prob is 1.5"),
    ({"render_mode": "ascii"}, "render_mode 'ascii'"),
    ({"collision_penalty": -1}, "collision_penalty is -1"),
])
def test_bad_constructor_arguments(kwargs, needle):
    with pytest.raises(ValueError) as err:
        FindingHomeEnv(**kwargs)
    assert needle in str(err.value)


def test_unknown_env_name():
    with pytest.raises(ValueError, match="unknown env 'finding_hom'.*finding_home"):
        make_env("finding_hom")


def test_predator_prey_bad_counts():
    with pytest.raises(ValueError, match="team size 9 for 'predator' exceeds its capacity 8"):
        PredatorPreyEnv(num_predators=9)
    with pytest.raises(ValueError, match="num_obstacles is -2"):
        PredatorPreyEnv(num_obstacles=-2)


@pytest.mark.parametrize("call,needle", [
    (lambda env: env.add_agent("blue"), "unknown team 'blue'; allowed teams: ['green', 'red']"),
    (lambda env: env.remove_agent("green_1"), "'green_1': it is not in the roster"),
    (lambda env: env.remove_agent("purple_0"), "unknown agent id 'purple_0'"),
    (lambda env: env.add_agent("red"), "it has 2 of 2 slots filled"),
])
def test_bad_roster_calls_leave_env_usable(call, needle):
    env = FindingHomeEnv(num_green=1, num_red=2, capacity=2)
    env.reset(seed=0)
    with pytest.raises(ValueError) as err:
        call(env)
    assert needle in str(err.value)
    _still_usable(env)


def test_cannot_remove_the_last_agent():
    env = FindingHomeEnv(num_green=1, num_red=0)
    with pytest.raises(ValueError, match="last agent in the roster"):
        env.remove_agent("green_0")
    _still_usable(env)


def test_mid_episode_join_explains_rllib_rule_when_only_used_slots_remain():
    env = FindingHomeEnv(num_green=2, num_red=1, capacity=2)
    env.reset(seed=0)
    env.remove_agent("green_1")
    with pytest.raises(ValueError, match="rejoin within one episode"):
        env.add_agent("green", mid_episode=True)
    env.step({a: 0 for a in env.agents})
    assert env.add_agent("green") == "green_1"     # fine at the next reset
    _still_usable(env)


@pytest.mark.parametrize("schedule,needle", [
    ({"at_episode": 1}, "must be a list"),
    ([{"at_episode": 1}], "needs a 'join' or a 'leave'"),
    ([{"join": {"green": 1}}], "needs an 'at_episode'"),
    ([{"at_episode": -1, "join": {"green": 1}}], "at_episode=-1"),
    ([{"at_episode": 1, "at_step": 25, "join": {"green": 1}}], "at_step=25"),
    ([{"at_episode": 1, "join": {"blue": 1}}], "unknown team 'blue'"),
    ([{"at_episode": 1, "join": {"green": 0}}], "join['green']=0"),
    ([{"at_episode": 1, "leave": "red_1"}], "'leave' must be a list"),
    ([{"at_episode": 1, "leave": ["red_9"]}], "unknown agent id 'red_9'"),
    ([{"at_episode": 1, "leave": ["red_3"]}], "cannot remove 'red_3'"),
    ([{"at_episode": 1, "join": {"green": 7}}], "above its capacity 8"),
    ([{"at_episode": 1, "when": 3, "join": {"green": 1}}], "unknown key(s) ['when']"),
    ([{"at_episode": 1, "leave": ["green_0", "green_1", "red_0", "red_1"]}],
     "leaves the roster empty"),
])
def test_malformed_schedule_entries(schedule, needle):
    with pytest.raises(ValueError) as err:
        FindingHomeEnv(schedule=schedule)
    assert needle in str(err.value)


def test_bad_action_is_rejected_with_the_allowed_range():
    env = FindingHomeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 7 for 'green_0' is not allowed; allowed: 0..4"):
        env.step({"green_0": 7})
    pos = env._bodies["green_0"].state.p_pos.copy()
    assert env.steps == 0                           # nothing moved, the step can be redone
    env.step({"green_0": 0})
    assert env.steps == 1 and (env._bodies["green_0"].state.p_pos == pos).all()
