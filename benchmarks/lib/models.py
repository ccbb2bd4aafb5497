"""The pretrained models that joins start from: which models, where their weights live,
and how a run rebuilds one (`reproduction/pretrain_2g2r.py` trains them; the reproduction
and the studies load them)."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

from benchmarks.lib import RESULTS

PRETRAINED = RESULTS / ".pretrained"
FH_2G2R = {"num_green": 2, "num_red": 2, "capacity": 8}
PP_3V1 = {"num_predators": 3, "num_prey": 1, "num_obstacles": 2, "capacity": 8}
#: env -> (setting name, env_config) of the pretrained models
SETTINGS = {"finding_home": ("2g2r", FH_2G2R), "predator_prey": ("3v1", PP_3V1)}

#: model name -> (config class in `rllib_roma`, training settings): the algorithms, and
#: the paper's two ablations of RoMA (Fig. 6).
MODELS = {
    "RoMA": ("RoMAConfig", {}),
    "MATD3Attention": ("MATD3AttentionConfig", {}),
    "MAAC": ("MAACConfig", {}),
    "RoMANoEmbedding": ("RoMAConfig", {"use_id_embedding": False}),
    "RoMANoEnsembleHeads": ("RoMAConfig", {"ensemble_heads": False}),
}
ALGOS = tuple(MODELS)


def weights_path(seed: int, tag: str = "", algo: str = "RoMA", setting: str = "2g2r") -> Path:
    name = "" if algo == "RoMA" else f"_{algo}"
    return PRETRAINED / f"{setting}{name}{tag}_seed{seed}.pkl"


def model_config(algo: str):
    """A fresh config of the model ``algo`` (a key of `MODELS`), with its settings."""
    import rllib_roma

    if algo not in MODELS:
        raise ValueError(f"algo {algo!r} unknown; allowed: {ALGOS}")
    cls, training = MODELS[algo]
    return getattr(rllib_roma, cls)().training(**training)


def require_models(seeds, command: str = "python -m benchmarks.reproduction.pretrain_2g2r"):
    """Exits naming the command that trains the 2g2r RoMA models that ``seeds`` lack."""
    missing = [s for s in seeds if not weights_path(s).exists()]
    if missing:
        raise SystemExit(f"no 2g2r model for seeds {missing}; run `{command} --seeds "
                         f"{' '.join(map(str, missing))}`")


def pretrained(model: str, seed: int, num_envs: int, dynamic: dict,
               training: dict | None = None, env: str = "finding_home"):
    """The seed's pretrained model ``model`` (2g2r; Predator-Prey: 3v1) in a fresh
    algorithm (empty replay; exploration at the pretraining's final ε = 0.05);
    ``training``: more training settings."""
    setting, env_config = SETTINGS[env]
    path = weights_path(seed, algo=model, setting=setting)
    if not path.exists():
        raise SystemExit(f"no {setting} {model} model for seed {seed} ({path}); run `python "
                         f"-m benchmarks.reproduction.pretrain_2g2r --algo {model} --env {env} "
                         f"--seeds {seed}`")
    algo = (model_config(model).environment(env, env_config=dict(env_config))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=num_envs)
            .training(exploration_initial_epsilon=0.05, **(training or {}))
            .dynamic_agents(**dynamic).debugging(seed=seed)).build_algo()
    algo.load_module_weights(pickle.loads(path.read_bytes()))
    return algo


#: What ``--token-encoder-dtype`` may name: the join runs' compute dtype of the token
#: encoders (float32 by default, the same numbers on every CPU; "auto" is bfloat16 on a
#: CPU with native bfloat16).
TOKEN_ENCODER_DTYPES = ("float32", "bfloat16", "auto")


def dtype_training(model: str | None, dtype: str | None) -> dict:
    """The training setting that runs ``model`` at ``dtype`` ({} for MAAC, whose networks
    have no token encoders, and for None: the config's default)."""
    if dtype is None or model == "MAAC":
        return {}
    return {"token_encoder_dtype": dtype}


def parameters_sha256(weights: dict) -> str:
    """A hash of a weights dump's arrays only (module, name, dtype, shape, bytes; in sorted
    order): the file's own hash also covers the module state's flags and counters, so a
    model regenerated after the state gained a flag (e.g. ``policy_embedding_hidden``)
    has a new file hash with the same parameters."""
    import numpy as np

    digest = hashlib.sha256()
    for module_id in sorted(weights):
        for name in sorted(weights[module_id]):
            value = weights[module_id][name]
            if isinstance(value, np.ndarray):
                digest.update(f"{module_id}/{name}/{value.dtype}/{value.shape}".encode())
                digest.update(np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()


def model_file(model: str, seed: int, env: str = "finding_home") -> dict:
    """Which weights file a run started from, by content: the files are regenerated on a
    fresh machine, and one pretrained before modules were built in slot order (see the
    CHANGELOG) differs from its regenerated twin."""
    path = weights_path(seed, algo=model, setting=SETTINGS[env][0])
    data = path.read_bytes()
    return {"file": path.name, "sha256": hashlib.sha256(data).hexdigest(),
            "parameters_sha256": parameters_sha256(pickle.loads(data))}
