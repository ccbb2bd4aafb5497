"""Time-aligned joint transitions for a centralized critic.

RLlib's `MultiAgentEpisodeReplayBuffer` samples each module on its own ("independent") or
returns per-module columns of different lengths with no row id ("synchronized",
`MultiAgentEpisodeReplayBuffer.sample`, ray 2.60), and never the last transition of an
episode (`MultiAgentEpisodeReplayBuffer.add`). A MADDPG/MATD3 critic needs, for one env
step, every present agent's (observation, action, reward, next observation) side by side. This
buffer
stores exactly that: one row per env step, one column per agent present in it.

Row layout (A = most agents ever present in one step, T = token columns in use)::

    agent_slot   (A,)       slot index of each column's agent, -1 = empty column
    obs_tokens   (A, T, F)  its observation, restricted to the token columns in use
    obs_mask     (A, T)     presence mask of those tokens
    next_tokens / next_mask  the same after the step
    actions      (A,)       int actions (Discrete), or (A, D) float actions in [-1, 1] (Box)
    rewards      (A,)
    terminated   (A,)       no bootstrap (the agent left; a dropout counts as leaving)
    next_present (A,)       still present after the step (bootstrap from next obs)

Token columns are cut to the agent slots that were ever present (plus landmarks): a 2g2r
run at capacity 8 stores 6 of 18 tokens. Storage grows by doubling up to ``capacity``,
then works as a ring; when a new slot appears, or more agents than ever before share a
step, the arrays widen (rare; old rows get the new columns masked out).
"""

from __future__ import annotations

import io
import json

import numpy as np


class JointReplayBuffer:
    #: Per-token arrays: their third axis is the token columns (widened on a new slot).
    TOKEN_KEYS = ("obs_tokens", "obs_mask", "next_tokens", "next_mask")

    def __init__(self, capacity: int, num_agent_slots: int, num_tokens: int, token_dim: int,
                 seed: int | None = None, action_dim: int | None = None):
        """``action_dim``: None for Discrete actions (one int each), D for Box actions."""
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"replay capacity is {capacity!r}; it must be an int >= 1")
        self.capacity = capacity
        self.num_agent_slots = num_agent_slots
        self.num_tokens = num_tokens
        self.token_dim = token_dim
        self.action_shape = () if action_dim is None else (int(action_dim),)
        self.rng = np.random.default_rng(seed)
        # Token columns in use, as global token indices (slots first, then landmarks).
        self.token_cols = np.arange(num_agent_slots, num_tokens)       # landmarks always
        self.width = 0                      # A
        self._data: dict[str, np.ndarray] = {}
        self._size = 0
        self._next = 0
        self.num_added = 0

    def __len__(self) -> int:
        return self._size

    # ------------------------------------------------------------------ storage
    def _alloc(self, rows: int, width: int, cols: int) -> dict[str, np.ndarray]:
        F = self.token_dim
        return {
            "agent_slot": np.full((rows, width), -1, np.int16),
            "obs_tokens": np.zeros((rows, width, cols, F), np.float32),
            "obs_mask": np.zeros((rows, width, cols), bool),
            "next_tokens": np.zeros((rows, width, cols, F), np.float32),
            "next_mask": np.zeros((rows, width, cols), bool),
            "actions": np.zeros((rows, width, *self.action_shape),
                                np.float32 if self.action_shape else np.int64),
            "rewards": np.zeros((rows, width), np.float32),
            "terminated": np.zeros((rows, width), bool),
            "next_present": np.zeros((rows, width), bool),
        }

    def _grow(self, need_rows: int, width: int, token_cols: np.ndarray) -> None:
        rows = len(self._data["agent_slot"]) if self._data else 0
        new_rows = rows
        while new_rows < need_rows:
            new_rows = min(self.capacity, max(1024, 2 * new_rows))
        if new_rows == rows and width == self.width and len(token_cols) == len(self.token_cols):
            return
        new = self._alloc(new_rows, width, len(token_cols))
        if self._data:
            old_pos = np.searchsorted(token_cols, self.token_cols)    # old cols inside new
            for key, arr in self._data.items():
                dst = new[key]
                if key in self.TOKEN_KEYS:          # (rows, A, cols[, F])
                    dst[:rows, : self.width][:, :, old_pos] = arr
                else:
                    dst[:rows, : self.width] = arr
        self._data = new
        self.width = width
        self.token_cols = token_cols

    # ------------------------------------------------------------------ add
    def add_rows(self, rows: list[dict]) -> None:
        """Each row: {"slots": (n,), "obs_tokens": (n, T, F), "obs_mask": (n, T), "next_*",
        "actions": (n,), "rewards": (n,), "terminated": (n,), "next_present": (n,)},
        with tokens at full width T (as the env produces them)."""
        if not rows:
            return
        used = set(self.token_cols.tolist())
        for r in rows:
            present = np.flatnonzero(r["obs_mask"].any(axis=0) | r["next_mask"].any(axis=0))
            used.update(present.tolist())
        cols = np.array(sorted(used), dtype=np.int64)
        width = max(self.width, max(len(r["slots"]) for r in rows))
        self._grow(max(1, self._next), width, cols)
        for r in rows:
            if self._next >= len(self._data["agent_slot"]):          # below capacity: grow
                self._grow(self._next + 1, self.width, self.token_cols)
            d, i, n = self._data, self._next, len(r["slots"])
            d["agent_slot"][i] = -1
            d["agent_slot"][i, :n] = r["slots"]
            for key in ("actions", "rewards", "terminated", "next_present"):
                d[key][i] = 0
                d[key][i, :n] = r[key]
            for key in self.TOKEN_KEYS:
                d[key][i] = 0
                d[key][i, :n] = r[key][:, cols]
            self._next = (i + 1) % self.capacity
            self._size = min(self._size + 1, self.capacity)
            self.num_added += 1

    # ------------------------------------------------------------------ sample
    def rows_with_slots(self, slots) -> np.ndarray:
        """Indices of the stored rows in which any of the agent ``slots`` is present.

        A few-shot phase trains only the joining agents' own parameters, and a row
        without them gives those no gradient: its batches come from these rows. Cached
        until the next `add_rows`.
        """
        key = (self.num_added, tuple(sorted(int(s) for s in slots)))
        if getattr(self, "_rows_cache", (None,))[0] != key:
            present = self._data["agent_slot"][: self._size] if self._data else \
                np.zeros((0, 0), np.int16)
            rows = np.flatnonzero(np.isin(present, key[1]).any(axis=1))
            self._rows_cache = (key, rows)
        return self._rows_cache[1]

    def sample(self, batch_size: int, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``batch_size`` rows drawn uniformly with replacement (from ``rows`` if given,
        e.g. `rows_with_slots`)."""
        if batch_size > self.capacity:
            raise ValueError(
                f"batch size {batch_size} is larger than the replay capacity {self.capacity}; "
                "allowed: batch size <= capacity"
            )
        if self._size == 0 or (rows is not None and len(rows) == 0):
            raise ValueError("cannot sample from an empty replay buffer (or an empty row set)")
        if rows is None:
            idx = self.rng.integers(0, self._size, size=batch_size)
        else:
            idx = rows[self.rng.integers(0, len(rows), size=batch_size)]
        batch = {k: v[idx] for k, v in self._data.items()}
        batch["agent_slot"] = batch["agent_slot"].astype(np.int64)
        # Which global token each column is; agent slots keep their index, landmarks -1.
        token_slot = np.where(self.token_cols < self.num_agent_slots, self.token_cols, -1)
        batch["token_slot"] = np.broadcast_to(token_slot, (batch_size, len(token_slot))).copy()
        return batch

    # ------------------------------------------------------------------ checkpoints
    def to_bytes(self) -> bytes:
        """Every stored row and the sampling state, ``np.savez_compressed``: what a
        checkpoint with ``checkpoint_replay=True`` holds (most of a row is zeros: masked
        token columns, empty agent columns)."""
        n = len(self._data["agent_slot"]) if self._data else 0
        size = min(self._size, n)
        meta = np.array([self.capacity, self.num_agent_slots, self.num_tokens,
                         self.token_dim, self.width, self._size, self._next, self.num_added])
        arrays = {f"data_{k}": v[:size] for k, v in self._data.items()}
        buf = io.BytesIO()
        np.savez_compressed(buf, meta=meta, token_cols=self.token_cols,
                            rng=np.frombuffer(json.dumps(self.rng.bit_generator.state).encode(),
                                              np.uint8), **arrays)
        return buf.getvalue()

    def load_bytes(self, blob: bytes) -> None:
        """The rows and sampling state of `to_bytes`; the shapes must be this buffer's."""
        with np.load(io.BytesIO(blob)) as z:
            cap, slots, tokens, dim, width, size, nxt, added = (int(x) for x in z["meta"])
            mine = (self.capacity, self.num_agent_slots, self.num_tokens, self.token_dim)
            if (cap, slots, tokens, dim) != mine:
                raise ValueError(
                    f"the checkpoint's replay has capacity, agent slots, tokens, token dim "
                    f"{(cap, slots, tokens, dim)}; this algorithm's replay has {mine}: "
                    "restore it with the same replay_capacity and env capacity")
            data = {k[len("data_"):]: z[k] for k in z.files if k.startswith("data_")}
            token_cols = z["token_cols"]
            rng_state = json.loads(bytes(z["rng"]).decode())
        if "actions" in data and data["actions"].shape[2:] != self.action_shape:
            raise ValueError(
                f"the checkpoint's replay has actions of shape {data['actions'].shape[2:]} "
                f"per agent; this algorithm's env has {self.action_shape} (() = Discrete): "
                "restore it on the env it was trained on")
        self.token_cols, self.width = token_cols, width
        self._data = {}
        if data:
            rows = len(data["agent_slot"])
            self._data = self._alloc(rows, width, len(token_cols))
            for k, v in data.items():
                self._data[k][:rows] = v
        self._size, self._next, self.num_added = size, nxt, added
        self.rng.bit_generator.state = rng_state
        self._rows_cache = (None,)
