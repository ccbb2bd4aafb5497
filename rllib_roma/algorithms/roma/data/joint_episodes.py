"""RLlib `MultiAgentEpisode`s → rows of time-aligned joint transitions.

Env runners return episode *chunks* (an episode split across `sample()` calls). Chunks are
concatenated by episode id until the episode is done, then every env step becomes a row
holding each agent that acted in it. Waiting for the end costs at most one episode (25
steps) of delay, and avoids reasoning about lookback buffers in half-episodes.

Bootstrapping: RLlib's flags cannot be trusted for this. It marks *every* agent terminated
once some terminated and the rest were truncated (`MultiAgentEpisode.add_env_step`, ray 2.60),
and after `concat_episode` of chunks every agent of a time-limited episode reads
``is_terminated=True, is_truncated=False`` (checked on 2.60). Our envs say it explicitly:
an agent that leaves (removed, scheduled or dropped out) has ``infos[agent]["left"]`` on its
final step; only those transitions are terminal. For other envs: an agent whose episode
ended before the episode's last step with ``is_terminated`` is terminal.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode

#: Info key our envs set on an agent's last step when it leaves (`envs/base.py`).
DEPARTURE_INFO_KEY = "left"


class EpisodeAssembler:
    """Holds unfinished episode chunks; hands out finished episodes.

    Every running episode of a healthy env runner gets a chunk in every sampling cycle. One
    that got none for ``max_idle_cycles`` cycles belonged to a runner that crashed or to a
    sub-env that RLlib rebuilt after its step raised: it will never finish, so it is
    dropped and counted (``dropped_episodes`` / ``dropped_steps``), never turned into
    replay rows from a half episode.
    """

    def __init__(self, max_idle_cycles: int = 10):
        self._open: dict[str, MultiAgentEpisode] = {}
        self._last_cycle: dict[str, int] = {}
        self._cycle = 0
        self.max_idle_cycles = max_idle_cycles
        self.dropped_episodes = 0
        self.dropped_steps = 0

    def __len__(self):
        return len(self._open)

    def add(self, chunks: list[MultiAgentEpisode]) -> list[MultiAgentEpisode]:
        self._cycle += 1
        done = []
        for chunk in chunks:
            ep = self._open.get(chunk.id_)
            if ep is None:
                ep = chunk
            else:
                ep.concat_episode(chunk)
            if ep.is_done:
                self._open.pop(chunk.id_, None)
                self._last_cycle.pop(chunk.id_, None)
                done.append(ep)
            else:
                self._open[chunk.id_] = ep
                self._last_cycle[chunk.id_] = self._cycle
        self._drop_idle()
        return done

    def drop_all(self) -> None:
        """Every open episode (after RLlib reset the runners' episodes), counted."""
        self.dropped_episodes += len(self._open)
        self.dropped_steps += sum(len(ep) for ep in self._open.values())
        self._open.clear()
        self._last_cycle.clear()

    def _drop_idle(self) -> None:
        for eid in [e for e, c in self._last_cycle.items()
                    if self._cycle - c >= self.max_idle_cycles]:
            self.dropped_episodes += 1
            self.dropped_steps += len(self._open.pop(eid))
            del self._last_cycle[eid]


def episode_to_rows(episode: MultiAgentEpisode, slot_index: dict[str, int]) -> list[dict]:
    """One row per env step of a finished episode (see `JointReplayBuffer.add_rows`)."""
    per_step: dict[int, list[tuple]] = defaultdict(list)
    for aid, sa in episode.agent_episodes.items():
        if aid not in slot_index:
            raise ValueError(f"agent id {aid!r} is not a slot of this env; allowed: "
                             f"{list(slot_index)}")
        acts = np.asarray(sa.get_actions())
        n = len(acts)
        if n == 0:
            continue
        obs = sa.get_observations()
        tokens, mask = np.asarray(obs["tokens"]), np.asarray(obs["mask"]) > 0.5
        rewards = np.asarray(sa.get_rewards(), np.float32)
        env_steps = _agent_env_steps(episode, aid, n)
        terminal = _left(sa, ended_early=env_steps[-1] < len(episode) - 1)
        for k in range(n):
            last = k == n - 1
            per_step[env_steps[k]].append((
                slot_index[aid], tokens[k], mask[k], tokens[k + 1], mask[k + 1],
                acts[k], rewards[k], last and terminal, not (last and terminal)))
    rows = []
    for t in sorted(per_step):
        cols = sorted(per_step[t], key=lambda c: c[0])
        rows.append({
            "slots": np.array([c[0] for c in cols], np.int16),
            "obs_tokens": np.stack([c[1] for c in cols]),
            "obs_mask": np.stack([c[2] for c in cols]),
            "next_tokens": np.stack([c[3] for c in cols]),
            "next_mask": np.stack([c[4] for c in cols]),
            "actions": np.stack([c[5] for c in cols]),     # (n,) ints or (n, D) floats
            "rewards": np.array([c[6] for c in cols], np.float32),
            "terminated": np.array([c[7] for c in cols], bool),
            "next_present": np.array([c[8] for c in cols], bool),
        })
    return rows


def _left(sa, ended_early: bool) -> bool:
    infos = sa.get_infos()
    last = infos[-1] if len(infos) else {}
    if isinstance(last, dict) and DEPARTURE_INFO_KEY in last:
        return True
    return bool(ended_early and sa.is_terminated)


def _agent_env_steps(episode: MultiAgentEpisode, aid: str, n: int) -> list[int]:
    """Env step at which the agent took each of its n actions."""
    mapping = episode.env_t_to_agent_t[aid]
    data = list(mapping.data)[mapping.lookback:]
    steps = [None] * n
    for env_t, agent_t in enumerate(data):
        if agent_t != "S" and isinstance(agent_t, (int, np.integer)) and agent_t < n:
            if steps[agent_t] is None:
                steps[agent_t] = env_t
    if any(s is None for s in steps):
        raise RuntimeError(f"episode {episode.id_}: cannot align agent {aid!r} in time")
    return steps
