"""Greedy evaluation of a trained RoMA module on our envs, outside RLlib's sampling.

Why: RLlib's ``episode_return_mean`` sums every agent's reward (a shared team reward is
counted once per agent), mixes in exploration, and is empty in iterations where no episode
finished. Benchmarks need the team return of the greedy policy on fixed seeds, so that the
normalized score against the scripted/random anchors means the same thing everywhere.

Two measures:

* `evaluate`: the team return of the whole team (normalized with `rllib_roma.anchors`);
* `newcomer_score`: how well *some* agents (the newcomers after a join) play, with
  everyone else on the trained greedy policy. The team score hardly sees two newcomers in
  a team of six (newcomers that stand still still give a team score of 0.86 at 3g3r), so
  joins are judged on this one.
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.core.columns import Columns

from rllib_roma.envs import make_env
from rllib_roma.envs.policies import add_team_rewards, scripted_actions

#: What an agent can be switched to in `play_episodes`: its module (greedy), uniform
#: random actions, or the env's scripted (privileged) policy.
CONTROLLERS = ("module", "random", "scripted")


def env_action(module, action):
    """A module's action as the env takes it: the int (Discrete), or the Box action with
    [-1, 1] mapped onto the space's bounds (what RLlib's `NormalizeAndClipActions` does on
    the env runners)."""
    cfg = getattr(module, "cfg", None) or {}        # RoMA's MultiRLModule: the model config
    if not cfg.get("continuous", False):
        return int(action)
    low, high = np.asarray(cfg["action_low"]), np.asarray(cfg["action_high"])
    a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
    return (low + (a + 1.0) * (high - low) / 2.0).astype(np.float32)


def random_action(space, rng: np.random.Generator):
    """A uniform action of ``space`` (Discrete or Box) from ``rng``."""
    if hasattr(space, "n"):
        return int(rng.integers(space.n))
    return rng.uniform(space.low, space.high).astype(np.float32)


def greedy_actions(module, obs: dict) -> dict:
    """Greedy actions (argmax, or the deterministic μ for Box actions) of every agent in
    ``obs`` through the RoMA MultiRLModule, as the env takes them."""
    batch = {aid: {Columns.OBS: {k: torch.as_tensor(v[None]) for k, v in o.items()}}
             for aid, o in obs.items() if aid in module}
    with torch.no_grad():
        out = module.forward_inference(batch)
    return {aid: env_action(module, o[Columns.ACTIONS][0]) for aid, o in out.items()}


def play_episodes(module, env_name: str, env_config: dict, episodes: int, seed: int,
                  controller=None) -> dict:
    """Team returns over ``episodes`` fixed seeds (``seed``, ``seed + 1``, ...).

    ``controller(env, agent_id)`` → one of `CONTROLLERS` (default: "module" for all).
    Random actions are drawn from a generator seeded per episode, so two calls with the
    same seeds see the same random actions. The episodes run side by side, one env each,
    so that every step is one batched forward pass of the module for all of them (the
    result is the same as playing them one after another). Returns {"team_return":
    {team: [per episode]}, "touches": [per episode]}.
    """
    controller = controller or (lambda env, aid: "module")
    envs = [make_env(env_name, **env_config) for _ in range(episodes)]
    rngs = [np.random.default_rng(seed + ep) for ep in range(episodes)]
    obs = [env.reset(seed=seed + ep)[0] for ep, env in enumerate(envs)]
    teams = envs[0].TEAMS if envs else make_env(env_name, **env_config).TEAMS
    ret = [dict.fromkeys(teams, 0.0) for _ in envs]
    touches = [0] * episodes
    while True:
        running = [i for i, env in enumerate(envs) if env.agents]
        if not running:
            break
        kinds, learned = {}, {}
        for i in running:
            acting = [a for a in obs[i] if a in envs[i]._in_physics]
            kinds[i] = {a: controller(envs[i], a) for a in acting}
            bad = {a: k for a, k in kinds[i].items() if k not in CONTROLLERS}
            if bad:
                raise ValueError(f"controller gave {bad}; allowed: {list(CONTROLLERS)}")
            learned[i] = {a: obs[i][a] for a in acting if kinds[i][a] == "module"}
        greedy = batched_greedy_actions(module, learned)
        for i in running:
            env, kind, actions = envs[i], kinds[i], greedy.get(i, {})
            if "scripted" in kind.values():
                actions.update({a: x for a, x in scripted_actions(env).items()
                                if kind.get(a) == "scripted"})
            for a in kind:
                if kind[a] == "random":
                    actions[a] = random_action(env.action_space(a), rngs[i])
            obs[i], rewards, _, _, infos = env.step(actions)
            touches[i] += add_team_rewards(env, rewards, infos, ret[i])
    return {"team_return": {t: [r[t] for r in ret] for t in teams}, "touches": touches}


def batched_greedy_actions(module, obs_by_env: dict) -> dict:
    """`greedy_actions` for many envs at once: {env index: {agent: obs}} → {env index:
    {agent: action}}, one forward pass with each agent's rows stacked."""
    rows = {}
    for i, obs in obs_by_env.items():
        for aid, o in obs.items():
            if aid in module:
                rows.setdefault(aid, []).append((i, o))
    if not rows:
        return {}
    batch = {aid: {Columns.OBS: {k: torch.as_tensor(np.stack([o[k] for _, o in items]))
                                 for k in items[0][1]}}
             for aid, items in rows.items()}
    with torch.no_grad():
        out = module.forward_inference(batch)
    actions = {}
    for aid, items in rows.items():
        acts = out[aid][Columns.ACTIONS]
        for (i, _), a in zip(items, acts, strict=True):
            actions.setdefault(i, {})[aid] = env_action(module, a)
    return actions


def evaluate(module, env_name: str, env_config: dict, episodes: int = 20, seed: int = 10_000,
             scripted_teams: tuple[str, ...] = ()) -> dict:
    """Mean team returns of the greedy policy over ``episodes`` fixed seeds.

    Teams listed in ``scripted_teams`` play the scripted policy instead (e.g. trained
    predators against scripted prey). Returns {"team_return": {team: mean}, "touches": mean}.
    """
    out = play_episodes(module, env_name, env_config, episodes, seed,
                        lambda env, a: "scripted" if env.team_of(a) in scripted_teams
                        else "module")
    return {"team_return": {t: float(np.mean(v)) for t, v in out["team_return"].items()},
            "touches": float(np.mean(out["touches"]))}


def newcomer_score(module, env_name: str, env_config: dict, newcomers, episodes: int = 40,
                   seed: int = 10_000) -> dict:
    """``(R − R_rand) / (R_scripted − R_rand)`` of the agents ``newcomers``.

    Three runs on the same ``episodes`` fixed seeds: every other agent plays its trained
    greedy policy in all three, only ``newcomers`` switch between their module (R), uniform
    random actions (R_rand) and the scripted policy (R_scripted). R is the mean return of
    the newcomers' teams (in Finding Home the reward is shared, so it is the team return).
    0 = the newcomers help the team as much as random agents, 1 = as much as scripted ones.

    The same measure on old agents (``newcomers`` = some agents that did not join) gives
    the level a join should reach. Returns {"score", "returns": {controller: R},
    "newcomers", "episodes", "seed"}.
    """
    newcomers = list(newcomers)
    env = make_env(env_name, **env_config)
    present = set(env.members)
    unknown = sorted(set(newcomers) - present)
    if not newcomers or unknown:
        raise ValueError(f"newcomers {newcomers!r} must be a non-empty list of agents present "
                         f"in the env; {unknown or 'none'} not present; present: "
                         f"{sorted(present)}")
    teams = sorted({env.team_of(a) for a in newcomers})
    returns = {}
    for kind in CONTROLLERS:
        out = play_episodes(module, env_name, env_config, episodes, seed,
                            lambda env, a, _k=kind: _k if a in newcomers else "module")
        returns[kind] = float(np.mean([np.mean(out["team_return"][t]) for t in teams]))
    spread = returns["scripted"] - returns["random"]
    score = (returns["module"] - returns["random"]) / spread if spread != 0 else float("nan")
    return {"score": float(score), "returns": returns, "newcomers": newcomers,
            "episodes": episodes, "seed": seed}
