"""Few-shot without the newcomer's type (issue 8): the newcomer score, the type-agnostic
default start (its search in real training episodes, with the newcomer frozen), the
few-shot learning rate and batches, and a short few-shot phase that raises a newcomer's
score with the shared weights bitwise frozen (on a behaviour-cloned team; the RL-trained
models and the paper's sizes are measured by `benchmarks/studies/few_shot.py`)."""

import numpy as np
import pytest
import torch
from rllib_roma.envs import FindingHomeEnv
from rllib_roma.envs.base import _DIRECTIONS
from roma_helpers import TINY, local_learner, red_join, train_until_learning

import rllib_roma.evaluation as evaluation
from rllib_roma import SHARED_MODULE_ID, RoMAConfig
from rllib_roma.algorithms.roma.data.joint_replay_buffer import JointReplayBuffer

FH = {"num_green": 1, "num_red": 1, "capacity": 3}


# ---------------------------------------------------------------------------- the score
class ScriptedModule:
    """Stands in for a trained module: every agent it is asked about plays the scripted
    Finding Home policy, read off its own tokens as a module would (its absolute state, its
    home's relative position), except ``random_agents``, which act uniformly at random,
    drawn exactly as `play_episodes` draws for its "random" controller (one generator per
    episode, seeded ``seed + episode``, agents in slot order). Only the newcomer score's
    "module" run asks it about the newcomers, so a random agent's row k is episode k."""

    def __init__(self, random_agents=(), seed=10_000):
        self.random_agents, self.seed, self.rngs = list(random_agents), seed, {}
        self.layout = FindingHomeEnv().layout

    def __contains__(self, agent_id):
        return True

    def _scripted(self, agent_id, tokens):
        S, f = self.layout.num_agent_slots, self.layout.fields
        own = tokens[np.arange(len(tokens)), tokens[:, :S, 4].argmax(axis=1)]
        v = own[:, f["vel"]].astype(np.float64)[:, None]                   # (B, 1, 2)
        colour = self.layout.colours.index(agent_id.split("_")[0])
        home = tokens[:, S:][tokens[:, S:, f["colour"].start + colour] == 1.0]
        rel = home[:, f["pos"]].astype(np.float64)[:, None]                # home - p
        dt, damping, accel = 0.1, 0.25, 5.0                                # mpe2's, FH's
        v1 = v * (1 - damping) + _DIRECTIONS[None] * accel * dt
        return np.linalg.norm(v * dt + v1 * dt - rel, axis=-1).argmin(axis=1)

    def forward_inference(self, batch):
        out = {a: self._scripted(a, b["obs"]["tokens"].numpy()) for a, b in batch.items()}
        rows = max((len(out[a]) for a in self.random_agents if a in out), default=0)
        for k in range(rows):
            rng = self.rngs.setdefault(k, np.random.default_rng(self.seed + k))
            for a in self.random_agents:
                if a in out:
                    out[a][k] = int(rng.integers(5))
        return {a: {"actions": torch.tensor(x)} for a, x in out.items()}


def test_newcomer_score_is_one_for_scripted_newcomers():
    env_config = {"num_green": 2, "num_red": 2}
    out = evaluation.newcomer_score(ScriptedModule(), "finding_home",
                                    env_config, ["green_1", "red_1"], episodes=10)
    assert out["returns"]["module"] == pytest.approx(out["returns"]["scripted"])
    assert out["score"] == pytest.approx(1.0)
    assert out["returns"]["random"] < out["returns"]["scripted"] - 5


def test_newcomer_score_is_zero_for_random_newcomers():
    env_config = {"num_green": 2, "num_red": 2}
    module = ScriptedModule(random_agents=["green_1", "red_1"])
    out = evaluation.newcomer_score(module, "finding_home", env_config, ["green_1", "red_1"],
                                    episodes=40)
    assert out["returns"]["module"] == pytest.approx(out["returns"]["random"])
    assert out["score"] == pytest.approx(0.0, abs=1e-9)


def test_newcomer_score_rejects_agents_that_are_not_present():
    with pytest.raises(ValueError, match=r"newcomers \['green_5'\].*not present"):
        evaluation.newcomer_score(ScriptedModule(), "finding_home",
                                  {"num_green": 2, "num_red": 2}, ["green_5"], episodes=1)
    with pytest.raises(ValueError, match="non-empty"):
        evaluation.newcomer_score(ScriptedModule(), "finding_home",
                                  {"num_green": 2, "num_red": 2}, [], episodes=1)


def test_episodes_side_by_side_play_as_one_after_another(ray_session):
    """`play_episodes` batches its episodes' module actions in one forward pass per step;
    the returns and touches are those of playing the seeds one at a time."""
    algo = config({"num_green": 2, "num_red": 2, "capacity": 4}).build_algo()
    try:
        module = local_learner(algo).module
        env_config = {**algo.config.env_config, "members": algo.dynamic_agents.members}

        def kinds(env, a):
            return {"green_1": "random", "red_1": "scripted"}.get(a, "module")

        together = evaluation.play_episodes(module, "finding_home", env_config, 6, 500, kinds)
        alone = [evaluation.play_episodes(module, "finding_home", env_config, 1, 500 + i,
                                          kinds) for i in range(6)]
        for team, returns in together["team_return"].items():
            assert returns == [a["team_return"][team][0] for a in alone]
        assert together["touches"] == [a["touches"][0] for a in alone]
        assert len(set(together["team_return"]["green"])) > 1     # six different episodes
    finally:
        algo.stop()


# ---------------------------------------------------------------------------- replay rows
def test_rows_with_slots_finds_exactly_the_rows_with_those_agents():
    buf = JointReplayBuffer(100, num_agent_slots=4, num_tokens=6, token_dim=3, seed=0)

    def row(slots):
        n = len(slots)
        z = np.zeros((n, 6, 3), np.float32)
        m = np.zeros((n, 6), bool)
        m[:, slots] = True
        return {"slots": np.array(slots), "obs_tokens": z, "obs_mask": m, "next_tokens": z,
                "next_mask": m, "actions": np.zeros(n, int), "rewards": np.zeros(n),
                "terminated": np.zeros(n, bool), "next_present": np.ones(n, bool)}

    buf.add_rows([row([0, 1]), row([0, 1, 2]), row([0, 1]), row([1, 2, 3])])
    assert buf.rows_with_slots([2]).tolist() == [1, 3]
    assert buf.rows_with_slots([3]).tolist() == [3]
    batch = buf.sample(64, buf.rows_with_slots([2]))
    assert (batch["agent_slot"] == 2).any(axis=1).all()
    buf.add_rows([row([2])])                                # the cache follows new rows
    assert buf.rows_with_slots([2]).tolist() == [1, 3, 4]


# ---------------------------------------------------------------------------- the start
def config(env_config=None, **dynamic):
    return (RoMAConfig().environment("finding_home", env_config=env_config or dict(FH))
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(**{"few_shot_episodes": 40, **dynamic})
            .debugging(seed=0))


def own_parameters(module, agent_id):
    return {n: p.detach().clone() for n, p in module[agent_id].named_parameters()}


def test_default_start_never_reads_the_team(ray_session):
    """The default ("search") starts every newcomer at the mean of *all* agents, so a
    green and a red newcomer start identically; then it wears each option (that mean, a
    copy of every existing agent of either team) for a few episodes, frozen, and keeps
    the one whose episodes earned it the most."""
    assert RoMAConfig().new_agent_init == "search"
    assert RoMAConfig().init_search_design == "parallel"
    starts = {}
    for team in ("green", "red"):
        # 28 episodes = 7 blocks: enough for all three options (`max_options`).
        algo = config(init_search_total_episodes=28).build_algo()
        try:
            m = local_learner(algo).module
            (new,) = algo.add_agents(team)
            expected = {n: (p + dict(m["red_0"].named_parameters())[n]) / 2
                        for n, p in m["green_0"].named_parameters()}
            starts[team] = own_parameters(m, new)
            for n, p in starts[team].items():      # its start; the first draw comes
                assert torch.allclose(p, expected[n]), n     # with the next iteration
            while algo.dynamic_agents.search is not None:
                assert algo.dynamic_agents.nothing_trains()      # the newcomer is frozen
                algo.train()
            (event,) = [e for e in algo.dynamic_agents.events if e["event"] == "init_search"]
            returns = event["returns"][new]
            assert set(returns) == {"mean", "green_0", "red_0"}
            assert all(r is not None for r in returns.values())
            chosen = event["chosen"][new]
            assert chosen == max(returns, key=returns.get)
            if chosen != "mean":          # an exact copy (the old agent is frozen meanwhile)
                after, source = own_parameters(m, new), own_parameters(m, chosen)
                assert all(torch.equal(after[n], source[n]) for n in after)
            assert not algo.dynamic_agents.nothing_trains()      # now it trains
        finally:
            algo.stop()
    for n in starts["green"]:
        assert torch.equal(starts["green"][n], starts["red"][n]), n


def test_the_parallel_search_decides_all_newcomers_of_a_join_together(ray_session):
    """Two newcomers search at once, both frozen, each wearing a drawn option per
    iteration; both are decided after their own episodes and train from then on."""
    algo = config(init_search_total_episodes=12).build_algo()
    try:
        new = algo.add_agents("green") + algo.add_agents("red")
        lrn, dyn = local_learner(algo), algo.dynamic_agents
        iterations = 0
        while dyn.search is not None:
            assert sorted(set(lrn.module.keys()) - set(lrn.frozen_module_ids())) == []
            assert sorted(dyn.search.undecided()) == sorted(new)
            algo.train()
            iterations += 1
        (event,) = [e for e in dyn.events if e["event"] == "init_search"]
        assert event["design"] == "parallel" and sorted(event["chosen"]) == sorted(new)
        assert iterations <= 4                    # 12 own episodes at 4 per iteration
        assert sorted(set(lrn.module.keys()) - set(lrn.frozen_module_ids())) == sorted(new)
    finally:
        algo.stop()


def test_a_newcomer_trains_as_soon_as_its_search_has_chosen(ray_session):
    algo = config(init_search_design="sequential", init_search_episodes=4).build_algo()
    try:
        algo.add_agents("green")
        algo.add_agents("red")
        lrn, dyn = local_learner(algo), algo.dynamic_agents
        while dyn.search is not None and dyn.search.current[0] == "green_1":
            assert sorted(set(lrn.module.keys()) - set(lrn.frozen_module_ids())) == []
            algo.train()
        assert "green_1" in dyn.search.chosen and dyn.search.current[0] == "red_1"
        assert sorted(set(lrn.module.keys()) - set(lrn.frozen_module_ids())) == ["green_1"]
    finally:
        algo.stop()


def test_all_mean_and_random_starts(ray_session):
    algo = config(new_agent_init="all_mean").build_algo()
    try:
        m = local_learner(algo).module
        algo.add_agents("red")
        assert torch.allclose(m["red_1"].critic_embedding,
                              (m["green_0"].critic_embedding + m["red_0"].critic_embedding) / 2)
        assert algo.dynamic_agents.search is None
    finally:
        algo.stop()
    algo = config(new_agent_init="random").build_algo()
    try:
        m = local_learner(algo).module
        algo.add_agents("red")
        assert torch.equal(m["red_1"].policy_selector, torch.zeros_like(
            m["red_1"].policy_selector))                            # uniform mix, as built
    finally:
        algo.stop()


def test_few_shot_lr_applies_to_the_newcomer_during_the_phase_only(ray_session):
    algo = config(few_shot_lr=0.02, few_shot_episodes=4, new_agent_init="all_mean") \
        .training(selector_lr=5e-3).build_algo()
    try:
        lrn = local_learner(algo)

        def lrs(mid):
            """{network: {"embedding" / "selector": lr}}."""
            out = {}
            for net in ("policy", "critic"):
                opt = lrn.get_optimizer(mid, net)
                kind = {id(p): n.split("_")[-1] for n, p in lrn.module[mid].named_parameters()}
                out[net] = {kind[id(g["params"][0])]: g["lr"] for g in opt.param_groups}
            return out

        normal = {"embedding": 1e-3, "selector": 5e-3}
        algo.add_agents("green")
        assert lrs("green_1") == {"policy": {"embedding": 0.02, "selector": 0.02},
                                  "critic": {"embedding": 0.02, "selector": 0.02}}
        assert lrs("green_0") == {"policy": normal, "critic": normal}
        while algo.dynamic_agents.phase == "few_shot":
            algo.train()
        assert lrs("green_1") == {"policy": normal, "critic": normal}
    finally:
        algo.stop()


@pytest.mark.parametrize("full_up_to, lr", [(1, 0.01), (2, 0.02), (None, 0.02)])
def test_few_shot_lr_is_shared_out_among_more_newcomers_than_full_up_to(ray_session,
                                                                       full_up_to, lr):
    algo = config(few_shot_lr=0.02, few_shot_lr_full_up_to=full_up_to, few_shot_episodes=4,
                  new_agent_init="all_mean").build_algo()
    try:
        lrn = local_learner(algo)
        new = algo.add_agents("green", 2)
        assert len(new) == 2
        for mid in new:
            for net in ("policy", "critic"):
                assert {g["lr"] for g in lrn.get_optimizer(mid, net).param_groups} == {lr}
    finally:
        algo.stop()


def _agent_rates(algo, agent_id):
    """Every rate of ``agent_id``'s optimizers (policy and critic, every group)."""
    lrn = local_learner(algo)
    return {g["lr"] for net in ("policy", "critic")
            for g in lrn.get_optimizer(agent_id, net).param_groups}


def _updates(algo):
    return int(local_learner(algo).module.shared.critic_update_count)


def _train_until_updates(algo, n):
    """Trains until the learner has run ``n`` more updates than now (or fails)."""
    start = _updates(algo)
    for _ in range(200):
        if _updates(algo) - start >= n:
            return
        algo.train()
    raise AssertionError(f"fewer than {n} learner updates in 200 iterations")


def _decay(u: int) -> float:
    """The default half-life's factor at a newcomer's update u (none if it is off)."""
    half_life = RoMAConfig().few_shot_lr_half_life_updates
    return 0.5 ** (u / half_life) if half_life else 1.0


def warmup_config(**dynamic):
    return config(**{"few_shot_lr": 0.02, "few_shot_lr_warmup_updates": 5,
                     "few_shot_episodes": 400, "new_agent_init": "all_mean", **dynamic})


def _newcomer_rates_per_update(cfg, updates: int) -> dict:
    """A newcomer's optimizer rates at each of its phase's first ``updates`` learner
    updates (2 per iteration here: u = 0, 2, 4, ...), checking that the old agent keeps
    its own rate throughout."""
    algo = cfg.build_algo()
    try:
        _train_until_updates(algo, 1)                  # learning has started
        algo.add_agents("green")
        start, seen = _updates(algo), {}
        while _updates(algo) - start <= updates:
            seen[_updates(algo) - start] = sorted(_agent_rates(algo, "green_1"))
            assert _agent_rates(algo, "green_0") == {1e-3}
            algo.train()
        return seen
    finally:
        algo.stop()


def test_few_shot_lr_warms_up_over_a_newcomers_first_updates(ray_session):
    """Update u of a newcomer's phase runs at few_shot_lr x (u + 1) / 5, then at
    few_shot_lr (times the default half-life's decay); the old agents keep theirs."""
    seen = _newcomer_rates_per_update(warmup_config(), 6)
    assert sorted(seen) == [0, 2, 4, 6]
    assert seen == {u: [pytest.approx(0.02 * min(1, (u + 1) / 5) * _decay(u))] for u in seen}


def test_few_shot_lr_halves_every_half_life_of_a_newcomers_updates(ray_session):
    """Update u of a newcomer's phase runs at few_shot_lr x 0.5 ** (u / 4) (no warm-up);
    the old agents keep theirs."""
    seen = _newcomer_rates_per_update(warmup_config(few_shot_lr_warmup_updates=0,
                                                    few_shot_lr_half_life_updates=4), 8)
    assert sorted(seen) == [0, 2, 4, 6, 8]
    assert seen == {u: [pytest.approx(0.02 * 0.5 ** (u / 4))] for u in seen}


def test_a_restore_mid_warmup_keeps_the_newcomers_place_in_it(ray_session, tmp_path):
    """A checkpoint two updates into the warm-up restores at 3/5 of the lr (1/5 if the
    count restarted), and the restored run's rates go on as the original's."""
    from rllib_roma import RoMA
    algo = warmup_config().build_algo()
    try:
        _train_until_updates(algo, 1)
        algo.add_agents("green")
        _train_until_updates(algo, 2)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
        restored = RoMA.from_checkpoint(path)
        try:
            assert sorted(_agent_rates(restored, "green_1")) == \
                sorted(_agent_rates(algo, "green_1")) == \
                [pytest.approx(0.02 * 3 / 5 * _decay(2))]
            algo.train()
            restored.train()
            assert sorted(_agent_rates(restored, "green_1")) == \
                sorted(_agent_rates(algo, "green_1")) == [pytest.approx(0.02 * _decay(4))]
        finally:
            restored.stop()
    finally:
        algo.stop()


def test_few_shot_batches_come_from_rows_with_the_newcomer(ray_session, monkeypatch):
    algo = config(few_shot_episodes=1000, new_agent_init="all_mean").build_algo()
    try:
        while len(algo.replay) < 150:
            algo.train()                                    # old rows, without green_1
        algo.add_agents("green", mid_episode=True)
        seen = []
        sample = algo.replay.sample

        def recording_sample(n, rows=None):
            batch = sample(n, rows)
            seen.append(batch["agent_slot"])
            return batch

        monkeypatch.setattr(algo.replay, "sample", recording_sample)
        slot = algo.roma_model_config["slot_index"]["green_1"]
        for _ in range(12):
            algo.train()
        assert algo.dynamic_agents.phase == "few_shot"
        assert seen, "no few-shot update ran"
        assert all((s == slot).any(axis=1).all() for s in seen)
    finally:
        algo.stop()


@pytest.mark.parametrize("bad, match", [
    ({"few_shot_lr": 0}, r"few_shot_lr=0 is not allowed"),
    ({"few_shot_lr": "fast"}, r"few_shot_lr='fast' is not allowed"),
    ({"few_shot_lr_full_up_to": 0}, r"few_shot_lr_full_up_to=0 is not allowed"),
    ({"few_shot_lr_warmup_updates": -1}, r"few_shot_lr_warmup_updates=-1 is not allowed"),
    ({"few_shot_lr_half_life_updates": 2.5},
     r"few_shot_lr_half_life_updates=2.5 is not allowed"),
    ({"init_search_episodes": -1}, r"init_search_episodes=-1 is not allowed"),
    ({"init_search_design": "fast"}, r"init_search_design='fast' is not allowed.*"
                                     r"\['parallel', 'sequential'\]"),
    ({"init_search_total_episodes": 1.5}, r"init_search_total_episodes=1.5 is not allowed"),
    ({"few_shot_actor_loss": "mine"}, r"few_shot_actor_loss='mine' is not allowed; "
                                      r"allowed: \['own', 'all'\]"),
    ({"new_agent_init": "mean"}, r"new_agent_init='mean' is not allowed; allowed: "
                                 r"\['search', 'all_mean', 'random', 'team_mean'\]"),
    ({"few_shot_check_episodes": -1}, r"few_shot_check_episodes=-1 is not allowed"),
    ({"few_shot_restore_lr_factor": 0}, r"few_shot_restore_lr_factor=0 is not allowed"),
    ({"few_shot_restore_lr_factor": 0.5, "few_shot_check_episodes": 0},
     r"few_shot_restore_lr_factor=0.5 is not allowed with few_shot_check_episodes=0"),
    ({"few_shot_restore_lr_factor": 0.5, "few_shot_lr": None},
     r"few_shot_restore_lr_factor=0.5 is not allowed with few_shot_lr=None"),
])
def test_bad_few_shot_settings(bad, match):
    with pytest.raises(ValueError, match=match):
        config(**bad).validate()


def test_bad_selector_lr():
    with pytest.raises(ValueError,
                       match=r"selector_lr=0 is not allowed; it must be > 0 \(or None: "):
        config().training(selector_lr=0).validate()


# ---------------------------------------------------------------------------- learning
def _assert_learned(run: dict, end: float) -> None:
    assert run["frozen_unchanged"]                        # every other weight, bitwise
    assert run["own_moved"]                               # its own parameters trained
    assert run["chosen"] == [{run["newcomer"]: "red_0"}], run   # its type, by return
    assert end > run["at_join"] + 0.3 and end > 0.6, run


def test_few_shot_raises_the_newcomer_score_with_shared_weights_bitwise_frozen(ray_session):
    """A red newcomer joins a competent 3g1r team (behaviour-cloned, `red_join`) with the
    default start, the mean of all four agents: it does not know its type, and that mean
    is mostly green. Its few-shot phase (the search in real training episodes, then ten
    iterations of updates of its own parameters, each checked: at three, every step had
    been turned down) raises its newcomer score, while every other weight stays bitwise
    frozen. float32 named, not "auto": the bfloat16 case is the join-hold
    test's below (under bf16 this test once read 0.01 / -0.87 / 0.82 against 0.96 /
    1.09 / 0.93, seeds 0 / 1 / 2: its team, cloned under bf16, was weaker, and lr 1 is
    chaotic in either dtype; docs/results.md, "Joins that hold")."""
    run = red_join("float32", 0, (10,))
    _assert_learned(run, run["after"][10])


@pytest.mark.parametrize("dtype,seed", [("bfloat16", 0), ("bfloat16", 1), ("bfloat16", 2)])
def test_few_shot_keeps_the_start_its_search_found(ray_session, dtype, seed):
    """The same join: with the defaults, its learning keeps what the search found for 20
    iterations (never 0.1 below it) and ends above where it joined, under forced
    bfloat16 (the same numerics on any CPU), on three seeds. Before the checks
    (``few_shot_check_episodes``) seed 0 read 0.96 after the search, then 0.91 / 0.49 at
    10 / 20 iterations. Its own parameters need not have moved: a check may turn down
    every step."""
    run = red_join(dtype, seed, (10, 20))
    assert run["frozen_unchanged"], run
    assert run["chosen"] == [{run["newcomer"]: "red_0"}], run
    assert run["after"][20] > run["at_join"] + 0.3 and run["after"][20] > 0.6, run
    assert min(run["after"].values()) >= run["decided"] - 0.1, run


@pytest.mark.parametrize("bound", ["old_agents_range", "none"])
def test_newcomer_embeddings_stay_in_the_old_agents_range(ray_session, bound):
    """With the bound, a newcomer's embeddings (online and target) are clamped into the old
    agents' per-dimension range after every few-shot update, however far they were pushed;
    without it they stay out. The old agents' parameters stay bitwise put either way."""
    algo = config(new_agent_init="random", newcomer_embedding_bound=bound).build_algo()
    try:
        train_until_learning(algo)
        lrn = local_learner(algo)
        algo.add_agents("green")                                  # green_1, few-shot phase
        module = lrn.module
        with torch.no_grad():                                     # as a runaway embedding
            for name in ("policy_embedding", "critic_embedding"):
                getattr(module["green_1"], name).fill_(100.0)
                module["green_1"].target[name].fill_(100.0)
        old = {a: own_parameters(module, a) for a in module.keys()
               if a not in (SHARED_MODULE_ID, "green_1")}
        updates = int(module[SHARED_MODULE_ID].critic_update_count)
        while int(module[SHARED_MODULE_ID].critic_update_count) < updates + 4:
            algo.train()
        assert algo.dynamic_agents.phase == "few_shot"
        for name in ("policy_embedding", "critic_embedding"):
            ref = torch.stack([getattr(module[a], name) for a in old]).detach()
            for value in (getattr(module["green_1"], name), module["green_1"].target[name]):
                inside = bool(((value >= ref.min(0).values) & (value <= ref.max(0).values))
                              .all())
                assert inside is (bound == "old_agents_range"), (name, value)
        for a, before in old.items():
            assert all(torch.equal(before[n], p) for n, p in own_parameters(module, a).items())
    finally:
        algo.stop()


def _train_updates(algo, n):
    module = local_learner(algo).module
    updates = int(module[SHARED_MODULE_ID].critic_update_count)
    while int(module[SHARED_MODULE_ID].critic_update_count) < updates + n:
        algo.train()


@pytest.mark.parametrize("radius", [0.05, None])
def test_a_newcomer_stays_within_its_trust_radius_of_its_start(ray_session, tmp_path,
                                                                radius):
    """With ``few_shot_trust_radius`` every own parameter of a learning newcomer (online
    and target) stays within the radius of where it started learning, at lr 1 (about 1
    per Adam step), also after a restore; without it the same steps go far past it."""
    from rllib_roma import RoMA
    # No checks: they would put back the very steps whose size this test measures.
    algo = config(few_shot_lr=1.0, few_shot_trust_radius=radius,
                  init_search_total_episodes=0, few_shot_check_episodes=0).build_algo()
    try:
        train_until_learning(algo)
        (new,) = algo.add_agents("green")
        _train_updates(algo, 1)                    # the search (none) is decided: learning
        module = local_learner(algo).module
        centre = {n: p.detach().clone() for n, p in module[new].named_parameters()}
        _train_updates(algo, 6)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
        restored = RoMA.from_checkpoint(path)
        try:
            _train_updates(restored, 6)
            assert restored.dynamic_agents.phase == "few_shot"
            after = dict(local_learner(restored).module[new].named_parameters())
        finally:
            restored.stop()
    finally:
        algo.stop()
    moved = {n: float((after[n].detach() - c).abs().max()) for n, c in centre.items()}
    assert any("embedding" in n for n in moved) and any("target." in n for n in moved)
    if radius is None:
        assert max(moved.values()) > 0.5, moved
    else:
        assert max(moved.values()) <= radius + 1e-6, moved
        assert max(moved.values()) > radius / 2, moved           # it did learn, bounded


def test_a_checked_newcomer_goes_back_to_its_best_when_it_falls_below_it(ray_session,
                                                                         tmp_path):
    """With ``few_shot_check_episodes`` a learning newcomer's first check (before its first
    update) keeps its start, and its checks replay fixed seeds greedily (unchanged weights:
    the same return). A check below its best sends it back: its own parameters bitwise as
    kept, online and target, its phase lr times ``few_shot_restore_lr_factor``, the other
    agents untouched; never a restore without a fall. Its best, kept parameters and lr cut
    survive a checkpoint."""
    from rllib_roma import RoMA
    algo = config(few_shot_lr=1.0, init_search_total_episodes=0, few_shot_episodes=400,
                  few_shot_check_episodes=2, few_shot_restore_lr_factor=0.5,
                  few_shot_lr_half_life_updates=0).build_algo()      # its lr: the cut only
    try:
        train_until_learning(algo)
        (new,) = algo.add_agents("green")
        lrn = local_learner(algo)
        module = lrn.module
        while new not in algo.dynamic_agents.check.best:
            algo.train()
        kept = {n: t.clone() for n, t in lrn._kept[new].items()}
        assert any(n.startswith("target.") for n in kept) and \
            any("embedding" in n for n in kept)
        replay = dict(algo.dynamic_agents.check.best)
        algo._check_newcomers()                     # the same weights, the same seeds
        assert algo.dynamic_agents.check.best == replay
        others = {a: own_parameters(module, a) for a in module.keys() if a != new}
        rate = lrn.get_optimizers_for_module(new)[0][1].param_groups[0]["lr"]
        backoff = lrn._backoff.get(new, 1.0)
        before = len([e for e in algo.dynamic_agents.events if e["event"] == "restore_best"])
        algo.dynamic_agents.check.best[new] = 1e9   # as if its start had scored far higher
        algo.train()
        restores = [e for e in algo.dynamic_agents.events if e["event"] == "restore_best"]
        assert len(restores) == before + 1 and restores[-1]["agents"] == [new], restores
        assert all(e["returns"][new] < e["best"][new] for e in restores), restores
        after = dict(module[new].named_parameters())
        assert all(torch.equal(after[n], t) for n, t in kept.items())
        acting = algo.env_runner_group.local_env_runner.module[new]   # the runner too
        assert torch.equal(acting.policy_embedding, after["policy_embedding"])
        assert lrn.get_optimizers_for_module(new)[0][1].param_groups[0]["lr"] == rate / 2
        assert lrn._backoff[new] == backoff / 2
        for a, before in others.items():
            assert all(torch.equal(before[n], p) for n, p in own_parameters(module, a).items())
        path = algo.save_to_path(str(tmp_path / "ckpt"))
        restored = RoMA.from_checkpoint(path)
        try:
            again = local_learner(restored)
            assert restored.dynamic_agents.check.best == algo.dynamic_agents.check.best
            assert again._backoff == lrn._backoff
            assert all(torch.equal(again._kept[new][n], t) for n, t in lrn._kept[new].items())
            assert again.get_optimizers_for_module(new)[0][1].param_groups[0]["lr"] == rate / 2
        finally:
            restored.stop()
    finally:
        algo.stop()


@pytest.mark.parametrize("hide", [True, False])
def test_a_hidden_newcomer_embedding_leaves_the_others_inputs_as_at_its_start(ray_session,
                                                                             hide):
    """With ``hide_newcomer_embedding`` the old agents' policies see a learning newcomer's
    policy embedding as it was when it started learning, however far it moves (their
    logits bitwise as at the join), while its own policy sees it move; the env runner
    gets the same view; once the phase ends, everyone sees the trained one. Without it,
    the old agents' logits follow the newcomer's embedding at once."""
    from roma_helpers import joint_batch

    algo = config(new_agent_init="random", hide_newcomer_embedding=hide,
                  few_shot_episodes=4).build_algo()
    try:
        train_until_learning(algo)
        module = local_learner(algo).module
        algo.add_agents("green")                                  # green_1, few-shot phase
        probe = RoMAConfig().environment("finding_home", env_config={
            **FH, "num_green": 2}).make_probe_env()
        b = joint_batch(probe, steps=4)
        rows = b["slot"].flatten()                                # green_0, green_1, red_0
        newcomer = rows == module.slot_of("green_1")

        def logits():
            with torch.no_grad():
                return module.policy_logits(b["tokens"].flatten(0, 1),
                                            b["mask"].flatten(0, 1), rows)

        at_join = logits()
        with torch.no_grad():                                     # as a runaway embedding
            module["green_1"].policy_embedding.add_(5.0)
        moved = logits()
        assert not torch.equal(moved[newcomer], at_join[newcomer])
        assert torch.equal(moved[~newcomer], at_join[~newcomer]) is hide
        runner = algo.env_runner.module["green_1"]                # the join's weights
        assert bool(runner.policy_embedding_hidden) is hide
        while algo.dynamic_agents.phase == "few_shot":
            algo.train()
        for m in (module["green_1"], algo.env_runner.module["green_1"]):   # revealed at once
            assert not bool(m.policy_embedding_hidden)
        assert not torch.equal(logits()[~newcomer], at_join[~newcomer])
    finally:
        algo.stop()


@pytest.mark.parametrize("reveal", [True, False])
def test_an_unrevealed_newcomer_embedding_stays_hidden_when_everything_trains(ray_session,
                                                                              reveal):
    """``reveal_newcomer_embedding=False``: after few_shot_fine_tune's phase the others
    (whose weights now train) still see the newcomer's start, so moving its embedding
    moves only its own logits, on the learner and on the runner; with the default they
    see it at once."""
    from roma_helpers import joint_batch

    algo = config(new_agent_init="random", hide_newcomer_embedding=True,
                  reveal_newcomer_embedding=reveal, adaptation_mode="few_shot_fine_tune",
                  few_shot_episodes=4).build_algo()
    try:
        train_until_learning(algo)
        module = local_learner(algo).module
        algo.add_agents("green")
        start = module["green_1"].policy_embedding.detach().clone()
        while algo.dynamic_agents.phase == "few_shot":
            algo.train()
        algo.train()                                              # everything trains
        assert algo.dynamic_agents.phase != "few_shot"
        probe = RoMAConfig().environment("finding_home", env_config={
            **FH, "num_green": 2}).make_probe_env()
        b = joint_batch(probe, steps=4)
        rows = b["slot"].flatten()
        newcomer = rows == module.slot_of("green_1")

        def logits():
            with torch.no_grad():
                return module.policy_logits(b["tokens"].flatten(0, 1),
                                            b["mask"].flatten(0, 1), rows)

        before = logits()
        with torch.no_grad():
            module["green_1"].policy_embedding.add_(5.0)
        after = logits()
        assert not torch.equal(after[newcomer], before[newcomer])
        assert torch.equal(after[~newcomer], before[~newcomer]) is not reveal
        for m in (module["green_1"], algo.env_runner.module["green_1"]):
            assert bool(m.policy_embedding_hidden) is not reveal
        if not reveal:
            assert torch.equal(module["green_1"].policy_embedding_shown, start)
    finally:
        algo.stop()


def test_a_hidden_newcomer_embedding_stays_hidden_across_a_restore(ray_session, tmp_path):
    """A checkpoint inside the phase keeps what the others see (the start, not the
    trained embedding), on the learner and on the runner, and the restored run goes on
    showing it."""
    algo = config(new_agent_init="random", hide_newcomer_embedding=True,
                  few_shot_episodes=10_000).build_algo()
    try:
        train_until_learning(algo)
        algo.add_agents("green")
        module = local_learner(algo).module
        start = module["green_1"].policy_embedding.detach().clone()
        with torch.no_grad():
            module["green_1"].policy_embedding.add_(5.0)
        algo.train()
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    from rllib_roma import RoMA

    restored = RoMA.from_checkpoint(path)
    try:
        for m in (local_learner(restored).module["green_1"],
                  restored.env_runner.module["green_1"]):
            assert bool(m.policy_embedding_hidden)
            assert torch.equal(m.policy_embedding_shown, start)
        restored.train()
        m = local_learner(restored).module["green_1"]
        assert bool(m.policy_embedding_hidden) and torch.equal(m.policy_embedding_shown, start)
        assert not torch.equal(m.policy_embedding.detach(), start)
    finally:
        restored.stop()


@pytest.mark.parametrize("mode", ["few_shot", "few_shot_fine_tune"])
def test_each_mode_hides_by_its_own_pick_by_default(ray_session, mode):
    """None (the default) is each mode's pick by issue 30's sweeps: few_shot hides a
    learning newcomer's embedding from the others, few_shot_fine_tune does not; a value
    given is honoured in either mode."""
    for given in (True, False):
        assert RoMAConfig().dynamic_agents(adaptation_mode=mode, hide_newcomer_embedding=given
                                           ).hides_newcomer_embedding is given
    assert RoMAConfig().hide_newcomer_embedding is None
    algo = config(new_agent_init="random", adaptation_mode=mode).build_algo()
    try:
        train_until_learning(algo)
        algo.add_agents("green")
        algo.train()
        assert algo.dynamic_agents.phase == "few_shot"
        hidden = local_learner(algo).module["green_1"].policy_embedding_hidden
        assert bool(hidden) is (mode == "few_shot")
    finally:
        algo.stop()


def test_hiding_is_a_no_op_without_embeddings(ray_session):
    """A model without ID embeddings (the baselines, the no-embedding ablation) has nothing
    to hide and trains through a join as before."""
    algo = config(new_agent_init="random", hide_newcomer_embedding=True).training(
        use_id_embedding=False).build_algo()
    try:
        train_until_learning(algo)
        algo.add_agents("green")
        algo.train()
        assert not hasattr(local_learner(algo).module["green_1"], "policy_embedding_hidden")
    finally:
        algo.stop()


def test_the_embedding_bound_needs_id_embeddings():
    with pytest.raises(ValueError, match="newcomer_embedding_bound='old_agents_range' is not "
                                         "allowed with use_id_embedding=False"):
        config(newcomer_embedding_bound="old_agents_range").training(
            use_id_embedding=False).validate()


def test_behaviour_signatures_restore_the_observer_bitwise(ray_session):
    """The behaviour vectors that cluster the old agents (label-free options of the
    parallel search): one per agent, of the observer's action probabilities, and the
    observer wears its own parameters again, bitwise, afterwards."""
    algo = config({**FH, "num_green": 2, "num_red": 2}).build_algo()
    try:
        m = local_learner(algo).module
        ids = ["green_0", "green_1", "red_0", "red_1"]
        before = {mid: own_parameters(m, mid) for mid in ids}
        vectors = algo._identity_vectors(ids)
        assert sorted(vectors) == ids
        probs = vectors["green_0"].reshape(-1, m.cfg["num_actions"])
        assert np.allclose(probs.sum(axis=1), 1.0)
        assert any(not np.array_equal(vectors["green_0"], vectors[x]) for x in ids[1:])
        for mid in ids:
            assert all(torch.equal(p, before[mid][n])
                       for n, p in own_parameters(m, mid).items()), mid
    finally:
        algo.stop()


def test_the_parallel_search_plays_greedily_and_exploration_comes_back(ray_session):
    """By default its episodes act greedily (init_search_explore=False); after the
    decision the runners explore again. init_search_explore=True explores throughout."""
    algo = config(init_search_total_episodes=12).build_algo()
    try:
        runner = algo.env_runner_group.local_env_runner
        algo.add_agents("green")
        algo.train()                                   # the first options, then a block
        assert algo.dynamic_agents.search is not None
        assert runner.module.search_acts_greedily is True
        while algo.dynamic_agents.search is not None:
            algo.train()
        assert runner.module.search_acts_greedily is False
    finally:
        algo.stop()
    explore = config(init_search_total_episodes=12, init_search_explore=True).build_algo()
    try:
        explore.add_agents("green")
        explore.train()
        module = explore.env_runner_group.local_env_runner.module
        assert not getattr(module, "search_acts_greedily", False)
    finally:
        explore.stop()


def test_the_parallel_search_replays_common_seeds_and_releases_them(ray_session):
    """Common random numbers: during the search every env copy resets from one fixed
    seed (each block the same placements); at the decision the envs' own streams are
    back where they were."""
    algo = config(init_search_total_episodes=12).build_algo()
    try:
        runner = algo.env_runner_group.local_env_runner
        envs = [sub.unwrapped.par_env for sub in runner.env.envs]
        algo.add_agents("green")
        algo.train()
        seeds = [env._fixed_reset_seed for env in envs]
        assert all(s is not None for s in seeds) and len(set(seeds)) == len(envs)
        while algo.dynamic_agents.search is not None:
            algo.train()
        assert all(env._fixed_reset_seed is None for env in envs)
        assert all(getattr(env, "_main_rng", None) is None for env in envs)
    finally:
        algo.stop()


def test_fix_reset_seed_repeats_placements_and_restores_the_stream():
    env = FindingHomeEnv(num_green=1, num_red=1, capacity=3)
    env.reset(seed=1)
    stream = env.np_random.bit_generator.state
    env.fix_reset_seed(5)
    env.reset()
    first = env.state().copy()
    env.reset()
    assert np.array_equal(env.state(), first)                 # same placements again
    env.fix_reset_seed(None)
    assert env.np_random.bit_generator.state == stream        # own stream, untouched


def test_fix_reset_seed_survives_a_resume_and_wins_over_a_given_seed():
    """A checkpoint during common seeds: the restored env resets from the fixed seed (also
    when RLlib's first reset passes a seed) and gets the env's own stream back after."""
    env = FindingHomeEnv(num_green=1, num_red=1, capacity=3)
    env.reset(seed=1)
    env.fix_reset_seed(5)
    env.reset()
    placed = env.state().copy()
    saved = env.resume_state()
    stream = env._main_rng.bit_generator.state
    fresh = FindingHomeEnv(num_green=1, num_red=1, capacity=3)
    fresh.resume_from(saved)
    fresh.reset(seed=123)
    assert np.array_equal(fresh.state(), placed)
    fresh.fix_reset_seed(None)
    assert fresh.np_random.bit_generator.state == stream
