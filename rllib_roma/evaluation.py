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

How the episodes are played (issue 29): all episodes of a call side by side, with one
batched forward pass of the module per step for all of them (`newcomer_score`'s three
runs included: one pass of 3 × ``episodes``). Where nothing in the roster can change
during an episode — Finding Home without schedule, dropout or arrivals
(`rllib_roma.envs.finding_home_batch.why_not`) — the episodes are also stepped as one
`FindingHomeBatch` of numpy arrays instead of one env object each (physics, rewards,
tokens and the scripted policy batched, from the states ``env.reset(seed)`` gives). Else
(Predator-Prey, schedules, dropouts, arrivals) each episode steps its own env. Both paths
give the same numbers (tests/test_batched_evaluation.py; benchmarks/eval_speed.py times
them).
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.core.columns import Columns

from rllib_roma.envs import make_env
from rllib_roma.envs.finding_home_batch import FindingHomeBatch, state_of, why_not
from rllib_roma.envs.policies import add_team_rewards, scripted_actions

#: What an agent can be switched to in `play_episodes`: its module (greedy), uniform
#: random actions, or the env's scripted (privileged) policy.
CONTROLLERS = ("module", "random", "scripted")


def env_action(module, action):
    """A module's action as the env takes it: the int (Discrete), or the Box action with
    [-1, 1] mapped onto the space's bounds (what RLlib's `NormalizeAndClipActions` does on
    the env runners)."""
    a = env_actions(module, np.asarray(action)[None])[0]
    return int(a) if a.ndim == 0 else a


def env_actions(module, actions) -> np.ndarray:
    """`env_action` for a batch of rows (one definition for the per-env and batched
    paths): (B,) ints, or (B, dim) float32 Box actions."""
    a = actions.numpy() if torch.is_tensor(actions) else np.asarray(actions)
    cfg = getattr(module, "cfg", None) or {}        # RoMA's MultiRLModule: the model config
    if not cfg.get("continuous", False):
        return a.astype(np.int64)                   # what int() does to each
    low, high = np.asarray(cfg["action_low"]), np.asarray(cfg["action_high"])
    a = np.clip(np.asarray(a, np.float64), -1.0, 1.0)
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
    same seeds see the same random actions. The episodes run side by side, so that every
    step is one batched forward pass of the module for all of them (the result is the same
    as playing them one after another). Returns {"team_return": {team: [per episode]},
    "touches": [per episode]}.

    Where the roster cannot change during an episode (Finding Home without schedule,
    dropout or arrivals: `finding_home_batch.why_not`), the episodes are also stepped as
    one batch of arrays (`rllib_roma.envs.finding_home_batch`), from the very states
    ``env.reset(seed=seed + episode)`` gives, with the same numbers. The controller is then
    asked once per episode and agent, with that episode's env just after its reset. Else
    (Predator-Prey, dynamic rosters) each episode steps its own env, and the controller is
    asked at every step.
    """
    return _play(module, env_name, env_config, episodes, seed, [controller])[0]


def _play(module, env_name: str, env_config: dict, episodes: int, seed: int,
          controllers: list) -> list[dict]:
    """`play_episodes` of each of ``controllers`` on the same seeds, all side by side (one
    forward pass per step for all of them); one result per controller."""
    controllers = [c or _all_module for c in controllers]
    env = make_env(env_name, **env_config)
    if episodes > 0 and why_not(env) is None:
        return _play_batched(module, env, episodes, seed, controllers)
    return _play_per_env(module, env_name, env_config, episodes, seed, controllers, env.TEAMS)


def _all_module(env, agent_id) -> str:
    return "module"


def _kind(controller, env, agent_id) -> str:
    kind = controller(env, agent_id)
    if kind not in CONTROLLERS:
        raise ValueError(f"controller gave {{{agent_id!r}: {kind!r}}}; allowed: "
                         f"{list(CONTROLLERS)}")
    return kind


def _play_per_env(module, env_name: str, env_config: dict, episodes: int, seed: int,
                  controllers: list, teams: tuple) -> list[dict]:
    """One env object per (controller, episode), stepped side by side: any env, any roster
    change. The fallback of `play_episodes`."""
    runs = [(c, ep) for c in range(len(controllers)) for ep in range(episodes)]
    envs = [make_env(env_name, **env_config) for _ in runs]
    rngs = [np.random.default_rng(seed + ep) for _, ep in runs]
    obs = [env.reset(seed=seed + ep)[0] for env, (_, ep) in zip(envs, runs, strict=True)]
    ret = [dict.fromkeys(teams, 0.0) for _ in envs]
    touches = [0] * len(envs)
    while True:
        running = [i for i, env in enumerate(envs) if env.agents]
        if not running:
            break
        kinds, learned = {}, {}
        for i in running:
            controller = controllers[runs[i][0]]
            acting = [a for a in obs[i] if a in envs[i]._in_physics]
            kinds[i] = {a: _kind(controller, envs[i], a) for a in acting}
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
    return [{"team_return": {t: [ret[i][t] for i in part] for t in teams},
             "touches": [touches[i] for i in part]}
            for part in (range(c * episodes, (c + 1) * episodes)
                         for c in range(len(controllers)))]


_CODE = {kind: code for code, kind in enumerate(CONTROLLERS)}


def _play_batched(module, env, episodes: int, seed: int, controllers: list) -> list[dict]:
    """`_play_per_env` for a roster that cannot change (`finding_home_batch.why_not`): one
    env reset per seed, its state copied, and every (controller, episode) stepped as one
    `FindingHomeBatch`. Random actions come from the same per-episode generators, in
    the same order (agents in slot order), so the numbers are the per-env path's."""
    agents = env.members
    starts, kinds = [], np.zeros((len(controllers), episodes, len(agents)), np.int8)
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        starts.append(state_of(env))
        for c, controller in enumerate(controllers):
            kinds[c, ep] = [_CODE[_kind(controller, env, a)] for a in agents]
    batch = FindingHomeBatch(env, starts * len(controllers))     # row = c * episodes + ep
    kinds = kinds.reshape(batch.num_envs, len(agents))
    rngs = [np.random.default_rng(seed + ep) for _ in controllers for ep in range(episodes)]
    spaces = [env.action_space(a) for a in agents]
    module_rows = {a: np.flatnonzero(kinds[:, j] == _CODE["module"])
                   for j, a in enumerate(agents)}
    module_rows = {a: rows for a, rows in module_rows.items() if len(rows) and a in module}
    scripted = kinds == _CODE["scripted"]
    random_rows = [(r, np.flatnonzero(kinds[r] == _CODE["random"]))
                   for r in np.flatnonzero((kinds == _CODE["random"]).any(axis=1))]
    sizes = [(t, sum(batch.team_of[a] == team for a in agents))
             for t, team in enumerate(batch.teams)]
    ret = np.zeros((batch.num_envs, len(batch.teams)))
    while not batch.done:
        actions, acted = batch.no_actions()
        if module_rows:
            tokens, mask = batch.observations()
            index = {a: agents.index(a) for a in module_rows}
            obs = {a: {"tokens": tokens[rows, index[a]],
                       "mask": np.repeat(mask[None], len(rows), axis=0)}
                   for a, rows in module_rows.items()}
            for a, act in _forward(module, obs).items():
                actions[module_rows[a], index[a]] = act
                acted[module_rows[a], index[a]] = True
        if scripted.any():
            actions[scripted] = batch.scripted_actions()[scripted]
            acted |= scripted
        for r, js in random_rows:
            for j in js:
                actions[r, j] = random_action(spaces[j], rngs[r])
            acted[r, js] = True
        reward, _ = batch.step(actions, acted)
        for t, k in sizes:       # add_team_rewards: the mean of the team's k equal rewards
            if k:
                ret[:, t] += np.mean(np.repeat(reward[:, None], k, axis=1), axis=1)
    return [{"team_return": {team: ret[c * episodes:(c + 1) * episodes, t].tolist()
                             for t, team in enumerate(batch.teams)},
             "touches": [0] * episodes}                   # Finding Home has no touches
            for c in range(len(controllers))]


def _forward(module, obs: dict) -> dict:
    """One forward pass for {agent: {"tokens": (B, T, F), "mask": (B, T)}} → {agent: (B,)
    or (B, dim) env actions}."""
    batch = {aid: {Columns.OBS: {k: torch.as_tensor(v) for k, v in o.items()}}
             for aid, o in obs.items()}
    with torch.no_grad():
        out = module.forward_inference(batch)
    return {aid: env_actions(module, o[Columns.ACTIONS]) for aid, o in out.items()}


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
    acts = _forward(module, {aid: {k: np.stack([o[k] for _, o in items]) for k in items[0][1]}
                             for aid, items in rows.items()})
    actions = {}
    for aid, items in rows.items():
        for (i, _), a in zip(items, acts[aid], strict=True):
            actions.setdefault(i, {})[aid] = int(a) if a.ndim == 0 else a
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
                   seed: int = 10_000, references: dict | None = None) -> dict:
    """``(R − R_rand) / (R_scripted − R_rand)`` of the agents ``newcomers``.

    Three runs on the same ``episodes`` fixed seeds, played side by side in one pass (one
    forward pass per step for all 3 × ``episodes``): every other agent plays its trained
    greedy policy in all three, only ``newcomers`` switch between their module (R), uniform
    random actions (R_rand) and the scripted policy (R_scripted). R is the mean return of
    the newcomers' teams (in Finding Home the reward is shared, so it is the team return).
    0 = the newcomers help the team as much as random agents, 1 = as much as scripted ones.

    The same measure on old agents (``newcomers`` = some agents that did not join) gives
    the level a join should reach.

    ``references``: {"random": R_rand, "scripted": R_scripted} fixed earlier (e.g. at the
    join, `benchmarks.lib.evaluation.Measure`), used instead of this call's own random and
    scripted runs, so that training the newcomers (whose ID embeddings sit on their
    tokens in every other agent's input) cannot move the score's normalizer. All three
    runs are still played and returned. Returns {"score", "returns": {controller: R},
    "references": the R_rand / R_scripted the score used, "newcomers", "episodes", "seed"}.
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
    outs = _play(module, env_name, env_config, episodes, seed,
                 [lambda env, a, _k=kind: _k if a in newcomers else "module"
                  for kind in CONTROLLERS])
    returns = {kind: float(np.mean([np.mean(out["team_return"][t]) for t in teams]))
               for kind, out in zip(CONTROLLERS, outs, strict=True)}
    ref = {k: float(returns[k] if references is None else references[k])
           for k in ("random", "scripted")}
    spread = ref["scripted"] - ref["random"]
    score = (returns["module"] - ref["random"]) / spread if spread != 0 else float("nan")
    return {"score": float(score), "returns": returns, "references": ref,
            "newcomers": newcomers, "episodes": episodes, "seed": seed}
