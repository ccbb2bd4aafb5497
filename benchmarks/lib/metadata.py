"""Run metadata every benchmark records: command, versions, machine, git commit, date."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

from benchmarks.lib import REPO


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("numpy", "mpe2", "pettingzoo", "gymnasium", "rllib-roma"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or _cpu_model(),
        "cpu_model": _cpu_model(),
        **_bf16(),
    }


def _bf16() -> dict:
    """What ``token_encoder_dtype="auto"`` means on this CPU, and why (absent before v0.6:
    a baseline checkout)."""
    try:
        from rllib_roma.core.cpu_features import native_bf16_support
    except ImportError:
        return {}
    support = native_bf16_support()
    return {"token_encoder_dtype_auto": support.auto_dtype, "bf16_reason": support.reason}


def git_info(repo: Path = REPO) -> dict:
    def run(*args):
        return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True,
                              check=True).stdout.strip()
    try:
        # "dirty": the code differs from the commit; the results files a running
        # benchmark writes (benchmarks/results/) do not count.
        return {"commit": run("rev-parse", "HEAD"),
                "dirty": bool(run("status", "--porcelain", "--untracked-files=no", "--",
                                  ".", ":(exclude)benchmarks/results"))}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def command() -> str:
    """The command line as typed: ``python -m benchmarks.x ...`` for a module (its
    ``sys.argv[0]`` is the file's full path, which names no command)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    head = ["python", "-m", spec.name] if spec is not None else ["python", sys.argv[0]]
    return shlex.join([*head, *sys.argv[1:]])


def base_metadata() -> dict:
    return {
        "command": command(),
        "argv": sys.argv,
        "python_executable": sys.executable,
        "versions": versions(),
        "machine": machine(),
        "git": git_info(),
        # The package measured: another checkout when PYTHONPATH points there (baselines).
        "rllib_roma_under_test": _package_under_test(),
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }


def _package_under_test() -> dict:
    import rllib_roma

    root = Path(rllib_roma.__file__).resolve().parents[1]
    return {"path": str(root), **git_info(root)}
