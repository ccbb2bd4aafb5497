"""Our vectorized contact forces equal mpe2's own double loop."""

import numpy as np
from mpe2._mpe_utils.core import World
from rllib_roma.envs import FindingHomeEnv, PredatorPreyEnv


def _forces(world, cls):
    p_force = [None] * len(world.entities)
    p_force = cls.apply_action_force(world, p_force)
    return cls.apply_environment_force(world, p_force)


def test_contact_forces_match_mpe2():
    for env in (FindingHomeEnv(num_green=8, num_red=8), PredatorPreyEnv(num_predators=6,
                                                                        num_prey=2)):
        rng = np.random.default_rng(0)
        for ep in range(5):
            env.reset(seed=ep)
            for body in env.world.agents:            # crowd them so contacts happen
                body.state.p_pos = rng.uniform(-0.3, 0.3, 2)
                body.action.u = rng.normal(size=2)
            ours = _forces(env.world, type(env.world))
            theirs = _forces(env.world, World)
            assert len(ours) == len(theirs)
            for a, b in zip(ours, theirs, strict=True):
                if b is None:
                    assert a is None
                else:
                    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
