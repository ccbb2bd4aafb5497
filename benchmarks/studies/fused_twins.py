"""The twin critics as one batched pass, against two passes, at 2g2r and 8g8r (issue 29).

    python -m benchmarks.studies.fused_twins               # sizes 2 8, 1 and 2 torch threads

Why: each twin runs its own small ops (action merge, attention across the agents, value
features, the K value blocks); stacking the two twins' weights turns every pair of ops into
one batched matmul. The token encoder before them is already shared by both twins and the
K candidate blocks already run as one batched matmul (`CandidateBlocks`), so this is the
fusion left. Measured: forward + backward of both twins from u_j on, on one update's batch
(1024 joint rows), the same inputs for both paths; the outputs are compared too.
Writes ``benchmarks/results/fused_twins.json``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from benchmarks.compile_parts import BATCH, part_inputs, shared_module
from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata


def two_passes(critics, x, alpha):
    """Today's path: one pass per twin. → (2, B·A) values."""
    from rllib_roma.algorithms.roma.torch.roma_networks import mix_values

    out = []
    for critic in critics:
        z = critic.features(critic.agent_inputs(x["u"], x["a_agents"], x["e_agents"]),
                            x["present"])
        B, A, f = z.shape
        out.append(mix_values(critic.blocks(z.reshape(B * A, f)), alpha))
    import torch

    return torch.stack(out)


def one_batched_pass(critics, x, alpha):
    """Both twins at once: every weight stacked on a leading twin axis. → (2, B·A)."""
    import torch
    from torch.nn import functional as F

    def stacked(get):
        return torch.stack([get(c) for c in critics])

    def linear(h, weight, bias):                      # (2, B, A, i) → (2, B, A, o)
        return torch.einsum("tbai,toi->tbao", h, weight) + bias[:, None, None]

    inputs = torch.cat([x["u"], x["a_agents"], x["e_agents"]], dim=-1)
    h = F.relu(linear(inputs.expand(2, *inputs.shape), stacked(lambda c: c.with_action.weight),
                      stacked(lambda c: c.with_action.bias)))
    attention = critics[0].attention
    heads, width = attention.num_heads, h.shape[-1]
    qkv = linear(h, stacked(lambda c: c.attention.in_proj_weight),
                 stacked(lambda c: c.attention.in_proj_bias))
    T, B, A, _ = h.shape

    def split_heads(t):
        return t.reshape(T, B, A, heads, width // heads).permute(0, 1, 3, 2, 4)

    q, k, v = (split_heads(t) for t in qkv.chunk(3, dim=-1))
    attended = F.scaled_dot_product_attention(q, k, v,
                                              attn_mask=x["present"][None, :, None, None, :])
    attended = linear(attended.permute(0, 1, 3, 2, 4).reshape(T, B, A, width),
                      stacked(lambda c: c.attention.out_proj.weight),
                      stacked(lambda c: c.attention.out_proj.bias))
    z = F.relu(linear(h + attended, stacked(lambda c: c.out[0].weight),
                      stacked(lambda c: c.out[0].bias))).reshape(T, B * A, -1)
    hidden = F.relu(torch.einsum("tni,tkih->tnkh", z, stacked(lambda c: c.blocks.w1))
                    + stacked(lambda c: c.blocks.b1)[:, None])
    q_blocks = torch.einsum("tnkh,tkho->tnko", hidden, stacked(lambda c: c.blocks.w2)) \
        + stacked(lambda c: c.blocks.b2)[:, None]
    return (q_blocks.squeeze(-1) * alpha).sum(-1)


def measure(n: int, threads: int, repeats: int) -> dict:
    import torch

    torch.set_num_threads(threads)
    shared, mc = shared_module(n)
    critics = shared.critics
    params = list(critics.parameters())
    x = part_inputs(n, mc, BATCH * 2 * n)
    alpha = x["beta"][:BATCH * 2 * n]

    def fwd_bwd(path):
        t = time.perf_counter()
        out = path(critics, x, alpha)
        torch.autograd.grad(out.square().mean(), params)
        return (time.perf_counter() - t) * 1e3

    for path in (two_passes, one_batched_pass):
        fwd_bwd(path)
    ms = {p.__name__: [] for p in (two_passes, one_batched_pass)}
    for _ in range(repeats):                              # interleaved: same load
        for path in (two_passes, one_batched_pass):
            ms[path.__name__].append(float(np.median([fwd_bwd(path) for _ in range(5)])))
    row = {f"{k}_ms": float(np.median(v)) for k, v in ms.items()}
    row["max_abs_diff"] = float((two_passes(critics, x, alpha)
                                 - one_batched_pass(critics, x, alpha)).abs().max())
    row["speedup"] = row["two_passes_ms"] / row["one_batched_pass_ms"]
    print(f"{n}g{n}r, {threads} thread(s): two passes {row['two_passes_ms']:.1f} ms, one "
          f"batched pass {row['one_batched_pass_ms']:.1f} ms ({row['speedup']:.2f}x), max "
          f"diff {row['max_abs_diff']:.2g}", flush=True)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2, 8])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=str(RESULTS / "fused_twins.json"))
    args = p.parse_args(argv)
    out = {**base_metadata(), "settings": vars(args), "rows": {}}
    for n in args.sizes:
        for threads in args.threads:
            out["rows"][f"{n}g{n}r, {threads} threads"] = measure(n, threads, args.repeats)
            with open(args.out, "w") as f:
                json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
