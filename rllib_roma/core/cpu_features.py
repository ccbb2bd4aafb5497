"""Whether this CPU computes bfloat16 natively: what ``token_encoder_dtype="auto"`` reads.

Why here and not in torch: torch has no public switch that tells whether its CPU bfloat16
kernels run natively or emulated (emulated autocast is slower than float32), but the OS
lists the instruction sets it found:

* Linux x86: ``avx512_bf16`` or ``amx_bf16`` in the ``flags`` line of ``/proc/cpuinfo``
  (Intel Cooper Lake / Sapphire Rapids and later, AMD Zen 4 and later);
* Linux Arm: ``bf16`` in the ``Features`` line (Armv8.6 BF16, e.g. Neoverse V1/V2);
* macOS: ``sysctl hw.optional.arm.FEAT_BF16`` is 1 (Apple M2 and later).

Anywhere else (Windows, other systems, a file that cannot be read) the answer is "no",
and ``"auto"`` means float32: the documented fallback, never a guess.
"""

from __future__ import annotations

import platform
import subprocess
from dataclasses import dataclass
from pathlib import Path

#: CPU flags that mean native bfloat16 arithmetic, as Linux names them.
NATIVE_BF16_FLAGS = ("avx512_bf16", "amx_bf16", "bf16")


@dataclass(frozen=True)
class Bf16Support:
    native: bool
    #: What the answer was read from, for the one line printed and for benchmark results.
    reason: str

    @property
    def auto_dtype(self) -> str:
        """What ``token_encoder_dtype="auto"`` resolves to on this CPU."""
        return "bfloat16" if self.native else "float32"


def cpu_flags(cpuinfo: str) -> set[str]:
    """Every flag in the ``flags`` (x86) or ``Features`` (Arm) lines of a /proc/cpuinfo text."""
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip().lower() in ("flags", "features"):
            flags.update(value.split())
    return flags


def bf16_from_cpuinfo(cpuinfo: str) -> Bf16Support:
    found = sorted(cpu_flags(cpuinfo) & set(NATIVE_BF16_FLAGS))
    if found:
        return Bf16Support(True, f"/proc/cpuinfo flags: {', '.join(found)}")
    return Bf16Support(False, "no " + "/".join(NATIVE_BF16_FLAGS) + " in /proc/cpuinfo flags")


def bf16_from_sysctl(value: str | None) -> Bf16Support:
    """macOS: ``value`` is what ``sysctl -n hw.optional.arm.FEAT_BF16`` printed (None: failed)."""
    if value is not None and value.strip() == "1":
        return Bf16Support(True, "sysctl hw.optional.arm.FEAT_BF16 = 1")
    return Bf16Support(False, "sysctl hw.optional.arm.FEAT_BF16 is not 1")


def native_bf16_support(system: str | None = None, cpuinfo_path: str = "/proc/cpuinfo"
                        ) -> Bf16Support:
    """This machine's answer (``system``: `platform.system()`'s, for tests)."""
    system = system or platform.system()
    if system == "Linux":
        try:
            return bf16_from_cpuinfo(Path(cpuinfo_path).read_text())
        except OSError as e:
            return Bf16Support(False, f"cannot read {cpuinfo_path} ({e}): float32")
    if system == "Darwin":
        try:
            out = subprocess.run(["sysctl", "-n", "hw.optional.arm.FEAT_BF16"],
                                 capture_output=True, text=True, timeout=5)
            return bf16_from_sysctl(out.stdout if out.returncode == 0 else None)
        except (OSError, subprocess.SubprocessError):
            return bf16_from_sysctl(None)
    return Bf16Support(False, f"no CPU flag source on {system}: float32")
