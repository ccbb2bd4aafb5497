"""A scripted (privileged) simple_spread policy: the normalized score's upper anchor on
the wrapped mpe2 scenario, as `policies.scripted_actions` is on the bundled envs.

It reads mpe2's world state, not the observations: all agents share one optimal
assignment of agents to landmarks (least total distance, by brute force over the
permutations: 720 at N = 6), and each takes the action whose two-step lookahead lands
nearest its landmark (the bundled envs' scripted rule).
"""

from __future__ import annotations

import itertools

import numpy as np

#: mpe2's discrete actions: stay, left, right, down, up.
DIRECTIONS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], np.float64)


def spread_assignment(agent_pos: np.ndarray, landmark_pos: np.ndarray) -> tuple[int, ...]:
    """Landmark of each agent in the assignment with the least total distance."""
    dist = np.linalg.norm(agent_pos[:, None] - landmark_pos[None], axis=-1)
    n = len(agent_pos)
    return min(itertools.permutations(range(len(landmark_pos)), n),
               key=lambda perm: dist[np.arange(n), list(perm)].sum())


def spread_scripted_actions(env) -> dict:
    """One action per live agent of an `EntityTokenWrapper` around simple_spread."""
    if getattr(env, "scenario_name", None) != "simple_spread":
        raise ValueError("spread_scripted_actions plays simple_spread only; got "
                         f"{getattr(env, 'scenario_name', type(env).__name__)!r}")
    raw = env.unwrapped
    world = raw.world
    agents = world.agents
    pos = np.array([a.state.p_pos for a in agents])
    vel = np.array([a.state.p_vel for a in agents])
    targets = np.array([lm.state.p_pos for lm in world.landmarks])[
        list(spread_assignment(pos, np.array([lm.state.p_pos for lm in world.landmarks])))]
    out = {}
    for i, agent in enumerate(agents):
        if agent.name not in env.agents:
            continue
        accel = 5.0 if agent.accel is None else agent.accel
        p1 = pos[i] + vel[i] * world.dt
        v1 = vel[i] * (1 - world.damping) + DIRECTIONS * accel / agent.mass * world.dt
        k = int(np.argmin(np.linalg.norm(p1 + v1 * world.dt - targets[i], axis=1)))
        if raw.continuous_actions:
            a = np.zeros(5, np.float32)
            a[k] = 1.0
            out[agent.name] = a
        else:
            out[agent.name] = k
    return out
