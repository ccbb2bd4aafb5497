"""Entity tokens: fixed shape, correct mask, correct content, no own-team leak."""

import numpy as np
import pytest
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv


@pytest.mark.parametrize("g,r", [(1, 1), (2, 2), (4, 3), (8, 8)])
def test_observation_shape_does_not_depend_on_agents_present(g, r):
    env = FindingHomeEnv(num_green=g, num_red=r, capacity=8)
    obs, _ = env.reset(seed=0)
    for aid in env.agents:
        assert obs[aid]["tokens"].shape == (16 + 2, env.layout.token_dim)
        assert env.observation_space(aid).contains(obs[aid])
    # Every slot, present or not, has the very same space.
    assert len({id(env.observation_space(a)) for a in env.possible_agents}) == 1


def test_mask_marks_present_agents_and_landmarks_only():
    env = PredatorPreyEnv(num_predators=2, num_prey=1, num_obstacles=2, capacity=3)
    obs, _ = env.reset(seed=0)
    expected = [1, 1, 0, 1, 0, 0, 1, 1]     # predator_0..2, prey_0..2, 2 obstacles
    for aid in env.agents:
        assert obs[aid]["mask"].tolist() == expected
        absent = np.array(expected) == 0
        assert not obs[aid]["tokens"][absent].any()


def test_token_content_relative_to_observer():
    env = FindingHomeEnv(num_green=1, num_red=1, capacity=2)
    obs, _ = env.reset(seed=0)
    f = env.layout.fields
    g, r = env._bodies["green_0"].state, env._bodies["red_0"].state
    tok = obs["green_0"]["tokens"]
    slot_g, slot_r = env.roster.slot_index["green_0"], env.roster.slot_index["red_0"]
    np.testing.assert_allclose(tok[slot_g, f["pos"]], g.p_pos, rtol=1e-6)   # own: absolute
    np.testing.assert_allclose(tok[slot_r, f["pos"]], r.p_pos - g.p_pos, rtol=1e-6)
    assert tok[slot_g, f["is_self"]].item() == 1 and tok[slot_r, f["is_self"]].item() == 0
    red_home = env.layout.num_agent_slots + 1       # tokens: 4 slots, home_green, home_red
    np.testing.assert_allclose(tok[red_home, f["pos"]],
                               env.world.landmarks[1].state.p_pos - g.p_pos, rtol=1e-6)
    assert tok[red_home, f["colour"]].tolist() == [0, 1]   # a home shows its colour
    assert tok[red_home, f["kind"]].tolist() == [0, 1]     # kinds: agent, home


def test_observation_does_not_reveal_own_team():
    """A green and a red agent in the same spot see the same tokens, up to which slot is
    flagged as 'self': nothing in the content says which colour the observer is."""
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    env._bodies["red_1"].state.p_pos = env._bodies["green_0"].state.p_pos.copy()
    env._bodies["red_1"].state.p_vel = env._bodies["green_0"].state.p_vel.copy()
    obs = env._observations(["green_0", "red_1"])
    a, b = obs["green_0"]["tokens"], obs["red_1"]["tokens"]
    sg, sr = env.roster.slot_index["green_0"], env.roster.slot_index["red_1"]
    b_swapped = b.copy()
    b_swapped[[sg, sr]] = b[[sr, sg]]
    np.testing.assert_array_equal(a, b_swapped)
    # And the agent tokens carry no colour field at all.
    colour = env.layout.fields["colour"]
    assert not a[: env.layout.num_agent_slots, colour].any()


def test_absent_agent_is_masked_after_it_leaves():
    env = FindingHomeEnv(num_green=2, num_red=2)
    env.reset(seed=0)
    env.remove_agent("red_1")
    obs, *_ = env.step({a: 0 for a in env.agents})
    s = env.roster.slot_index["red_1"]
    for aid in ("green_0", "green_1", "red_0"):
        assert obs[aid]["mask"][s] == 0 and not obs[aid]["tokens"][s].any()
