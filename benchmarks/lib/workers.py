"""Worker processes: one benchmark run in its own process (its own Ray, one torch thread),
its result back through a JSON file.

Why a process per run: each run starts its own local Ray with one CPU, so two of them
share a 2-core machine without sharing a Ray session, and a crash loses only that run.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading

from benchmarks.lib import REPO, RESULTS


def set_env_defaults() -> None:
    """No display for pygame, and Ray on 127.0.0.1 (its cluster mode needs a network)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


def module_command(module: str, *args: str) -> list[str]:
    """``python -m module *args`` with this interpreter. ``-P`` is passed on: a driver run
    as ``PYTHONPATH=<other checkout>:. python -P -m ...`` measures that checkout's
    rllib_roma, and so must its workers (without -P the repository root would shadow it)."""
    return [sys.executable, *(["-P"] if sys.flags.safe_path else []), "-m", module, *args]


def popen_module(module: str, *args: str) -> subprocess.Popen:
    """Starts ``python -m module *args`` in the repository root (where it imports)."""
    return subprocess.Popen(module_command(module, *args), cwd=REPO)


#: the worker processes this process is waiting on (`stop_workers` passes a stop on)
_RUNNING: set[subprocess.Popen] = set()
_RUNNING_LOCK = threading.Lock()


def run_module(module: str, *args: str) -> None:
    """Runs ``python -m module *args`` in the repository root; raises on a non-zero exit."""
    proc = subprocess.Popen(module_command(module, *args), cwd=REPO)
    with _RUNNING_LOCK:
        _RUNNING.add(proc)
    try:
        returncode = proc.wait()
    finally:
        with _RUNNING_LOCK:
            _RUNNING.discard(proc)
    if returncode:
        raise subprocess.CalledProcessError(returncode, proc.args)


def stop_workers() -> int:
    """Sends SIGTERM to every worker that `run_module` is waiting on (each saves its run
    and exits, `run_checkpoint.StopRequested`); returns how many it signalled."""
    with _RUNNING_LOCK:
        procs = [p for p in _RUNNING if p.poll() is None]
    for proc in procs:
        proc.send_signal(signal.SIGTERM)
    return len(procs)


def run_worker(module: str, prefix: str, name: str, size: str | None, seed: int,
               common: list[str]) -> dict:
    """Runs ``python -m module --worker name --worker-seed seed [--worker-size size]
    *common`` and returns the JSON it wrote (to a gitignored ``.part_*`` file, removed
    after)."""
    part = RESULTS / f".part_{prefix}_{name}_{size}_{seed}.json"
    run_module(module, "--worker", name, "--worker-seed", str(seed),
               *(["--worker-size", size] if size else []), *common, "--out", str(part))
    result = json.loads(part.read_text())
    part.unlink()
    return result


def add_worker_args(parser: argparse.ArgumentParser) -> None:
    """The hidden arguments `run_worker` passes (the driver and its workers share a
    script, so each run's code is the same file as its driver's)."""
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker-size", help=argparse.SUPPRESS)
    parser.add_argument("--worker-seed", type=int, help=argparse.SUPPRESS)


def init_worker(num_cpus: int = 1) -> None:
    """One torch thread and a local Ray of ``num_cpus`` CPUs, quiet: the set-up of every
    benchmark process that trains."""
    import torch

    import rllib_roma  # noqa: F401
    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(1)
    init_ray(num_cpus=num_cpus, logging_level="ERROR", log_to_driver=False)
