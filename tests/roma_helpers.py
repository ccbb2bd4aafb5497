"""Small builders shared by the RoMA tests."""

import numpy as np
import torch

from rllib_roma import RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import roma_module_spec

TINY = dict(hidden_dim=8, embedding_dim=4, num_heads=2, policy_feature_dim=16,
            value_feature_dim=8, block_hidden_dim=8)


def build_module(env="finding_home", env_config=None, inference_only=False, seed=0, **training):
    cfg = RoMAConfig().environment(env, env_config=env_config or {}).training(**training)
    probe = cfg.make_probe_env()
    mc = cfg.roma_model_config(probe)
    agents = cfg.initial_agent_ids(probe)
    first = probe.possible_agents[0]
    torch.manual_seed(seed)
    spec = roma_module_spec(mc, agents, probe.observation_spaces[first],
                            probe.action_spaces[first], inference_only)
    return spec.build(), probe


def joint_batch(probe, seed=0, steps=3):
    """Real observations from the env, as one joint batch row per step (all agents)."""
    env = probe.par_env
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
        agents = env.agents
        rows.append({
            "slot": [env.roster.slot_index[a] for a in agents],
            "tokens": np.stack([obs[a]["tokens"] for a in agents]),
            "mask": np.stack([obs[a]["mask"] for a in agents]) > 0.5,
            "actions": rng.integers(5, size=len(agents)),
        })
    B = len(rows)
    slot = torch.tensor(np.stack([r["slot"] for r in rows]), dtype=torch.long)
    tokens = torch.tensor(np.stack([r["tokens"] for r in rows]))
    mask = torch.tensor(np.stack([r["mask"] for r in rows]))
    actions = torch.tensor(np.stack([r["actions"] for r in rows]), dtype=torch.long)
    T = tokens.shape[2]
    S = len(env.possible_agents)
    cols = torch.arange(T)
    token_slot = torch.where(cols < S, cols, torch.full_like(cols, -1)).expand(B, T).clone()
    return {"slot": slot, "tokens": tokens, "mask": mask, "actions": actions,
            "token_slot": token_slot}


def all_q(module, b, twin=0, slot=None, tokens=None, mask=None, actions=None, valid=None):
    slot = b["slot"] if slot is None else slot
    tokens = b["tokens"] if tokens is None else tokens
    mask = b["mask"] if mask is None else mask
    actions = b["actions"] if actions is None else actions
    valid = (slot >= 0) if valid is None else valid
    onehot = torch.nn.functional.one_hot(actions.clamp_min(0), 5).float()
    u, tab = module.critic_inputs(tokens, mask, b["token_slot"], slot, valid, onehot)
    x = module.critic_action_inputs(twin, u, onehot, slot, tab)
    return module.critic_values(twin, x, valid, slot, tab)


def tune_two_iterations(trainable, config, storage_path):
    """A Tune run of 2 training iterations; returns its ResultGrid."""
    from ray import tune

    return tune.Tuner(
        trainable, param_space=config,
        run_config=tune.RunConfig(stop={"training_iteration": 2},
                                  storage_path=str(storage_path), verbose=0),
    ).fit()
