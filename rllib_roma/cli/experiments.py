"""What `rllib train` runs: experiments read from a YAML or Python file, or from flags.

The YAML format is RLlib's classic tuned-example format (Ray ≤ 2.40, `rllib/train.py`): a
top-level experiment name over ``run``, ``env``, ``stop`` and ``config``::

    finding-home-join:
        run: RoMA
        env: finding_home
        stop: {dynamic_agents/episodes: 4500}
        config:
            env_config: {num_green: 2, num_red: 2, schedule: [...]}
            few_shot_episodes: 500

A Python file defines ``config`` (an `AlgorithmConfig`, or a dict together with ``run``
and ``env``) and optionally ``stop``. Both give `Experiment`s; nothing here builds a config.
"""

from __future__ import annotations

import json
import runpy
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rllib_roma.cli.errors import CLIError

#: Per-experiment keys the classic format allowed besides run/env/stop/config.
EXPERIMENT_KEYS = {"run", "env", "stop", "config", "checkpoint_freq", "checkpoint_at_end",
                   "num_samples", "storage_path"}


@dataclass
class Experiment:
    name: str
    run: str | None                       # registered algorithm name (None: from config)
    env: Any = None
    stop: dict = field(default_factory=dict)
    config: Any = field(default_factory=dict)   # dict of config keys, or an AlgorithmConfig
    checkpoint_freq: int | None = None
    checkpoint_at_end: bool | None = None
    num_samples: int | None = None
    storage_path: str | None = None


def parse_json(text: str, flag: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise CLIError(f"{flag} is not valid JSON ({e.msg} at character {e.pos}): "
                       f"{text!r}") from None
    if not isinstance(value, dict):
        raise CLIError(f"{flag} must be a JSON object ({{...}}), got {text!r}")
    return value


def from_file(path: str) -> list[Experiment]:
    p = Path(path)
    if not p.is_file():
        raise CLIError(f"experiment file {path!r} does not exist")
    if p.suffix in (".yaml", ".yml"):
        return _from_yaml(p)
    if p.suffix == ".py":
        return [_from_python(p)]
    raise CLIError(f"experiment file {path!r} must end in .yaml, .yml or .py")


def _from_yaml(p: Path) -> list[Experiment]:
    import yaml

    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where else ""
        raise CLIError(f"{p} is not valid YAML{at}: "
                       f"{getattr(e, 'problem', None) or e}") from None
    if not isinstance(doc, dict) or not doc:
        raise CLIError(f"{p} must map an experiment name to {{run, env, stop, config}}")
    out = []
    for name, spec in doc.items():
        if not isinstance(spec, dict):
            raise CLIError(f"{p}: experiment {name!r} must be a mapping with keys "
                           f"{sorted(EXPERIMENT_KEYS)}, got {spec!r}")
        unknown = sorted(set(spec) - EXPERIMENT_KEYS)
        if unknown:
            raise CLIError(f"{p}: experiment {name!r} has unknown key(s) {unknown}; allowed: "
                           f"{sorted(EXPERIMENT_KEYS)}")
        if "run" not in spec:
            raise CLIError(f"{p}: experiment {name!r} has no 'run' (the algorithm, e.g. RoMA)")
        for key in ("stop", "config"):
            if not isinstance(spec.get(key) or {}, dict):
                raise CLIError(f"{p}: experiment {name!r}: {key!r} must be a mapping, got "
                               f"{spec[key]!r}")
        out.append(Experiment(name=str(name), run=str(spec["run"]), env=spec.get("env"),
                              stop=dict(spec.get("stop") or {}),
                              config=dict(spec.get("config") or {}),
                              checkpoint_freq=spec.get("checkpoint_freq"),
                              checkpoint_at_end=spec.get("checkpoint_at_end"),
                              num_samples=spec.get("num_samples"),
                              storage_path=spec.get("storage_path")))
    return out


def _from_python(p: Path) -> Experiment:
    """Runs the file as a module (not as ``__main__``) with its folder on ``sys.path``, as
    Python does for a script, and reads ``config`` and ``stop`` from it."""
    sys.path.insert(0, str(p.resolve().parent))
    try:
        ns = runpy.run_path(str(p), run_name="rllib_train_file")
    except Exception as e:   # the user's file: its error, in one line
        raise CLIError(f"{p} raised {type(e).__name__}: {e}") from None
    finally:
        sys.path.remove(str(p.resolve().parent))
    if "config" not in ns:
        raise CLIError(f"{p} defines no 'config' (an AlgorithmConfig, e.g. RoMAConfig()...)")
    stop = ns.get("stop") or {}
    if not isinstance(stop, dict):
        raise CLIError(f"{p}: 'stop' must be a dict, got {type(stop).__name__}")
    return Experiment(name=p.stem, run=ns.get("run"), env=ns.get("env"), stop=dict(stop),
                      config=ns["config"])


def from_flags(algo: str, env: str | None, config: str, stop: str) -> Experiment:
    return Experiment(name=f"{algo}_{env}" if env else algo, run=algo, env=env,
                      stop=parse_json(stop, "--stop"), config=parse_json(config, "--config"))
