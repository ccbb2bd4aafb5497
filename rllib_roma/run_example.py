"""What every tuned example does after building its config: run it, with or without Tune.

Flags are RLlib's own (`ray.rllib.examples.utils.add_rllib_example_script_args`):
``--stop-iters``, ``--stop-timesteps``, ``--no-tune``, ``--num-env-runners``,
``--num-envs-per-env-runner``, ``--checkpoint-at-end`` ...
"""

from __future__ import annotations

import argparse

from ray.rllib.examples.utils import add_rllib_example_script_args

from rllib_roma.callbacks import ProgressLine


def example_parser(default_iters: int, default_timesteps: int) -> argparse.ArgumentParser:
    parser = add_rllib_example_script_args(default_reward=float("inf"),
                                           default_iters=default_iters,
                                           default_timesteps=default_timesteps)
    parser.add_argument("--seed", type=int, default=0)
    return parser


def run(config, args) -> dict:
    """Trains until --stop-iters / --stop-timesteps; prints a progress line per iteration."""
    import ray
    from ray import tune

    config = config.callbacks(ProgressLine).debugging(seed=args.seed)
    if args.num_env_runners is not None:
        config = config.env_runners(num_env_runners=args.num_env_runners)
    if args.num_envs_per_env_runner is not None:
        config = config.env_runners(num_envs_per_env_runner=args.num_envs_per_env_runner)
    if not ray.is_initialized():
        ray.init(num_cpus=args.num_cpus or None, include_dashboard=False)
    stop = {"training_iteration": args.stop_iters,
            "env_runners/num_env_steps_sampled_lifetime": args.stop_timesteps}
    if args.no_tune:
        algo = config.build_algo()
        result = {}
        while True:
            result = algo.train()
            lifetime = result["env_runners"].get("num_env_steps_sampled_lifetime", 0)
            if result["training_iteration"] >= args.stop_iters or \
                    lifetime >= args.stop_timesteps:
                break
        if args.checkpoint_at_end:
            print("checkpoint:", algo.save_to_path())
        algo.stop()
        return result
    results = tune.Tuner(
        config.algo_class, param_space=config,
        run_config=tune.RunConfig(stop=stop, verbose=args.verbose,
                                  checkpoint_config=tune.CheckpointConfig(
                                      checkpoint_at_end=args.checkpoint_at_end)),
    ).fit()
    return results[0].metrics
