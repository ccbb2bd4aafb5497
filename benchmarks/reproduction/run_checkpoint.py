"""A stopped benchmark run continues where it stopped.

Why: a session's processes are killed at its end, and some runs (Fig. 5's MATD3 + Attention
at 8g8r, capped at 10x Few-Shot's episodes) last longer than one session. A worker saves
its algorithm (an RLlib checkpoint with the replay: ``checkpoint_replay=True``, so that the
continuation trains on the same data; RoMA's own resume is exact in `tests/test_resume.py`,
not checked for this benchmark's runs, which evaluate between iterations) and
its loop state (curve so far, seconds so far) when it gets SIGTERM, and every
``--checkpoint-minutes``. The next worker with the same run key (method, size, seed,
target, cap) finds it and goes on. The folder is gitignored and removed when the run ends.

    pkill -TERM -f "benchmarks.reproduction.reproduce"   # stop: each worker saves, exits
"""

from __future__ import annotations

import json
import shutil
import signal
import time

from benchmarks.lib import RESULTS

INFLIGHT = RESULTS / ".pretrained" / "inflight"

#: A worker's exit status after it saved its run on SIGTERM (the driver leaves the run out).
STOPPED_RC = 75


class StopRequested:
    """SIGTERM sets the flag; the run loop saves and exits at its next iteration boundary
    (Ray's own handler, set by ray.init, would exit at once and lose the run)."""

    def __init__(self):
        self.flag = False
        signal.signal(signal.SIGTERM, self._on_term)

    def _on_term(self, signum, frame):
        self.flag = True


class RunCheckpoint:
    """The on-disk state of one run: ``algo/`` (RLlib checkpoint) and ``loop.json``."""

    def __init__(self, key: str, every_minutes: float | None):
        self.dir = INFLIGHT / key
        old = self.dir.with_name(self.dir.name + ".old")
        if not self.dir.exists() and old.exists():   # killed in the middle of a swap
            old.rename(self.dir)
        self.every_s = None if not every_minutes else 60.0 * every_minutes
        self.last_save = time.perf_counter()
        self.stop = StopRequested()

    def exists(self) -> bool:
        return (self.dir / "loop.json").exists() and (self.dir / "algo").is_dir()

    def load(self, algo_class):
        """(algorithm, loop state) of the stopped run."""
        algo = algo_class.from_checkpoint(str(self.dir / "algo"))
        return algo, json.loads((self.dir / "loop.json").read_text())

    def due(self) -> bool:
        return self.stop.flag or (self.every_s is not None
                                  and time.perf_counter() - self.last_save >= self.every_s)

    def save(self, algo, loop: dict) -> None:
        """Whole or nothing: written to a temporary folder, then swapped in."""
        tmp = self.dir.with_name(self.dir.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        algo.save_to_path(str(tmp / "algo"))
        (tmp / "loop.json").write_text(json.dumps(loop))
        old = self.dir.with_name(self.dir.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        if self.dir.exists():
            self.dir.rename(old)
        tmp.rename(self.dir)
        shutil.rmtree(old, ignore_errors=True)
        self.last_save = time.perf_counter()
        print(f"[checkpoint] {self.dir.name}: episode {loop['done']}, "
              f"{loop['train_seconds']:.0f} s trained", flush=True)

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def run_key(kind: str, method: str, size: str, seed: int, target: float, cap: int) -> str:
    return f"{kind}_{method}_{size}_seed{seed}_cap{cap}_target{target:.6f}"
