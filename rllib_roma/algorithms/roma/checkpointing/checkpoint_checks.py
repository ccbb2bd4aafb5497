"""Checks a checkpoint folder before RLlib reads it, so that a wrong one gets one clear
error instead of a failure deep inside (a torch optimizer's "parameter group that
doesn't match", or silently another algorithm: `Checkpointable.from_checkpoint` builds
whatever class the folder names, ray 2.60)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

from ray.rllib.utils.checkpoints import Checkpointable


def checkpoint_class(path) -> type | None:
    """The algorithm class a local checkpoint folder was written by; None for a remote
    URI (RLlib reads it, unchecked)."""
    text = str(path)
    if "://" in text:
        return None
    folder = Path(text)
    if not folder.exists():
        raise ValueError(f"checkpoint path {text!r} does not exist; give the folder that "
                         "algo.save_to_path(...) or a Tune trial wrote")
    if not folder.is_dir():
        raise ValueError(f"checkpoint path {text!r} is a file; a checkpoint is the folder "
                         "that algo.save_to_path(...) wrote")
    meta = folder / Checkpointable.CLASS_AND_CTOR_ARGS_FILE_NAME
    if not meta.exists():
        raise ValueError(f"{text!r} is not an RLlib checkpoint of the new API stack: it has "
                         f"no {meta.name} (written by algo.save_to_path(...))")
    with meta.open("rb") as f:
        return pickle.load(f)["class"]


def check_checkpoint_class(path, expected: type) -> None:
    """The checkpoint at ``path`` was written by ``expected`` (exactly: a MAAC checkpoint
    is not a RoMA one, though MAAC subclasses RoMA)."""
    found = checkpoint_class(path)
    if found is not None and found is not expected:
        raise ValueError(
            f"the checkpoint at {str(path)!r} is of algorithm {found.__name__}, not "
            f"{expected.__name__}; restore it with {found.__name__}.from_checkpoint(...) "
            "(or ray.rllib.algorithms.Algorithm.from_checkpoint(...), which reads the class "
            "from the checkpoint)")


#: Written beside RLlib's files by `RoMA.save_to_path`.
ROSTER_FILE = "roster.json"


def write_roster_file(path, dynamic_agents_state: dict) -> None:
    keys = ("members", "modules", "phase", "phase_ends_at", "learning", "episodes")
    (Path(path) / ROSTER_FILE).write_text(json.dumps(
        {k: dynamic_agents_state.get(k) for k in keys}, indent=1))


def read_roster_file(path) -> dict | None:
    """The roster a checkpoint holds; None for one without the file (older, or remote)."""
    f = Path(str(path)) / ROSTER_FILE
    return json.loads(f.read_text()) if f.is_file() else None
