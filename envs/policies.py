"""Reference policies: scripted (privileged, reads the env's state) and uniform random.

They fix the two ends of the normalized score used by later benchmarks,
``(R - R_random) / (R_scripted - R_random)``, and check the envs reward what they should.

The scripted controllers pick, for each agent, the discrete action whose predicted position
two physics steps ahead (mpe2's integrator: p += v·dt, then v ← v·(1-damping) + a·dt) is
best: nearest to its own home (Finding Home), nearest to the nearest prey's predicted
position (predators), or farthest from the predators while inside the arena (prey).
"""

from __future__ import annotations

import numpy as np

from .base import _DIRECTIONS, NUM_ACTIONS, TeamParticleEnv
from .finding_home import FindingHomeEnv
from .predator_prey import PredatorPreyEnv, out_of_bounds_penalty


def _lookahead(env: TeamParticleEnv, aid: str) -> np.ndarray:
    """Predicted position two steps ahead for each of the 5 actions, shape (5, 2)."""
    body = env._bodies[aid]
    w = env.world
    accel = 5.0 if body.accel is None else body.accel
    p, v = body.state.p_pos, body.state.p_vel
    p1 = p + v * w.dt
    v1 = v * (1 - w.damping) + _DIRECTIONS * accel / body.mass * w.dt
    if body.max_speed is not None:
        speed = np.linalg.norm(v1, axis=1, keepdims=True)
        v1 = np.where(speed > body.max_speed, v1 / np.maximum(speed, 1e-12) * body.max_speed, v1)
    return p1 + v1 * w.dt


def _as_env_action(env: TeamParticleEnv, k: int):
    if env.continuous_actions:
        a = np.zeros(NUM_ACTIONS, np.float32)
        a[k] = 1.0
        return a
    return int(k)


def scripted_actions(env: TeamParticleEnv) -> dict:
    """One action per agent in ``env.agents`` (those still in the physics)."""
    ids = [a for a in env.agents if a in env._in_physics]
    if isinstance(env, FindingHomeEnv):
        return {a: _as_env_action(env, int(np.argmin(
            np.linalg.norm(_lookahead(env, a) - env.home_position(a), axis=1)))) for a in ids}
    if isinstance(env, PredatorPreyEnv):
        predators, prey = env._split(env._in_physics)
        dt = env.world.dt
        prey_next = np.array([env._bodies[q].state.p_pos + 2 * dt * env._bodies[q].state.p_vel
                              for q in prey]).reshape(-1, 2)
        pred_pos = env._positions(predators)
        out = {}
        for a in ids:
            cand = _lookahead(env, a)                                     # (5, 2)
            if env.team_of(a) == "predator":
                if len(prey) == 0:
                    out[a] = _as_env_action(env, 0)
                    continue
                d = np.linalg.norm(cand[:, None] - prey_next[None], axis=-1).min(axis=1)
                out[a] = _as_env_action(env, int(np.argmin(d)))
            else:
                if len(predators) == 0:
                    score = -out_of_bounds_penalty(cand)
                else:
                    d = np.linalg.norm(cand[:, None] - pred_pos[None], axis=-1)
                    score = np.log(d).sum(axis=1) - 5.0 * out_of_bounds_penalty(cand)
                out[a] = _as_env_action(env, int(np.argmax(score)))
        return out
    raise ValueError(f"no scripted policy for {type(env).__name__}; allowed: Finding Home, "
                     "Predator-Prey")


def random_actions(env: TeamParticleEnv) -> dict:
    return {a: env.action_space(a).sample() for a in env.agents if a in env._in_physics}


def run_episode(env: TeamParticleEnv, policy_by_team: dict, seed: int | None = None) -> dict:
    """Plays one episode; ``policy_by_team`` maps team -> ``scripted_actions``-like function.

    Returns each team's return (sum over steps of the reward of one member; for a shared
    team reward that is the team return) and, for Predator-Prey, the touches.
    """
    env.reset(seed=seed)
    if seed is not None:
        for a in env.possible_agents:
            env.action_space(a).seed(seed + env.roster.slot_index[a])
    team_return = dict.fromkeys(env.TEAMS, 0.0)
    touches = 0
    while env.agents:
        actions = {}
        for team, policy in policy_by_team.items():
            actions.update({a: x for a, x in policy(env).items() if env.team_of(a) == team})
        _, rewards, _, _, infos = env.step(actions)
        touches += add_team_rewards(env, rewards, infos, team_return)
    return {"team_return": team_return, "touches": touches}


def add_team_rewards(env: TeamParticleEnv, rewards: dict, infos: dict, totals: dict) -> int:
    """Adds this step's team rewards (mean over the team's reporting members) to
    ``totals``; returns the step's touch count (Predator-Prey, else 0)."""
    for team in env.TEAMS:
        rs = [r for a, r in rewards.items() if env.team_of(a) == team]
        if rs:
            totals[team] += float(np.mean(rs))
    return next(iter(infos.values())).get("touches", 0) if infos else 0
