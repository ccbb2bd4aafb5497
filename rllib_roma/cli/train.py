"""`rllib train`: experiments from a file or flags, run as Tune experiments.

Every run goes through `tune.Tuner` (as RLlib's old CLI went through `tune.run`), on the
new API stack: checkpoints, sweeps (`grid_search`, ``--num-samples``), ``--resume`` of a
stopped experiment, and ``--restore`` of an algorithm checkpoint all come from Tune and
RLlib. RoMA's roster changes run inside the trial (`DynamicAgentsCallback`), from the
``env_config`` schedule or the ``agent_schedule`` setting.
"""

from __future__ import annotations

import argparse
import difflib
import functools
import sys
from pathlib import Path

from ray.tune.stopper import Stopper

from rllib_roma.cli.configs import (
    algorithm_class,
    build_config,
    check_env,
    checkpoint_config,
    stop_criteria,
    validate,
)
from rllib_roma.cli.errors import CLIError
from rllib_roma.cli.experiments import Experiment, from_file, from_flags, parse_json

#: One line per stop key that no result carries (set by `StopWhen` in the driver).
STOP_KEY_ERRORS: list[str] = []


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train", help="train an algorithm from a YAML/Python file or from flags (Tune)",
        description="rllib train -f FILE.yaml | rllib train file FILE.(yaml|py) | "
                    "rllib train --algo RoMA --env finding_home --config '{...}' "
                    "--stop '{...}'")
    p.add_argument("target", nargs="*", metavar="file FILE",
                   help="'file' followed by a .yaml or .py experiment file")
    p.add_argument("-f", "--config-file", metavar="FILE",
                   help="a .yaml (classic tuned-example format) or .py experiment file")
    p.add_argument("--algo", "--run", dest="algo", help="registered algorithm (RoMA, PPO, ...)")
    p.add_argument("--env", help="registered env (finding_home, CartPole-v1, ...)")
    p.add_argument("--config", default="{}", help="config keys as a JSON object")
    p.add_argument("--stop", default="{}", help="stop criteria as a JSON object, e.g. "
                   "'{\"training_iteration\": 10}'")
    p.add_argument("--name", help="experiment name (default: the file's or algo_env)")
    p.add_argument("--checkpoint-freq", type=int, default=None, metavar="N",
                   help="checkpoint every N iterations (default 0: never)")
    p.add_argument("--checkpoint-at-end", action=argparse.BooleanOptionalAction,
                   default=None, help="checkpoint when a trial ends (default: on)")
    p.add_argument("--storage-path", default=None,
                   help="where Tune writes results and checkpoints (default ~/ray_results)")
    p.add_argument("--num-samples", type=int, default=None, metavar="N",
                   help="trials per grid point")
    p.add_argument("--restore", metavar="CHECKPOINT",
                   help="start from an algorithm checkpoint (its config, roster, weights)")
    p.add_argument("--resume", action="store_true",
                   help="resume the stopped Tune experiment of this name and storage path")
    add_ray_flags(p)
    p.set_defaults(handler=train)


def add_ray_flags(p) -> None:
    p.add_argument("--ray-address", default=None,
                   help="connect to this Ray cluster (default: $RAY_ADDRESS, else start one)")
    p.add_argument("--num-cpus", type=int, default=None,
                   help="CPUs of a Ray started here (not with --ray-address)")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more output (-v: Tune's trial table, -vv: Ray's logs)")


def start_ray(args) -> None:
    from rllib_roma.ray_setup import cluster_address, init_ray

    if args.num_cpus is not None and cluster_address(args.ray_address) is not None:
        raise CLIError(f"--num-cpus {args.num_cpus} sizes a Ray started here; a cluster "
                       f"({cluster_address(args.ray_address)}) has its own resources")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise CLIError(f"--num-cpus must be ≥ 1, got {args.num_cpus}")
    init_ray(args.ray_address, num_cpus=args.num_cpus,
             logging_level="INFO" if args.verbose >= 2 else "ERROR")


def experiments_of(args) -> list[Experiment]:
    path = args.config_file
    if args.target:
        if args.target[0] != "file" or len(args.target) != 2 or path:
            raise CLIError(f"unexpected argument(s) {' '.join(args.target)!r}; use "
                           "'rllib train file FILE' or 'rllib train -f FILE'")
        path = args.target[1]
    if path:
        if args.algo or args.env:
            raise CLIError("--algo/--env come from the experiment file; give either a file "
                           "or --algo/--env")
        exps = from_file(path)
        extra_config = parse_json(args.config, "--config")
        extra_stop = parse_json(args.stop, "--stop")
        for e in exps:                       # flags refine what the file says
            if isinstance(e.config, dict):
                e.config = {**e.config, **extra_config}
            elif extra_config:
                raise CLIError(f"--config cannot change {path}'s AlgorithmConfig; edit the "
                               "file or use a YAML file")
            e.stop = {**e.stop, **extra_stop}
        return exps
    if not args.algo and not args.restore:
        raise CLIError("nothing to train: give -f FILE, 'file FILE', or --algo ALGO --env ENV")
    return [from_flags(args.algo, args.env, args.config, args.stop)] if args.algo else \
        [Experiment(name="restored", run=None, stop=parse_json(args.stop, "--stop"),
                    config=parse_json(args.config, "--config"))]


def restore_weights(algorithm, *, path: str, **kwargs) -> None:
    """``on_algorithm_init``: the trial starts from the checkpoint's full state."""
    algorithm.restore_from_path(path)


def make_config(exp: Experiment, restore: str | None):
    """(algorithm class, config, Tune param space or None) of one experiment."""
    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    if restore is not None:
        cls, base = checkpoint_config(restore)
        if exp.run and algorithm_class(exp.run) is not cls:
            raise CLIError(f"--restore {restore!r} holds a {cls.__name__} checkpoint, not "
                           f"{exp.run}")
        values = dict(exp.config)
        if "env_config" in values:           # keep the checkpoint's roster ("members")
            values["env_config"] = {**base.env_config, **values["env_config"]}
        base.callbacks(on_algorithm_init=functools.partial(
            restore_weights, path=str(Path(restore).expanduser().resolve())))
        config, space = build_config(cls, None, values, base=base)
        return cls, config, space
    if isinstance(exp.config, AlgorithmConfig):
        config = exp.config.copy(copy_frozen=False)
        validate(config)
        return config.algo_class, config, None
    if not isinstance(exp.config, dict):
        raise CLIError(f"experiment {exp.name!r}: config must be an AlgorithmConfig or a "
                       f"dict, got {type(exp.config).__name__}")
    cls = algorithm_class(exp.run)
    check_env(exp.env if exp.env is not None else exp.config.get("env"))
    config, space = build_config(cls, exp.env, exp.config)
    return cls, config, space


def with_progress_line(config):
    """RoMA-family trials print one line per iteration (phase, roster, return)."""
    from rllib_roma.algorithms import RoMA
    from rllib_roma.callbacks import ProgressLine

    if not issubclass(config.algo_class, RoMA):
        return config
    classes = config.callbacks_class if isinstance(config.callbacks_class, list) \
        else [config.callbacks_class]
    if ProgressLine not in classes:
        config.callbacks(callbacks_class=[*classes, ProgressLine])
    return config


class StopWhen(Stopper):
    """Tune's dict stop, except that a key no result carries is an error: Tune's own only
    warns and trains forever (`tune/experiment/trial.py`, `Trial.should_stop`). At module
    level, so that Tune's experiment state pickles it by reference."""

    def __init__(self, criteria: dict):
        self.criteria = dict(criteria)

    def __call__(self, trial_id, result) -> bool:
        from ray.tune.utils import flatten_dict

        flat = flatten_dict(result, delimiter="/")
        for key, value in self.criteria.items():
            if key not in flat:
                numeric = sorted((k for k, v in flat.items() if isinstance(v, int | float)
                                  and not k.startswith("config/")),
                                 key=lambda k: (k.count("/"), k))
                near = difflib.get_close_matches(key, numeric, n=3)
                STOP_KEY_ERRORS.append(
                    f"stop key {key!r} is not in the results"
                    + (f" (did you mean {', '.join(map(repr, near))}?)" if near else "")
                    + f"; numeric keys include {', '.join(numeric)[:600]}")
                return True
            if flat[key] >= value:
                return True
        return False

    def stop_all(self) -> bool:
        return bool(STOP_KEY_ERRORS)


def train(args) -> int:
    from ray import tune

    exps = experiments_of(args)
    if args.resume and args.restore:
        raise CLIError("--resume continues a Tune experiment, --restore starts from an "
                       "algorithm checkpoint; give one")
    for flag in ("checkpoint_freq", "num_samples"):
        value = getattr(args, flag)
        if value is not None and value < (1 if flag == "num_samples" else 0):
            raise CLIError(f"--{flag.replace('_', '-')} must be "
                           f"{'≥ 1' if flag == 'num_samples' else '≥ 0'}, got {value}")
    plans = []
    for exp in exps:                         # every experiment checked before any runs
        cls, config, space = make_config(exp, args.restore)
        config = with_progress_line(config)
        if space is not None:                # the sweep's space was made before the callback
            space["callbacks"] = config.callbacks_class
        plans.append((exp, cls, config, space, stop_criteria(exp.stop)))
    start_ray(args)
    failed = 0
    for exp, cls, config, space, stop in plans:
        name = args.name or exp.name
        storage = str(Path(args.storage_path or exp.storage_path
                           or Path.home() / "ray_results").expanduser().resolve())
        run_config = tune.RunConfig(
            name=name, storage_path=storage, stop=StopWhen(stop),
            verbose=min(1 + args.verbose, 3) if args.verbose else 1,
            checkpoint_config=tune.CheckpointConfig(
                checkpoint_frequency=_first(args.checkpoint_freq, exp.checkpoint_freq, 0),
                checkpoint_at_end=_first(args.checkpoint_at_end, exp.checkpoint_at_end,
                                         True)))
        if args.resume:
            path = Path(storage) / name
            if not tune.Tuner.can_restore(str(path)):
                raise CLIError(f"--resume: no Tune experiment to resume at {str(path)!r}")
            tuner = tune.Tuner.restore(str(path), trainable=cls, resume_errored=True)
        else:
            tuner = tune.Tuner(cls, param_space=space if space is not None else config,
                               tune_config=tune.TuneConfig(num_samples=_first(
                                   args.num_samples, exp.num_samples, 1)),
                               run_config=run_config)
        STOP_KEY_ERRORS.clear()
        results = tuner.fit()
        if STOP_KEY_ERRORS:
            raise CLIError(STOP_KEY_ERRORS[0])
        for r in results:
            if r.error is not None:
                failed += 1
                print(f"{name}: trial failed: {type(r.error).__name__}: {r.error}",
                      file=sys.stderr)
            elif r.checkpoint is not None:
                print(f"checkpoint: {r.checkpoint.path}")
            else:
                print(f"{name}: trial ended without a checkpoint (--checkpoint-at-end is off)")
    return 1 if failed else 0


def _first(*values):
    return next(v for v in values if v is not None)
