"""Greedy evaluation of a trained RoMA module on our envs, outside RLlib's sampling.

Why: RLlib's ``episode_return_mean`` sums every agent's reward (a shared team reward is
counted once per agent), mixes in exploration, and is empty in iterations where no episode
finished. Benchmarks need the team return of the greedy policy on fixed seeds, so that the
normalized score against the scripted/random anchors means the same thing everywhere.
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.core.columns import Columns

from rllib_roma.envs import make_env
from rllib_roma.envs.policies import add_team_rewards, scripted_actions


def greedy_actions(module, obs: dict) -> dict:
    """Argmax actions of every agent in ``obs`` through the RoMA MultiRLModule."""
    batch = {aid: {Columns.OBS: {k: torch.as_tensor(v[None]) for k, v in o.items()}}
             for aid, o in obs.items() if aid in module}
    with torch.no_grad():
        out = module.forward_inference(batch)
    return {aid: int(o[Columns.ACTIONS][0]) for aid, o in out.items()}


def evaluate(module, env_name: str, env_config: dict, episodes: int = 20, seed: int = 10_000,
             scripted_teams: tuple[str, ...] = ()) -> dict:
    """Mean team returns of the greedy policy over ``episodes`` fixed seeds.

    Teams listed in ``scripted_teams`` play the scripted policy instead (e.g. trained
    predators against scripted prey). Returns {"team_return": {team: mean}, "touches": mean}.
    """
    env = make_env(env_name, **env_config)
    totals = {t: [] for t in env.TEAMS}
    touches = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        ret = dict.fromkeys(env.TEAMS, 0.0)
        n_touch = 0
        while env.agents:
            learned = {a: o for a, o in obs.items() if env.team_of(a) not in scripted_teams
                       and a in env._in_physics}
            actions = greedy_actions(module, learned) if learned else {}
            if scripted_teams:
                actions.update({a: x for a, x in scripted_actions(env).items()
                                if env.team_of(a) in scripted_teams})
            obs, rewards, _, _, infos = env.step(actions)
            n_touch += add_team_rewards(env, rewards, infos, ret)
        for t in env.TEAMS:
            totals[t].append(ret[t])
        touches.append(n_touch)
    return {"team_return": {t: float(np.mean(v)) for t, v in totals.items()},
            "touches": float(np.mean(touches))}
