"""Join, leave and dropout semantics, between episodes and mid-episode."""

import numpy as np
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv


def _stay(env):
    return {a: 0 for a in env.agents}


def test_join_between_episodes_takes_lowest_free_slot_at_next_reset():
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    aid = env.add_agent("green")
    assert aid == "green_2"
    assert aid not in env.agents                 # not in this episode
    obs, *_ = env.step(_stay(env))
    assert aid not in obs
    obs, _ = env.reset()
    assert aid in env.agents and aid in obs
    assert obs["red_0"]["mask"][env.roster.slot_index[aid]] == 1


def test_join_mid_episode_reports_agent_from_next_step():
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    env.step(_stay(env))
    aid = env.add_agent("red", mid_episode=True)
    assert aid == "red_2" and aid in env.agents
    # The joiner has no observation yet, so it sends no action in this step.
    actions = {a: 0 for a in env.agents if a != aid}
    obs, rew, term, trunc, _ = env.step(actions)
    assert aid in obs and rew[aid] == rew["green_0"] and not term[aid] and not trunc[aid]
    assert obs["green_0"]["mask"][env.roster.slot_index[aid]] == 1
    obs, rew, *_ = env.step(_stay(env))          # now it acts like anyone else
    assert aid in obs


def test_leave_mid_episode_delivers_final_obs_reward_and_terminated():
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    env.step({a: 2 for a in env.agents})
    final_pos = env._bodies["red_1"].state.p_pos.copy()
    env.remove_agent("red_1")
    assert "red_1" not in env.members
    obs, rew, term, trunc, info = env.step({a: 1 for a in env.agents})  # its action is ignored
    assert term["red_1"] and not trunc["red_1"] and info["red_1"]["left"] == "removed"
    slot = env.roster.slot_index["red_1"]
    np.testing.assert_allclose(obs["red_1"]["tokens"][slot, 0:2], final_pos, rtol=1e-6)
    assert rew["red_1"] == rew["green_0"]        # shared reward of that step
    assert "red_1" not in env.agents
    np.testing.assert_array_equal(env._bodies["red_1"].state.p_pos, final_pos)  # not simulated
    obs, *_ = env.step(_stay(env))
    assert "red_1" not in obs
    env.reset()
    assert "red_1" not in env.agents             # a removal is for good


def test_leave_between_episodes_and_rejoin_reuses_the_slot():
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    while env.agents:
        env.step(_stay(env))
    env.remove_agent("green_0")
    env.reset()
    assert env.agents == ["green_1", "red_0", "red_1"]
    assert env.add_agent("green") == "green_0"   # free again at the next reset
    env.reset()
    assert "green_0" in env.agents


def test_mid_episode_join_never_reuses_a_slot_used_in_the_same_episode():
    env = FindingHomeEnv(num_green=2, num_red=1, capacity=3)
    env.reset(seed=0)
    env.remove_agent("green_1")
    env.step(_stay(env))
    # green_1 played earlier in this episode: RLlib forbids the id rejoining.
    assert env.add_agent("green", mid_episode=True) == "green_2"


def test_dropout_goes_offline_mid_episode_and_returns_next_reset_same_id():
    env = FindingHomeEnv(num_green=4, num_red=4, dropout_prob=1.0)
    env.reset(seed=1)
    roster = list(env.agents)
    left_at = {}
    t = 0
    while env.agents:
        obs, rew, term, trunc, info = env.step(_stay(env))
        t += 1
        for a, done in term.items():
            if done:
                assert info[a]["left"] == "dropout"
                left_at[a] = t
    assert set(left_at) == set(roster)            # p = 1: everyone drops once
    assert all(1 < t_ <= 25 for t_ in left_at.values())
    env.reset()
    assert env.agents == roster                   # back, same ids
    assert env.members == roster


def test_dropout_rate_matches_probability():
    env = PredatorPreyEnv(num_predators=4, num_prey=2, dropout_prob=0.3)
    dropped = total = 0
    for ep in range(150):
        env.reset(seed=ep)
        total += len(env.agents)
        while env.agents:
            _, _, term, _, _ = env.step({a: 0 for a in env.agents})
            dropped += sum(term.values())
    assert abs(dropped / total - 0.3) < 0.05


def test_schedule_between_and_within_episodes():
    env = FindingHomeEnv(num_green=2, num_red=2, schedule=[
        {"at_episode": 1, "join": {"green": 1}},
        {"at_episode": 2, "at_step": 3, "leave": ["red_1"]},
        {"at_episode": 2, "at_step": 5, "join": {"red": 1}},
    ])
    env.reset(seed=0)
    assert env.agents == ["green_0", "green_1", "red_0", "red_1"]
    env.reset()
    assert env.agents == ["green_0", "green_1", "green_2", "red_0", "red_1"]
    env.reset()
    seen = []
    for _ in range(6):
        obs, _, term, _, info = env.step(_stay(env))
        seen.append((sorted(obs), {a for a, d in term.items() if d}))
    # at_step=3: gone after 3 steps, so the 4th step reports its termination.
    assert [t for _, t in seen] == [set(), set(), set(), {"red_1"}, set(), set()]
    assert "red_1" not in seen[4][0]
    assert "red_2" in seen[5][0] and "red_2" not in seen[4][0]   # joined after 5 steps
    env.reset()
    assert env.agents == ["green_0", "green_1", "green_2", "red_0", "red_2"]


def test_all_agents_leaving_ends_the_episode():
    env = FindingHomeEnv(num_green=1, num_red=1, dropout_prob=1.0)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        env.step(_stay(env))
        steps += 1
    assert steps < 25
    obs, _ = env.reset()
    assert set(obs) == {"green_0", "red_0"}
