"""Small builders shared by the RoMA tests."""

import copy

import numpy as np
import torch

from rllib_roma import RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import roma_module_spec

TINY = dict(hidden_dim=8, embedding_dim=4, num_heads=2, policy_feature_dim=16,
            value_feature_dim=8, block_hidden_dim=8)

#: RoMA and the paper's baselines: the shared algorithm tests run over all three (as
#: BenchMARL's tests run over its algorithm registry).
ALGORITHMS = ("RoMA", "MATD3Attention", "MAAC")


def config_class(name: str):
    import rllib_roma

    return getattr(rllib_roma, f"{name}Config")


def algorithm_class(name: str):
    import rllib_roma

    return getattr(rllib_roma, name)


def local_learner(algo):
    """The algorithm's learner in this process (``num_learners=0``), through RLlib's public
    `LearnerGroup.foreach_learner` (a local learner returns the object itself)."""
    results = algo.learner_group.foreach_learner(lambda learner: learner)
    return results.result_or_errors[0].get()


def build_module(env="finding_home", env_config=None, inference_only=False, seed=0, **training):
    cfg = RoMAConfig().environment(env, env_config=env_config or {}).training(**training)
    probe = cfg.make_probe_env()
    mc = cfg.roma_model_config(probe)
    agents = cfg.initial_agent_ids(probe)
    first = probe.possible_agents[0]
    torch.manual_seed(seed)
    spec = roma_module_spec(mc, agents, probe.observation_spaces[first],
                            probe.action_spaces[first], inference_only,
                            classes=cfg.module_classes())
    return spec.build(), copy.deepcopy(probe)     # stepped by the tests: not the shared probe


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


#: A net just large enough for behaviour cloning of the scripted Finding Home policy to
#: separate the two types (with ``TINY``'s 4-dim embeddings it stalls at ~0.9 accuracy in
#: some seeds; with these it reached newcomer-measure levels 0.7–1.0 in 5 of 5 seeds).
CLONABLE = dict(hidden_dim=16, embedding_dim=8, num_heads=2, policy_feature_dim=16,
                value_feature_dim=8, block_hidden_dim=16)


def clone_scripted_policy(algo, env_config, rounds=2, episodes=20, steps=300, lr=1e-2):
    """Makes the old agents competent in seconds (RL would take minutes): behaviour cloning
    of the scripted Finding Home policy into the shared policy layers and the agents'
    policy embeddings and selectors. Round 1 clones the scripted agents' states; later
    rounds add states the module itself visits (half its own greedy actions), labelled by
    the scripted policy (DAgger), so the clone does not drift off its data. Copies the
    result into the target networks and pushes it to the env runners."""
    from rllib_roma.envs import make_env
    from rllib_roma.envs.policies import scripted_actions
    from torch.nn import functional as F

    from rllib_roma.evaluation import greedy_actions

    env = make_env("finding_home", **env_config)
    m = local_learner(algo).module
    agents = [m[a] for a in m.agent_module_ids()]
    params = list(m.shared.policy.parameters()) + [
        p for a in agents for p in (a.policy_embedding, a.policy_selector)]
    opt = torch.optim.Adam(params, lr=lr)
    rng = np.random.default_rng(0)
    tok, msk, slot, act = [], [], [], []
    for r in range(rounds):
        own_share = 0.0 if r == 0 else 0.5
        for ep in range(episodes):
            obs, _ = env.reset(seed=1000 * r + ep)
            while env.agents:
                scripted = scripted_actions(env)
                acting = {a: obs[a] for a in obs if a in scripted}
                own = greedy_actions(m, acting) if own_share else {}
                for a, o in acting.items():
                    tok.append(o["tokens"])
                    msk.append(o["mask"] > 0.5)
                    slot.append(env.roster.slot_index[a])
                    act.append(scripted[a])
                obs, *_ = env.step({a: own[a] if rng.random() < own_share else scripted[a]
                                    for a in acting})
        x_tok, x_msk = torch.tensor(np.array(tok)), torch.tensor(np.array(msk))
        x_slot, y = torch.tensor(slot), torch.tensor(act)
        for _ in range(steps):
            loss = F.nll_loss(m.policy_logits(x_tok, x_msk, x_slot), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        m.shared.target_policy.load_state_dict(m.shared.policy.state_dict())
        for a in agents:
            for name in ("policy_embedding", "policy_selector"):
                a.target[name].copy_(getattr(a, name))
    algo.push_weights()
    return loss.item()


#: The few-shot learning tests' join: a red newcomer into a behaviour-cloned 3g1r team.
RED_JOIN_ENV = {"num_green": 3, "num_red": 1, "capacity": {"green": 3, "red": 2}}


def red_join_config(dtype: str, seed: int, **dynamic):
    return (RoMAConfig().environment("finding_home", env_config=RED_JOIN_ENV)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
            .training(exploration_initial_epsilon=0.05, train_batch_size_per_learner=256,
                      num_steps_sampled_before_learning_starts=500,
                      token_encoder_dtype=dtype, **CLONABLE)
            .dynamic_agents(**{"adaptation_mode": "few_shot", "few_shot_episodes": 10_000,
                               "init_search_total_episodes": 60, **dynamic})
            .debugging(seed=seed))


def red_join(dtype: str, seed: int, points, **dynamic) -> dict:
    """The red newcomer's join, under ``dtype``, with ``dynamic`` settings on top: its
    newcomer score (20 fixed-seed episodes) at the join, at the start search's decision
    and after each of ``points`` learning iterations, and what stayed frozen. The old
    team is cloned in float32 whatever the join's dtype: cloned under bfloat16 autocast
    its red policy came out weaker (red_0's copy scored 0.44-0.49 against 0.96, seed 0),
    which is the fixture, not the join."""
    from rllib_roma.evaluation import newcomer_score

    teacher = red_join_config("float32", seed, **dynamic).build_algo()
    try:
        clone_scripted_policy(teacher, RED_JOIN_ENV)
        weights = teacher.learner_group.get_state(
            components="learner/rl_module")["learner"]["rl_module"]
    finally:
        teacher.stop()
    algo = red_join_config(dtype, seed, **dynamic).build_algo()
    try:
        algo.load_module_weights(weights)
        m = local_learner(algo).module
        (new,) = algo.add_agents("red")
        frozen = {(mid, n): t.clone() for mid in m.keys() if mid != new
                  for n, t in m[mid].state_dict().items() if n != "critic_update_count"}
        env_config = {**RED_JOIN_ENV, "members": algo.dynamic_agents.members}

        def score():
            return newcomer_score(m, "finding_home", env_config, [new], episodes=20)["score"]

        out = {"at_join": score()}
        while algo.dynamic_agents.search is not None:
            algo.train()
        out["chosen"] = [e["chosen"] for e in algo.dynamic_agents.events
                         if e["event"] == "init_search"]
        decided = {n: p.detach().clone() for n, p in m[new].named_parameters()}
        out["decided"], out["after"], done = score(), {}, 0
        for point in points:
            while done < point:
                algo.train()
                done += 1
            out["after"][point] = score()
    finally:
        algo.stop()
    out["frozen_unchanged"] = all(torch.equal(t, m[mid].state_dict()[n])
                                  for (mid, n), t in frozen.items())
    out["own_moved"] = any(not torch.equal(p, decided[n])
                           for n, p in m[new].named_parameters())
    out["newcomer"] = new
    return out


def snapshot(lrn):
    """Every parameter and buffer of every module, and every optimizer's state."""
    params = {(mid, n): t.detach().clone() for mid in lrn.module.keys()
              for n, t in lrn.module[mid].state_dict().items() if n != "critic_update_count"}
    optim = {}
    for name, opt in ((f"{mid}_{n}", o) for mid in lrn.module.keys()
                      for n, o in lrn.get_optimizers_for_module(mid)):
        for i, st in enumerate(opt.state_dict()["state"].values()):
            for k, v in st.items():
                optim[(name, i, k)] = v.clone() if torch.is_tensor(v) else v
    return params, optim


def changed(before, after):
    """Module ids with any parameter that differs between two snapshots."""
    return sorted({mid for (mid, name) in before
                   if (mid, name) in after and not torch.equal(before[(mid, name)],
                                                               after[(mid, name)])})


def train_until_learning(algo, iters=2):
    result = None
    while len(algo.replay) < algo.config.num_steps_sampled_before_learning_starts:
        result = algo.train()
    for _ in range(iters):
        result = algo.train()
    return result


def train_until_return(algo, env_config, *, margin, floor, budget, every=50, episodes=20):
    """Trains until the greedy team return (green) is ``margin`` above its start and above
    ``floor``, evaluated every ``every`` iterations, for at most ``budget`` iterations.
    Returns (start, end, iterations): the learning tests assert on them, and stop as soon
    as the return has risen rather than always spending the whole budget."""
    from rllib_roma.evaluation import evaluate

    module = local_learner(algo).module

    def greedy_return():
        return evaluate(module, "finding_home", env_config,
                        episodes=episodes)["team_return"]["green"]

    start = end = greedy_return()
    done = 0
    while done < budget:
        for _ in range(min(every, budget - done)):
            algo.train()
        done += min(every, budget - done)
        end = greedy_return()
        if end > start + margin and end > floor:
            break
    return start, end, done
