"""Entity-token observations: one token per agent slot and one per landmark.

Token layout (``TokenLayout.fields`` gives the slices)::

    [ x, y | vx, vy | is_self | kind one-hot (agent, <landmark kinds>) | colour one-hot ]

* Another agent's token holds its position and velocity *relative to the observer*.
* The observer's own token (``is_self = 1``) holds its absolute position and velocity, so
  it knows where the arena's edge is.
* A landmark token holds its position relative to the observer, the observer's negated
  velocity (the landmark's relative velocity), its kind and, for homes, their colour.
* Absent slots are all zeros and have ``mask = 0``.

No field says which team an agent is on — the observer's own included. Agents learn who
they are through their ID embedding (paper IV.B); that is the point of the design.

Everything is computed for all observers at once with numpy broadcasting: mpe2 builds each
agent's observation in a Python loop over the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TokenLayout:
    num_agent_slots: int
    landmark_kinds: tuple[str, ...]
    colours: tuple[str, ...]
    num_landmarks: int

    @property
    def kinds(self) -> tuple[str, ...]:
        return ("agent",) + self.landmark_kinds

    @property
    def num_tokens(self) -> int:
        return self.num_agent_slots + self.num_landmarks

    @property
    def token_dim(self) -> int:
        return 5 + len(self.kinds) + len(self.colours)

    @property
    def fields(self) -> dict[str, slice]:
        k0 = 5
        c0 = k0 + len(self.kinds)
        return {
            "pos": slice(0, 2),
            "vel": slice(2, 4),
            "is_self": slice(4, 5),
            "kind": slice(k0, c0),
            "colour": slice(c0, c0 + len(self.colours)),
        }

    def landmark_features(self, kinds: list[str], colours: list[str | None]) -> np.ndarray:
        """Static part (kind, colour) of each landmark's token, shape (L, token_dim)."""
        f = self.fields
        out = np.zeros((len(kinds), self.token_dim), np.float32)
        for i, (kind, colour) in enumerate(zip(kinds, colours, strict=True)):
            out[i, f["kind"].start + self.kinds.index(kind)] = 1.0
            if colour is not None:
                out[i, f["colour"].start + self.colours.index(colour)] = 1.0
        return out


def build_tokens(layout: TokenLayout, slots: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                 landmark_pos: np.ndarray, landmark_static: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Tokens of every present agent at once.

    Args:
        slots: (n,) slot index of each present agent.
        pos, vel: (n, 2) absolute state of those agents.
        landmark_pos: (L, 2); landmark_static: (L, token_dim) from ``landmark_features``.

    Returns:
        tokens (n, T, F) float32 and the shared mask (T,) float32.
    """
    n = len(slots)
    S, T, F = layout.num_agent_slots, layout.num_tokens, layout.token_dim
    tokens = np.zeros((n, T, F), np.float32)
    rel_pos = pos[None, :, :] - pos[:, None, :]          # [observer, other, xy]
    rel_vel = vel[None, :, :] - vel[:, None, :]
    idx = np.arange(n)
    rel_pos[idx, idx] = pos                               # own token: absolute state
    rel_vel[idx, idx] = vel
    tokens[:, slots, 0:2] = rel_pos
    tokens[:, slots, 2:4] = rel_vel
    tokens[idx, slots[idx], 4] = 1.0                      # is_self
    tokens[:, slots, 5] = 1.0                             # kind = agent
    tokens[:, S:, :] = landmark_static[None]
    tokens[:, S:, 0:2] = landmark_pos[None, :, :] - pos[:, None, :]
    tokens[:, S:, 2:4] = -vel[:, None, :]
    mask = np.zeros(T, np.float32)
    mask[slots] = 1.0
    mask[S:] = 1.0
    return tokens, mask


def build_tokens_batch(layout: TokenLayout, slots: np.ndarray, pos: np.ndarray,
                       vel: np.ndarray, landmark_pos: np.ndarray, landmark_static: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """`build_tokens` for E envs with the same present slots at once (`FindingHomeBatch`);
    the same operations element by element, so each env's tokens are the very same.

    Args:
        slots: (n,) slot index of each present agent (the same in every env).
        pos, vel: (E, n, 2); landmark_pos: (E, L, 2).

    Returns:
        tokens (E, n, T, F) float32 and the shared mask (T,) float32.
    """
    E, n = pos.shape[:2]
    S, T, F = layout.num_agent_slots, layout.num_tokens, layout.token_dim
    tokens = np.zeros((E, n, T, F), np.float32)
    rel_pos = pos[:, None, :, :] - pos[:, :, None, :]    # [env, observer, other, xy]
    rel_vel = vel[:, None, :, :] - vel[:, :, None, :]
    idx = np.arange(n)
    rel_pos[:, idx, idx] = pos                            # own token: absolute state
    rel_vel[:, idx, idx] = vel
    tokens[:, :, slots, 0:2] = rel_pos
    tokens[:, :, slots, 2:4] = rel_vel
    tokens[:, idx, slots[idx], 4] = 1.0                   # is_self
    tokens[:, :, slots, 5] = 1.0                          # kind = agent
    tokens[:, :, S:, :] = landmark_static[None, None]
    tokens[:, :, S:, 0:2] = landmark_pos[:, None, :, :] - pos[:, :, None, :]
    tokens[:, :, S:, 2:4] = -vel[:, :, None, :]
    mask = np.zeros(T, np.float32)
    mask[slots] = 1.0
    mask[S:] = 1.0
    return tokens, mask
