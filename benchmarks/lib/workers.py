"""One benchmark run in its own process (its own Ray, one torch thread), result via JSON.

Why a process per run: each run starts its own local Ray with one CPU, so two of them
share a 2-core machine without sharing a Ray session, and a crash loses only that run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def run_worker(script: str, prefix: str, name: str, size: str | None, seed: int,
               common: list[str]) -> dict:
    """Runs ``script --worker name --worker-seed seed [--worker-size size] *common`` and
    returns the JSON it wrote (to a gitignored ``.part_*`` file, removed after)."""
    part = RESULTS / f".part_{prefix}_{name}_{size}_{seed}.json"
    cmd = [sys.executable, script, "--worker", name, "--worker-seed", str(seed),
           *(["--worker-size", size] if size else []), *common, "--out", str(part)]
    subprocess.run(cmd, check=True)
    result = json.loads(part.read_text())
    part.unlink()
    return result
