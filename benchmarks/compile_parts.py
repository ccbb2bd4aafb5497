"""`torch.compile` (inductor) on RoMA's learner parts, against eager, at 2g2r and 8g8r (issue 29).

    python -m benchmarks.compile_parts                    # sizes 2 8, 1 torch thread
    python -m benchmarks.compile_parts --sizes 2 --repeats 5

Why: RLlib's ``torch_compile_learner`` compiles an RLModule's ``forward_train`` (or the
whole update); RoMA's update does not go through ``forward_train`` (its losses call the
shared networks directly), so the option must either compile these parts or be refused.
This measures whether compiling them pays: forward + backward of one update-sized batch
(1024 joint rows → 1024·2n observer rows of the 2n + 2 token columns the learner
encodes), README-default network sizes, per part:

- ``policy_encoder``: the policy's token encoder (token MLP, single-query attention, out);
- ``critic_encoder``: the critic's token encoder, with the action appended to every token;
- ``critic_twin``: one critic from u_j on — action merge, attention across the agents,
  value features and the K value blocks (one batched matmul, `CandidateBlocks`);
- ``policy_blocks``: the K candidate policy blocks and their mixture.

Per part: eager ms and compiled ms (after warm-up) of forward + backward, and of a no-grad
forward (the target networks, the env runners), the compile time of the first call, and of
a second batch whose observer count differs (the learner's batches do: only present agents
are encoded), and the largest output difference. Writes
``benchmarks/results/compile_parts.json`` and ``compile_parts.png``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save

BATCH = 1024


def shared_module(n: int):
    """The README-default ``__shared__`` module (learner side) at ``n`` g ``n`` r."""
    import torch

    from rllib_roma import RoMAConfig
    from rllib_roma.algorithms.roma.default_roma_rl_module import roma_module_spec

    cfg = RoMAConfig().environment("finding_home", env_config={
        "num_green": n, "num_red": n, "capacity": max(8, n)})
    probe = cfg.make_probe_env()
    mc = cfg.roma_model_config(probe)
    first = probe.possible_agents[0]
    torch.manual_seed(0)
    spec = roma_module_spec(mc, cfg.initial_agent_ids(probe), probe.observation_spaces[first],
                            probe.action_spaces[first], False, classes=cfg.module_classes())
    module = spec.build()
    return module.shared, mc


def part_inputs(n: int, mc: dict, rows: int, seed: int = 0):
    """Random tensors of the learner's shapes: ``rows`` observers of T tokens."""
    import torch

    g = torch.Generator().manual_seed(seed)
    A = 2 * n
    # The token columns the learner encodes: it drops those no observer in the batch sees
    # (empty slots up to the capacity), so 2n agents + 2 homes.
    T, F = A + 2, mc["token_dim"]
    tokens = torch.randn(rows, T, F, generator=g)
    mask = torch.ones(rows, T, dtype=torch.bool)
    return {
        "tokens": tokens, "mask": mask,
        "token_emb": torch.randn(T, mc["embedding_dim"], generator=g),
        "self_index": torch.randint(0, n, (rows,), generator=g),
        "actions": torch.nn.functional.one_hot(torch.randint(0, mc["num_actions"], (rows,),
                                                             generator=g),
                                               mc["num_actions"]).float(),
        "u": torch.randn(rows // A, A, mc["hidden_dim"], generator=g),
        "a_agents": torch.rand(rows // A, A, mc["num_actions"], generator=g),
        "e_agents": torch.randn(rows // A, A, mc["embedding_dim"], generator=g),
        "present": torch.ones(rows // A, A, dtype=torch.bool),
        "z": torch.randn(rows, mc["policy_feature_dim"], generator=g),
        "beta": torch.softmax(torch.randn(rows, mc["num_blocks"], generator=g), -1),
    }


def parts(shared):
    """name → fn(inputs) → output tensor (forward of the part)."""
    from rllib_roma.algorithms.roma.torch.roma_networks import mix_policy, mix_values

    critic = shared.critics[0]

    def policy_encoder(x):
        return shared.policy.encoder(x["tokens"], x["mask"], x["token_emb"], x["self_index"])

    def critic_encoder(x):
        return shared.critic_encoder(x["tokens"], x["mask"], x["token_emb"], x["self_index"],
                                     extra=x["actions"])

    def critic_twin(x):
        h = critic.agent_inputs(x["u"], x["a_agents"], x["e_agents"])
        z = critic.features(h, x["present"])
        B, A, f = z.shape
        alpha = x["beta"][:B * A]
        return mix_values(critic.blocks(z.reshape(B * A, f)), alpha)

    def policy_blocks(x):
        return mix_policy(shared.policy.blocks(x["z"]), x["beta"])

    return {"policy_encoder": policy_encoder, "critic_encoder": critic_encoder,
            "critic_twin": critic_twin, "policy_blocks": policy_blocks}


def fwd_bwd(fn, x, params):
    import torch

    out = fn(x)
    grads = torch.autograd.grad(out.float().square().mean(), params, allow_unused=True)
    return out.detach(), grads


def timed(fn, x, params, repeats, backward=True):
    """Median ms of forward + backward (or, ``backward=False``, of a no-grad forward: what
    the target networks and the env runners run)."""
    import torch

    ms = []
    for _ in range(repeats):
        t = time.perf_counter()
        if backward:
            fwd_bwd(fn, x, params)
        else:
            with torch.no_grad():
                fn(x)
        ms.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ms))


def measure(n: int, args) -> dict:
    import torch

    shared, mc = shared_module(n)
    params = [p for p in shared.parameters() if p.requires_grad]
    A = 2 * n
    x = part_inputs(n, mc, BATCH * A)
    x_other = part_inputs(n, mc, (BATCH - 3) * A, seed=1)       # a batch of another size
    out = {}
    for name, fn in parts(shared).items():
        torch._dynamo.reset()
        compiled = torch.compile(fn, backend=args.backend, mode=args.mode)
        eager_out, _ = fwd_bwd(fn, x, params)
        t = time.perf_counter()
        comp_out, _ = fwd_bwd(compiled, x, params)
        first = time.perf_counter() - t
        t = time.perf_counter()
        fwd_bwd(compiled, x_other, params)
        second = time.perf_counter() - t
        for _ in range(2):                                       # warm-up both
            fwd_bwd(fn, x, params)
            fwd_bwd(compiled, x, params)
        with torch.no_grad():
            for _ in range(2):                                   # the no-grad graphs
                fn(x)
                compiled(x)
        ms = {k: [] for k in ("eager", "compiled", "eager_fwd", "compiled_fwd")}
        for _ in range(args.repeats):                            # interleaved: same load
            ms["eager"].append(timed(fn, x, params, 3))
            ms["compiled"].append(timed(compiled, x, params, 3))
            ms["eager_fwd"].append(timed(fn, x, params, 3, backward=False))
            ms["compiled_fwd"].append(timed(compiled, x, params, 3, backward=False))
        row = {f"{k}_ms": float(np.median(v)) for k, v in ms.items()}
        row.update({
               "compile_s_first_call": first, "compile_s_other_batch_size": second,
               "max_abs_diff": float((eager_out - comp_out).abs().max())})
        row["speedup"] = row["eager_ms"] / row["compiled_ms"]
        row["speedup_fwd_no_grad"] = row["eager_fwd_ms"] / row["compiled_fwd_ms"]
        out[name] = row
        print(f"{n}g{n}r {name}: eager {row['eager_ms']:.1f} ms, compiled "
              f"{row['compiled_ms']:.1f} ms ({row['speedup']:.2f}x); no-grad forward "
              f"{row['eager_fwd_ms']:.1f} / {row['compiled_fwd_ms']:.1f} ms "
              f"({row['speedup_fwd_no_grad']:.2f}x); compile {first:.1f} s "
              f"+ {second:.1f} s for another batch size, max diff {row['max_abs_diff']:.2g}",
              flush=True)
    return out


def plot(out):
    plt = pyplot()
    sizes = list(out["sizes"])
    names = list(out["sizes"][sizes[0]])
    fig, axes = plt.subplots(1, len(sizes), figsize=(5 * len(sizes), 3.8), squeeze=False)
    for ax, size in zip(axes[0], sizes, strict=True):
        rows = out["sizes"][size]
        xs = np.arange(len(names))
        ax.bar(xs - 0.2, [rows[k]["eager_ms"] for k in names], 0.4, label="eager")
        ax.bar(xs + 0.2, [rows[k]["compiled_ms"] for k in names], 0.4,
               label=f"torch.compile ({out['settings']['backend']})")
        ax.set_xticks(xs, names, rotation=20, fontsize=8)
        ax.set_ylabel("ms, forward + backward")
        ax.set_title(f"{size}, batch {BATCH} joint rows")
        ax.legend(fontsize=8)
    save(fig, RESULTS / "compile_parts.png")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2, 8], help="agents per team")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--backend", default="inductor")
    p.add_argument("--mode", default=None, help="torch.compile mode (default: its default)")
    p.add_argument("--out", default=str(RESULTS / "compile_parts.json"))
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(args.torch_threads)
    out = {**base_metadata(), "settings": vars(args), "torch": torch.__version__, "sizes": {}}
    for n in args.sizes:
        out["sizes"][f"{n}g{n}r"] = measure(n, args)
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    plot(out)


if __name__ == "__main__":
    main()
