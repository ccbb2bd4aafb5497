"""``token_encoder_dtype="auto"``: the CPU's bfloat16 support read from the OS's flags."""

import pytest
import torch

from rllib_roma.algorithms.roma.torch import precision
from rllib_roma.core.cpu_features import (
    bf16_from_cpuinfo,
    bf16_from_sysctl,
    cpu_flags,
    native_bf16_support,
)

# Abridged /proc/cpuinfo texts of real CPUs (two cores each: flags lines repeat).
ZEN2 = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B12
flags\t\t: fpu sse sse2 avx avx2 fma f16c sha_ni
processor\t: 1
flags\t\t: fpu sse sse2 avx avx2 fma f16c sha_ni
"""
SAPPHIRE_RAPIDS = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C
flags\t\t: fpu avx2 avx512f avx512bw avx512_bf16 avx512_fp16 amx_bf16 amx_tile amx_int8
"""
COOPER_LAKE = "flags\t\t: avx512f avx512_bf16 avx512_vnni\n"
ICE_LAKE = "flags\t\t: avx512f avx512bw avx512_vnni avx512_bitalg\n"   # AVX-512, no BF16
GRAVITON3 = "processor\t: 0\nFeatures\t: fp asimd evtstrm aes sve bf16 i8mm\n"
GRAVITON2 = "processor\t: 0\nFeatures\t: fp asimd evtstrm aes atomics\n"


def test_cpu_flags_reads_x86_flags_and_arm_features():
    assert {"avx2", "sha_ni"} <= cpu_flags(ZEN2)
    assert "bf16" in cpu_flags(GRAVITON3)
    assert "AuthenticAMD" not in cpu_flags(ZEN2)          # only the flag lines


@pytest.mark.parametrize("text, native, flag", [
    (ZEN2, False, None), (ICE_LAKE, False, None), (GRAVITON2, False, None), ("", False, None),
    (SAPPHIRE_RAPIDS, True, "amx_bf16"), (COOPER_LAKE, True, "avx512_bf16"),
    (GRAVITON3, True, "bf16")])
def test_native_bf16_from_fake_flag_strings(text, native, flag):
    support = bf16_from_cpuinfo(text)
    assert support.native is native
    assert support.auto_dtype == ("bfloat16" if native else "float32")
    if flag:
        assert flag in support.reason


def test_avx512_without_bf16_is_not_enough():
    """AVX-512 alone (Ice Lake, Zen 3-) runs bfloat16 emulated: auto stays float32."""
    assert not bf16_from_cpuinfo("flags: avx512f avx512_vnni avx512_fp16\n").native


def test_macos_and_other_systems(tmp_path):
    assert bf16_from_sysctl("1\n").native
    assert not bf16_from_sysctl("0\n").native and not bf16_from_sysctl(None).native
    assert native_bf16_support(system="Windows").auto_dtype == "float32"
    fake = tmp_path / "cpuinfo"
    fake.write_text(SAPPHIRE_RAPIDS)
    assert native_bf16_support(system="Linux", cpuinfo_path=str(fake)).native
    missing = native_bf16_support(system="Linux", cpuinfo_path=str(tmp_path / "none"))
    assert not missing.native and "cannot read" in missing.reason


@pytest.mark.parametrize("native", [False, True])
def test_auto_follows_the_flags_and_explicit_settings_win(monkeypatch, capsys, native):
    monkeypatch.setattr(precision, "native_bf16_support",
                        lambda: bf16_from_cpuinfo(SAPPHIRE_RAPIDS if native else ZEN2))
    precision.auto_dtype.cache_clear()
    try:
        assert precision.uses_bfloat16("auto", "cpu") is native
        assert precision.uses_bfloat16("auto", "cpu") is native
        assert precision.uses_bfloat16("float32", "cpu") is False
        assert precision.uses_bfloat16("bfloat16", "cpu") is True
        printed = capsys.readouterr().err
        assert printed.count("token_encoder_dtype='auto' on cpu") == 1      # once
        assert ("bfloat16" if native else "float32") in printed
    finally:
        precision.auto_dtype.cache_clear()


def test_auto_module_computes_what_its_resolution_says(monkeypatch):
    """A module built with "auto" gives float32's outputs bitwise where auto means float32,
    and bfloat16's where it means bfloat16."""
    from roma_helpers import build_module, joint_batch

    cfg = {"num_green": 2, "num_red": 2}
    outputs = {}
    for dtype in ("float32", "bfloat16"):
        module, probe = build_module(env_config=cfg, token_encoder_dtype=dtype)
        b = joint_batch(probe)
        outputs[dtype] = module.policy_logits(b["tokens"][:, 0], b["mask"][:, 0],
                                              b["slot"][:, 0])
    assert not torch.equal(outputs["float32"], outputs["bfloat16"])
    for native, expect in ((False, "float32"), (True, "bfloat16")):
        monkeypatch.setattr(precision, "auto_dtype", lambda device, _n=native:
                            "bfloat16" if _n else "float32")
        module, probe = build_module(env_config=cfg, token_encoder_dtype="auto")
        b = joint_batch(probe)
        got = module.policy_logits(b["tokens"][:, 0], b["mask"][:, 0], b["slot"][:, 0])
        assert torch.equal(got, outputs[expect])
