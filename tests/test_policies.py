"""The scripted reference policies beat uniform random by a clear margin."""

import numpy as np
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv
from rllib_roma.envs.policies import random_actions, run_episode, scripted_actions


def _mean(env, policies, key, team, episodes=30):
    return float(np.mean([run_episode(env, policies, seed=s)[key][team] if team else
                          run_episode(env, policies, seed=s)[key] for s in range(episodes)]))


def test_finding_home_scripted_beats_random():
    env = FindingHomeEnv(num_green=2, num_red=2)
    scripted = _mean(env, {"green": scripted_actions, "red": scripted_actions},
                     "team_return", "green")
    rand = _mean(env, {"green": random_actions, "red": random_actions}, "team_return", "green")
    assert scripted > rand + 0.3 * abs(rand), (scripted, rand)


def test_predator_prey_scripted_predators_catch_and_scripted_prey_escape():
    env = PredatorPreyEnv()
    both = {"predator": scripted_actions, "prey": scripted_actions}
    rand_pred = {"predator": random_actions, "prey": scripted_actions}
    rand_prey = {"predator": scripted_actions, "prey": random_actions}
    touches_scripted = _mean(env, both, "touches", None)
    touches_random_pred = _mean(env, rand_pred, "touches", None)
    assert touches_scripted > touches_random_pred + 2.0
    assert _mean(env, both, "team_return", "predator") > \
        _mean(env, rand_pred, "team_return", "predator") + 20
    assert _mean(env, both, "team_return", "prey") > \
        _mean(env, rand_prey, "team_return", "prey") + 20


def test_scripted_policy_works_with_continuous_actions():
    env = FindingHomeEnv(continuous_actions=True)
    env.reset(seed=0)
    actions = scripted_actions(env)
    assert all(env.action_space(a).contains(x) for a, x in actions.items())
