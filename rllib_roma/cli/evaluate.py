"""`rllib evaluate CHECKPOINT`: the greedy policy of a checkpoint, on fixed seeds.

For RoMA and the baselines on the bundled envs: the mean return per team and its
normalized score (0 = random, 1 = scripted; `rllib_roma.anchors`), played by
`rllib_roma.evaluation` on the roster stored in the checkpoint (``env_config["members"]``,
which every join and leave rewrites). Only the RL module is loaded from the checkpoint,
no env runner and no Ray. ``--render DIR`` writes the first episode's frames and a GIF.

For any other RLlib algorithm: RLlib's own ``Algorithm.evaluate()`` with
``explore=False`` for ``--episodes`` episodes.
"""

from __future__ import annotations

from pathlib import Path

from rllib_roma.cli.configs import checkpoint_config
from rllib_roma.cli.errors import CLIError

#: How the anchors name a team size: Finding Home "3g3r", Predator-Prey "3v1".
SETTING_LABELS = {"finding_home": lambda c: f"{c['green']}g{c['red']}r",
                  "predator_prey": lambda c: f"{c['predator']}v{c['prey']}"}


def add_parser(sub) -> None:
    from rllib_roma.cli.train import add_ray_flags

    p = sub.add_parser("evaluate", help="greedy returns (and normalized scores) of a "
                                        "checkpoint on fixed seeds",
                       description="rllib evaluate CHECKPOINT --episodes N [--render DIR]")
    p.add_argument("checkpoint", help="an algorithm checkpoint folder")
    p.add_argument("--episodes", type=int, default=20, metavar="N",
                   help="greedy episodes on fixed seeds (default 20)")
    p.add_argument("--seed", type=int, default=10_000, help="first episode seed")
    p.add_argument("--render", metavar="DIR", default=None,
                   help="write the first episode's frames (PNG) and a GIF here")
    add_ray_flags(p)
    p.set_defaults(handler=evaluate_command)


def evaluate_command(args) -> int:
    if args.episodes < 1:
        raise CLIError(f"--episodes must be ≥ 1, got {args.episodes}")
    cls, config = checkpoint_config(args.checkpoint)
    env = config.env if isinstance(config.env, str) else None
    from rllib_roma.envs.registry import ENV_CLASSES

    if env in ENV_CLASSES and _has_module(args.checkpoint):
        evaluate_team_env(args, env, config)
        return 0
    if args.render:
        raise CLIError(f"--render draws the bundled envs ({', '.join(sorted(ENV_CLASSES))});"
                       f" this checkpoint's env is {config.env!r}")
    evaluate_with_rllib(args, config)
    return 0


def _module_path(checkpoint: str) -> Path:
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE

    return (Path(checkpoint).expanduser() / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER
            / COMPONENT_RL_MODULE)


def _has_module(checkpoint: str) -> bool:
    return _module_path(checkpoint).is_dir()


def load_module(checkpoint: str):
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

    return MultiRLModule.from_checkpoint(_module_path(checkpoint))


def evaluate_team_env(args, env: str, config) -> dict:
    from rllib_roma.anchors import anchor_returns, anchors_on_seeds, load_anchors
    from rllib_roma.envs import make_env
    from rllib_roma.evaluation import evaluate

    module = load_module(args.checkpoint)
    env_config = dict(config.env_config)
    probe = make_env(env, **env_config)
    counts = {t: sum(1 for a in probe.members if probe.team_of(a) == t) for t in probe.TEAMS}
    setting = SETTING_LABELS[env](counts)
    print(f"checkpoint {args.checkpoint}: {config.algo_class.__name__} on {env}, roster "
          f"{', '.join(probe.members)} ({setting}); {args.episodes} greedy episodes, seeds "
          f"{args.seed}..{args.seed + args.episodes - 1}")
    out = evaluate(module, env, env_config, episodes=args.episodes, seed=args.seed)
    anchors = load_anchors()["results"].get(env, {})
    if setting in anchors:
        source = f"anchors file, {setting}"
        span = {t: anchor_returns(env, setting, _anchor_team(env, t)) for t in out["team_return"]}
    else:                          # e.g. 2g1r after a leave: measured now, on the same seeds
        source = f"{setting} not in the anchors file: random/scripted measured on the same seeds"
        span = anchors_on_seeds(env, env_config, args.episodes, args.seed)
    for team, ret in out["team_return"].items():
        r_random, r_scripted = span[team]
        print(f"  {team:9s} mean team return {ret:9.3f}   normalized score "
              f"{(ret - r_random) / (r_scripted - r_random):7.3f}")
    print(f"  (normalized: 0 = random, 1 = scripted; {source})")
    if env == "predator_prey":
        print(f"  touches per episode {out['touches']:.2f}")
    if args.render:
        render_episode(module, env, env_config, args.seed, Path(args.render))
    return out


def _anchor_team(env: str, team: str) -> str | None:
    """Finding Home's anchors are the shared team return (no team argument)."""
    return None if env == "finding_home" else team


def render_episode(module, env_name: str, env_config: dict, seed: int, out: Path) -> None:
    """The greedy policy's episode with ``seed``: one PNG per step and ``episode.gif``."""
    from PIL import Image

    from rllib_roma.envs import make_env
    from rllib_roma.evaluation import greedy_actions

    out.mkdir(parents=True, exist_ok=True)
    env = make_env(env_name, render_mode="rgb_array", **env_config)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    while env.agents:
        obs, *_ = env.step(greedy_actions(module, obs))
        frames.append(env.render())
    env.close()
    images = [Image.fromarray(f) for f in frames]
    for i, im in enumerate(images):
        im.save(out / f"frame_{i:03d}.png")
    images[0].save(out / "episode.gif", save_all=True, append_images=images[1:],
                   duration=100, loop=0)
    print(f"  rendered {len(images)} frames to {out}/frame_*.png and {out / 'episode.gif'}")


def evaluate_with_rllib(args, config) -> dict:
    """Any algorithm: RLlib's evaluation loop, greedy, in this process."""
    from rllib_roma.cli.train import start_ray

    start_ray(args)
    config = (config.copy(copy_frozen=False)
              .env_runners(num_env_runners=0)
              .evaluation(evaluation_interval=1, evaluation_num_env_runners=0,
                          evaluation_duration=args.episodes,
                          evaluation_duration_unit="episodes",
                          evaluation_config={"explore": False})
              .debugging(seed=args.seed))
    algo = config.build_algo()
    try:
        algo.restore_from_path(str(Path(args.checkpoint).expanduser().resolve()))
        res = algo.evaluate()["env_runners"]
    finally:
        algo.stop()
    print(f"checkpoint {args.checkpoint}: {config.algo_class.__name__} on {config.env}; "
          f"{res.get('num_episodes', args.episodes)} greedy episodes")
    print(f"  episode return mean {res['episode_return_mean']:.3f} (min "
          f"{res['episode_return_min']:.3f}, max {res['episode_return_max']:.3f})")
    for agent, value in (res.get("agent_episode_returns_mean") or {}).items():
        print(f"  {agent:12s} return mean {value:.3f}")
    return res
