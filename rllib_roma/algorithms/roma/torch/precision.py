"""The token encoders' compute dtype (``token_encoder_dtype``), decided per device type.

``"auto"`` (the default) is bfloat16 autocast where the hardware computes bfloat16 natively
— a CPU whose OS lists the instructions (`rllib_roma.core.cpu_features`), a GPU for which
`torch.cuda.is_bf16_supported()` — and float32 elsewhere: emulated bfloat16 is slower than
float32. It is decided in the process that computes (a learner on a GPU, a runner on
another host may differ from the driver), once per device type, and printed once there.
"""

from __future__ import annotations

import functools
import sys

import torch

from rllib_roma.core.cpu_features import native_bf16_support


def uses_bfloat16(setting: str, device_type: str) -> bool:
    """Whether the token encoders run under bfloat16 autocast on ``device_type``."""
    if setting == "auto":
        return auto_dtype(device_type) == "bfloat16"
    return setting == "bfloat16"


@functools.cache
def auto_dtype(device_type: str) -> str:
    """What ``"auto"`` means on ``device_type`` ("cpu", "cuda", ...), printed once."""
    if device_type == "cpu":
        support = native_bf16_support()
        dtype, reason = support.auto_dtype, support.reason
    elif device_type == "cuda":
        native = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        dtype = "bfloat16" if native else "float32"
        reason = f"torch.cuda.is_bf16_supported() is {native}"
    else:
        dtype, reason = "float32", f"no bfloat16 check for device type {device_type!r}"
    print(f"rllib_roma: token_encoder_dtype='auto' on {device_type}: {dtype} ({reason})",
          file=sys.stderr, flush=True)
    return dtype
