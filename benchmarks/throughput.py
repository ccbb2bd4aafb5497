"""Throughput of RoMA's pieces against team size, all in one run (issue 9).

    python -m benchmarks.throughput                       # 2g2r, 4g4r, 8g8r, 16g16r
    python -m benchmarks.throughput --sizes 2 8 --repeats 3
    PYTHONPATH=<other checkout>:. python -P -m benchmarks.throughput --out ...  # a baseline
    python -m benchmarks.throughput --device cuda --sizes 2 8 16   # the learner on a GPU

Per size (Finding Home, ``n`` green + ``n`` red, capacity max(8, n) — the env default 8 is
what a README user gets at 2g2r), one process, ``--torch-threads`` (1) in the driver,
README defaults otherwise (batch 1024, 4 critic updates and 2 actor updates per 100 env
steps):

- ``raw_env``: the env alone with random actions, env steps/s;
- ``ppo_sampling``: RLlib PPO's env runner on the same env (stock module, one shared
  policy, flattened observations), env steps/s;
- ``roma_sampling``: RoMA's env runner, env steps/s (PPO and RoMA both with
  ``--num-envs`` envs per runner, default RoMAConfig's: 4 since v0.5, 1 before);
- ``update_critic_ms`` / ``update_actor_ms``: one ``learner_group.update`` on a batch of
  1024 replay rows, critic only / critic + actor + target update;
- ``reference_critic_ms`` / ``reference_actor_ms``: the learner's floor — the same
  modules and loss code on the same batch, with backward, gradient clipping, one Adam
  step and the target update, and no RLlib in the loop;
- ``full_training``: ``algo.train()`` at the paper's schedule once learning has started,
  env steps/s, with RoMAConfig's defaults: one remote env runner that samples the next
  cycle while the learner updates (``sample_while_learning``; 2 cores: one each);
- ``full_training_in_driver``: the same with ``num_env_runners=0`` (the default before
  v0.5): the driver samples, then learns;
- ``update_gflop``: floating-point operations of one critic + actor update (forward and
  backward; matmul-type ops, `torch.utils.flop_counter`), to show how the work itself
  grows with N apart from how fast it runs.

Every figure is the median of ``--repeats`` measurements. Writes
``benchmarks/results/throughput.json`` and ``throughput.png`` (cost against the number of
agents, log-log, with an N² line).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.lib import RESULTS
from benchmarks.lib.metadata import base_metadata
from benchmarks.lib.plotting import pyplot, save
from benchmarks.lib.workers import set_env_defaults


def env_config(n):
    return {"num_green": n, "num_red": n, "capacity": max(8, n)}


def median_of(fn, repeats):
    return float(np.median([fn() for _ in range(repeats)]))


def raw_env(n, steps, repeats):
    from rllib_roma import make_env

    env = make_env("finding_home", **env_config(n))
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def once():
        t = time.perf_counter()
        for _ in range(steps):
            if not env.agents:
                env.reset()
            env.step({a: int(rng.integers(5)) for a in env.agents})
        return steps / (time.perf_counter() - t)

    return median_of(once, repeats)


def runner_sampling(config, steps, repeats):
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    # A RoMAConfig names its per-agent policies only when built (`with_agent_policies`,
    # absent before 0.5: those configs were multi-agent already).
    config = getattr(config, "with_agent_policies", lambda: config)()
    config.validate()
    runner = MultiAgentEnvRunner(config=config)
    runner.sample(num_timesteps=100)

    def once():
        t = time.perf_counter()
        runner.sample(num_timesteps=steps)
        return steps / (time.perf_counter() - t)

    try:
        return median_of(once, repeats)
    finally:
        runner.stop()


def ppo_config(n, num_envs):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import FlattenObservations

    return (PPOConfig().environment("finding_home", env_config=env_config(n))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs,
                         env_to_module_connector=lambda env, spaces=None, device=None:
                         FlattenObservations(multi_agent=True))
            .multi_agent(policies={"shared"},
                         policy_mapping_fn=lambda aid, ep, **kw: "shared"))


def roma_config(n, num_envs, num_env_runners=None, token_encoder_dtype=None, device="cpu"):
    """RoMAConfig's defaults (None: its default; ``token_encoder_dtype`` is absent before
    v0.5, so baseline runs leave it None); ``device="cuda"``: the learner on one GPU
    (``num_gpus_per_learner=1``; the env runners stay on the CPU)."""
    from rllib_roma import RoMAConfig

    cfg = RoMAConfig().environment("finding_home", env_config=env_config(n))
    if device == "cuda":
        cfg = cfg.learners(num_gpus_per_learner=1)
    if token_encoder_dtype is not None:
        cfg = cfg.training(token_encoder_dtype=token_encoder_dtype)
    if num_env_runners is not None:
        cfg = cfg.env_runners(num_env_runners=num_env_runners)
    return cfg.env_runners(num_envs_per_env_runner=num_envs).debugging(seed=0)


def learner_update(algo, rows) -> None:
    """One ``learner_group.update`` on replay ``rows``, as `RoMA.training_step` runs it."""
    from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

    from rllib_roma import SHARED_MODULE_ID

    batch = MultiAgentBatch({SHARED_MODULE_ID: SampleBatch(dict(rows))},
                            env_steps=algo.config.train_batch_size_per_learner)
    algo.learner_group.update(batch=batch, timesteps={})


def learner_costs(algo, repeats, reference=True):
    """ms per ``learner_group.update`` and per plain-torch reference update, critic-only
    and with the actor, on the same batch (``reference=False``: the update only, for
    checkouts older than the learner methods the reference calls)."""
    import torch

    from rllib_roma import SHARED_MODULE_ID

    cfg, lrn = algo.config, algo.learner_group._learner
    shared = lrn.module[SHARED_MODULE_ID]
    rows = algo.replay.sample(cfg.train_batch_size_per_learner)

    def is_actor_step():
        return int(shared.critic_update_count.item() + 1) % cfg.policy_delay == 0

    def rllib_update():
        actor = is_actor_step()
        sync()
        t = time.perf_counter()
        learner_update(algo, rows)
        sync()
        return actor, (time.perf_counter() - t) * 1e3

    params = [p for m in lrn.module.values() for p in m.parameters() if p.requires_grad]
    optim = torch.optim.Adam(params, lr=1e-3)
    device = params[0].device
    tensors = {k: torch.as_tensor(v).to(device) for k, v in rows.items()}

    def sync():
        """A GPU runs asynchronously: the clock stops when its work is done."""
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    def reference_update():
        actor = is_actor_step()
        sync()
        t = time.perf_counter()
        c = lrn._critic_pass(tensors)
        loss = c["loss"]
        if actor:
            loss = loss + lrn._actor_loss(c["tok"], c["msk"], c["token_slot"], c["slot"],
                                          c["valid"], c["action_vecs"], c["u"].detach(), c["tab"])
        optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip or float("inf"))
        optim.step()
        shared.critic_update_count += 1
        if actor:
            lrn.update_targets(cfg.tau)
        sync()
        return actor, (time.perf_counter() - t) * 1e3

    if not reference:
        return timed(("update", rllib_update), repeats=repeats)
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as flops:
        c = lrn._critic_pass(tensors)
        loss = c["loss"] + lrn._actor_loss(c["tok"], c["msk"], c["token_slot"], c["slot"],
                                           c["valid"], c["action_vecs"], c["u"].detach(),
                                           c["tab"])
        torch.autograd.grad(loss, params, allow_unused=True)
    out = {"update_gflop": flops.get_total_flops() / 1e9}
    return {**out, **timed(("update", rllib_update), ("reference", reference_update),
                           repeats=repeats)}


def timed(*named_updates, repeats):
    """{name_critic_ms, name_actor_ms}: medians of ``repeats`` updates of each kind."""
    out = {}
    for name, fn in named_updates:
        fn()                                             # warm-up
        times = {True: [], False: []}
        while min(len(v) for v in times.values()) < repeats:
            actor, ms = fn()
            times[actor].append(ms)
        out[f"{name}_critic_ms"] = float(np.median(times[False]))
        out[f"{name}_actor_ms"] = float(np.median(times[True]))
    return out


def full_training(algo, repeats):
    algo.train()                                         # warm-up
    steps = algo.config.env_steps_per_cycle

    def once():
        t = time.perf_counter()
        algo.train()
        return steps / (time.perf_counter() - t)

    return median_of(once, repeats)


def measure(n, args):
    out = {"agents": 2 * n,
           "raw_env": raw_env(n, args.steps, args.repeats),
           "ppo_sampling": runner_sampling(ppo_config(n, args.num_envs), args.steps,
                                           args.repeats),
           "roma_sampling": runner_sampling(roma_config(n, args.num_envs, None,
                                                        args.token_encoder_dtype), args.steps,
                                            args.repeats)}
    for key, runners in (("full_training", None), ("full_training_in_driver", 0)):
        algo = roma_config(n, args.num_envs, runners, args.token_encoder_dtype,
                           args.device).training(
            num_steps_sampled_before_learning_starts=1024).build_algo()
        try:
            while len(algo.replay) < 1024:
                algo.train()
            if runners is None:
                # The runner idles while timing (absent before v0.5: baseline runs).
                getattr(algo, "finish_in_flight_sampling", lambda: None)()
                out.update(learner_costs(algo, args.repeats, not args.no_reference))
            out[key] = full_training(algo, args.repeats)
        finally:
            algo.stop()
    if "reference_actor_ms" in out:
        out["rllib_overhead"] = out["update_actor_ms"] / out["reference_actor_ms"]
    print(f"{n}g{n}r: " + ", ".join(f"{k} {v:.4g}" for k, v in out.items()), flush=True)
    return out


def plot(out, baseline=None):
    """Cost against N; ``baseline`` (another run's JSON, e.g. v0.4): its update and full
    training in grey for before/after."""
    import matplotlib.ticker

    plt = pyplot()

    rows = sorted(out["sizes"].values(), key=lambda r: r["agents"])
    n = np.array([r["agents"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, label in (("update_critic_ms", "update, critic only"),
                       ("update_actor_ms", "update, critic + actor"),
                       ("reference_actor_ms", "plain-torch reference, critic + actor")):
        ax.plot(n, [r[key] for r in rows], "o-", label=label)
    ax.plot(n, [1e3 * 100 / r["full_training"] for r in rows], "s-",
            label="full training (defaults: sampling while learning), per 100 env steps")
    if all("full_training_in_driver" in r for r in rows):
        ax.plot(n, [1e3 * 100 / r["full_training_in_driver"] for r in rows], "s--",
                label="full training, num_env_runners=0, per 100 env steps")
    if baseline is not None:
        base = sorted(baseline["sizes"].values(), key=lambda r: r["agents"])
        nb = np.array([r["agents"] for r in base], float)
        ax.plot(nb, [r["update_actor_ms"] for r in base], "o:", color="grey",
                label="baseline: update, critic + actor")
        ax.plot(nb, [1e3 * 100 / r["full_training"] for r in base], "s:", color="black",
                label="baseline: full training, per 100 env steps")
    first = rows[0]["update_actor_ms"]
    ax.plot(n, first * (n / n[0]) ** 2, "k--", lw=0.8, label="∝ N²")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(n, [str(int(x)) for x in n])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("agents N (Finding Home, N/2 green + N/2 red)")
    ax.set_ylabel("ms")
    ax.set_title("RoMA cost against team size (batch 1024, 1 torch thread)")
    ax.legend(fontsize=8)
    save(fig, RESULTS / "throughput.png")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16],
                   help="agents per team")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=1000, help="env steps per sampling measure")
    p.add_argument("--num-envs", type=int, default=None,
                   help="envs per env runner, RoMA and PPO alike (default: RoMAConfig's)")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu",
                   help="where the learner runs (cuda: num_gpus_per_learner=1)")
    p.add_argument("--out", help="default: benchmarks/results/throughput.json "
                                 "(--device cuda: throughput_cuda.json)")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads in the driver (learner); a README user gets torch's "
                        "default, one per core")
    p.add_argument("--token-encoder-dtype", choices=["auto", "float32", "bfloat16"],
                   help="RoMAConfig.training(token_encoder_dtype=...) (default: its default)")
    p.add_argument("--no-reference", action="store_true",
                   help="skip the plain-torch floor and the FLOP count (they call the "
                        "learner's `_critic_pass` / `_actor_loss` of 0.5+: for a baseline of "
                        "an older checkout)")
    p.add_argument("--plot-only", action="store_true", help="redraw the PNG from --out")
    p.add_argument("--baseline", help="another run's JSON to draw beside (before/after)")
    args = p.parse_args(argv)
    args.out = args.out or str(RESULTS / ("throughput_cuda.json" if args.device == "cuda"
                                          else "throughput.json"))
    baseline = json.loads(Path(args.baseline).read_text()) if args.baseline else None
    if args.plot_only:
        return plot(json.loads(Path(args.out).read_text()), baseline)
    if args.num_envs is None:
        from rllib_roma import RoMAConfig

        args.num_envs = RoMAConfig().num_envs_per_env_runner
    set_env_defaults()
    import ray
    import torch

    import rllib_roma  # noqa: F401
    from rllib_roma.ray_setup import init_ray

    torch.set_num_threads(args.torch_threads)
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device on this machine "
                         f"(torch {torch.__version__}); run it where a GPU is, or use "
                         "--device cpu")
    # 2 CPUs: the remote env runner of the overlapped run takes the second one.
    init_ray(num_cpus=2, logging_level="ERROR", log_to_driver=False)
    path = Path(args.out)
    out = {**base_metadata(), "settings": vars(args), "sizes": {},
           "device": torch.cuda.get_device_name(0) if args.device == "cuda" else "cpu"}
    for n in args.sizes:
        out["sizes"][f"{n}g{n}r"] = measure(n, args)
        path.write_text(json.dumps(out, indent=1))
    if Path(args.out).name == "throughput.json":          # the README's figure
        plot(out, baseline)
    ray.shutdown()


if __name__ == "__main__":
    main()
