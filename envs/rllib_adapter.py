"""RLlib `MultiAgentEnv`s over PettingZoo ParallelEnvs: `RLlibParallelEnv` for any (e.g.
an `EntityTokenWrapper` around mpe2), `RLlibTeamEnv` for ours (roster changes too).

Why our own and not `ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv`: that
wrapper builds its agent ids from a `set` (order not deterministic across processes) and
ignores the env's own `possible_agents`; slot order matters here, because a slot's place in
the token array is its identity. This adapter keeps `possible_agents` as the env defines
them, passes roster changes through, and adds RLlib's ``"__all__"`` flags.
"""

from __future__ import annotations

import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from .base import TeamParticleEnv


def copy_index(env_context) -> int:
    """Which copy of its env runner's vector env an adapter is, counted on the env context.

    RLlib's `MultiAgentEnvRunner.make_env` (ray 2.60) hands one fresh `EnvContext` to
    every copy it builds and no vector index (``vector_index`` is always 0), so the copies
    number themselves on that object: copy i of runner w is the same whatever the process
    built before (a second algorithm in one process plays the same episodes as the first).
    """
    index = getattr(env_context, "_rllib_roma_copies", 0)
    env_context._rllib_roma_copies = index + 1
    return index


class RLlibParallelEnv(MultiAgentEnv):
    """Any PettingZoo ParallelEnv, its ``possible_agents`` order kept; an env that declares
    entity tokens (`entity_token_spec`, found through ``par_env``) trains with RoMA.

    Pass RLlib's ``env_context`` (the env creator's argument): it gives the runner's index
    and the copy's (`copy_index`), which salt the env's seeds. Without it the salt is
    ``(worker_index, vector_index)`` as given, never what the process built before: give
    each copy its own ``vector_index``, or the copies of one runner play the same episodes."""

    def __init__(self, par_env, worker_index: int = 0, *, vector_index: int = 0,
                 env_context=None):
        super().__init__()
        self.par_env = par_env
        if hasattr(env_context, "worker_index"):           # RLlib's EnvContext
            self._seed_salt = (int(env_context.worker_index or 0), copy_index(env_context))
        else:
            self._seed_salt = (int(worker_index), int(vector_index))
        self.possible_agents = list(par_env.possible_agents)
        self.agents = list(getattr(par_env, "agents", None) or [])   # mpe2: only after reset
        self.observation_spaces = {a: par_env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: par_env.action_space(a) for a in self.possible_agents}
        self.render_mode = getattr(par_env, "render_mode", None)
        self.metadata = dict(getattr(par_env, "metadata", {}) or {})
        self._fixed_reset_seed: int | None = None
        self._after_fixed: np.random.Generator | None = None

    def _derive_seed(self, seed):
        """Distinct, reproducible streams for each sub-env and env runner.

        RLlib's env checker resets every sub-env with ``seed=42``
        (`check_multiagent_environments`, ray 2.60) and, without ``config.seed``, the env
        runner never seeds again: the ``num_envs_per_env_runner`` copies (and all remote runners)
        would
        then play identical episodes; with it, RLlib seeds copy i of runner w with
        ``seed + w + i``, so copy 1 of runner 0 and copy 0 of runner 1 would. Mixing in the
        worker index and the copy's index (`copy_index`) keeps seeded runs reproducible
        and the copies independent.
        """
        if seed is None:
            return None
        return int(np.random.SeedSequence([int(seed), *self._seed_salt]).generate_state(1)[0])

    def fix_reset_seed(self, seed: int | None) -> None:
        """Common random numbers for any PettingZoo env (RoMA's parallel start search):
        every reset from now on passes ``seed`` to the env, so each episode starts the same.
        ``None`` ends it; a PettingZoo env's own stream was reseeded by those resets and
        cannot be put back, so later resets take seeds from a stream derived from the fixed
        seed and this adapter's salt (reproducible, distinct per copy). Our own envs
        (`RLlibTeamEnv`) put their own stream back instead."""
        if seed is None and self._fixed_reset_seed is not None:
            self._after_fixed = np.random.default_rng(
                [int(self._fixed_reset_seed), *self._seed_salt])
        self._fixed_reset_seed = None if seed is None else int(seed)

    def reset(self, *, seed=None, options=None):
        if self._fixed_reset_seed is not None:          # wins over a given seed too
            seed = self._fixed_reset_seed
        elif seed is None and self._after_fixed is not None:
            seed = int(self._after_fixed.integers(2**31))
        else:
            seed = self._derive_seed(seed)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return obs, infos

    def step(self, action_dict):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        over = not self.agents
        truncated_any = any(truncateds.values())
        terminateds["__all__"] = over and not truncated_any
        truncateds["__all__"] = over and truncated_any
        return obs, rewards, terminateds, truncateds, infos

    @property
    def max_cycles(self) -> int | None:
        """The fixed episode length, if the env has one (the contract's optional part)."""
        return getattr(self.par_env, "max_cycles", None)

    def render(self):
        return self.par_env.render()

    def close(self):
        self.par_env.close()


class RLlibTeamEnv(RLlibParallelEnv):
    """One of our `TeamParticleEnv`s: also forwards its roster (``members``,
    ``set_roster``, ``add_agent``/``remove_agent``) and its resume state."""

    par_env: TeamParticleEnv

    # Roster changes, forwarded (e.g. from `env_runner.env.envs[i].unwrapped.add_agent`).
    def add_agent(self, team: str, mid_episode: bool = False,
                  agent_id: str | None = None) -> str:
        aid = self.par_env.add_agent(team, mid_episode=mid_episode, agent_id=agent_id)
        self.agents = list(self.par_env.agents)
        return aid

    def remove_agent(self, agent_id: str, mid_episode: bool = True) -> None:
        self.par_env.remove_agent(agent_id, mid_episode=mid_episode)
        self.agents = list(self.par_env.agents)

    @property
    def members(self) -> list[str]:
        """The roster (who plays from the next reset), as the entity-token contract's
        optional ``members`` (`rllib_roma.core.entity_tokens`)."""
        return self.par_env.members

    def set_roster(self, members, mid_episode: bool = False) -> None:
        self.par_env.set_roster(members, mid_episode=mid_episode)
        self.agents = list(self.par_env.agents)

    def fix_reset_seed(self, seed: int | None) -> None:
        self.par_env.fix_reset_seed(seed)

    def resume_state(self) -> dict:
        return self.par_env.resume_state()

    def resume_from(self, state: dict) -> None:
        self.par_env.resume_from(state)
