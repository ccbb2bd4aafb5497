"""Agents join and leave a running RoMA training (issue 4): modules, few-shot freeze,
leaves, dropout, checkpoints, bad input, remote env runners and a remote learner. Tests
parametrized with ``algo`` run for RoMA and both baselines (their transfer on a join:
tests/test_baselines.py)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from ray.rllib.callbacks.callbacks import RLlibCallback
from roma_helpers import (
    ALGORITHMS,
    TINY,
    algorithm_class,
    changed,
    config_class,
    local_learner,
    snapshot,
    train_until_learning,
    tune_two_iterations,
)

from rllib_roma import RoMA, RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import SHARED_MODULE_ID

FH = {"num_green": 1, "num_red": 1, "capacity": 3}


def config(env_config=None, num_env_runners=0, algo="RoMA", **dynamic):
    # RoMA: "all_mean", the newcomer trains from its join on (the default "search" keeps it
    # frozen while it tries options: tests/test_few_shot.py); the baselines' own default.
    # No checks: they add episodes to every iteration of a phase and may put a step back,
    # and these tests count a phase's episodes and steps (the checks' own tests, frozen
    # weights bitwise across a restore included: tests/test_few_shot.py).
    init = {"new_agent_init": "all_mean", "few_shot_check_episodes": 0} \
        if algo == "RoMA" else {}
    return (config_class(algo)().environment("finding_home", env_config=env_config or dict(FH))
            .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2,
                      **TINY)
            .dynamic_agents(**{"few_shot_episodes": 8, **init, **dynamic})
            .debugging(seed=0))


def learning_in_phase(algo, old, new):
    """Modules with parameters that train in a few-shot phase after ``new`` joined
    ``old``: RoMA the newcomers' own; a baseline also every agent's new encoders."""
    return sorted(new) if algo == "RoMA" else sorted(old + new)


def learner(algo):
    return local_learner(algo)


def test_few_shot_freezes_all_but_the_new_agent_bitwise_then_everything_trains(ray_session):
    algo = config().build_algo()
    try:
        train_until_learning(algo)
        assert algo.add_agents("green") == ["green_1"]
        assert algo.dynamic_agents.phase == "few_shot"
        lrn = learner(algo)
        assert sorted(lrn.frozen_module_ids()) == [SHARED_MODULE_ID, "green_0", "red_0"]
        p0, o0 = snapshot(lrn)
        result = algo.train()                         # 4 episodes < budget of 8
        assert result["dynamic_agents"]["phase"] == "few_shot"
        assert result["dynamic_agents"]["few_shot_episodes_left"] == 4
        p1, o1 = snapshot(lrn)
        # Exactly the new agent's own parameters (online and target) moved ...
        assert changed(p0, p1) == ["green_1"]
        moved = {n for (mid, n) in p0 if mid == "green_1"
                 and (mid, n) in p1 and not torch.equal(p0[(mid, n)], p1[(mid, n)])}
        assert {"policy_embedding", "policy_selector", "critic_embedding",
                "critic_selector"} <= moved
        # ... and only its optimizers have any state (the old ones were not stepped).
        assert {k for k in o1 if k not in o0 or not torch.equal(
            torch.as_tensor(o0[k]), torch.as_tensor(o1[k]))} == \
            {k for k in o1 if k[0].startswith("green_1_")}
        assert all(torch.isfinite(t).all() for t in p1.values())

        algo.train()                                  # 8 episodes: budget spent
        result = algo.train()
        assert result["dynamic_agents"]["phase"] == "fine_tune"
        assert lrn.frozen_module_ids() == []
        p2, _ = snapshot(lrn)
        algo.train()
        p3, _ = snapshot(lrn)
        assert set(changed(p2, p3)) == {SHARED_MODULE_ID, "green_0", "green_1", "red_0"}
    finally:
        algo.stop()


def test_few_shot_mode_keeps_old_weights_frozen_and_overlapping_joins_extend_the_phase(
        ray_session):
    algo = config(adaptation_mode="few_shot").build_algo()
    try:
        train_until_learning(algo, iters=0)
        algo.add_agents("green")
        algo.train()                                  # 4 of 8 episodes
        algo.add_agents("red")                        # second join inside the phase
        dyn = algo.dynamic_agents
        assert dyn.learning == ["green_1", "red_1"]
        assert dyn.remaining_few_shot_episodes() == 8     # restarted from the 2nd join
        for _ in range(3):
            algo.train()
        assert dyn.phase == "few_shot" and dyn.remaining_few_shot_episodes() is None
        p0, _ = snapshot(learner(algo))
        algo.train()
        p1, _ = snapshot(learner(algo))
        assert changed(p0, p1) == ["green_1", "red_1"]    # mode few_shot: old stay frozen
    finally:
        algo.stop()


def test_new_agent_init_team_mean_copies_the_teams_mean(ray_session):
    algo = config(env_config={"num_green": 2, "num_red": 1, "capacity": 3},
                  new_agent_init="team_mean").build_algo()
    try:
        m = learner(algo).module
        algo.add_agents("green")
        expected = (m["green_0"].policy_embedding + m["green_1"].policy_embedding) / 2
        assert torch.allclose(m["green_2"].policy_embedding, expected)
        assert torch.allclose(m["green_2"].target["critic_selector"],
                              (m["green_0"].target["critic_selector"]
                               + m["green_1"].target["critic_selector"]) / 2)
    finally:
        algo.stop()


class RecordAgentsWithoutModule(RLlibCallback):
    """Counts, on the env runners, agents that step without a module there."""

    def on_episode_step(self, *, episode, rl_module, metrics_logger=None, **kwargs):
        missing = [a for a in episode.get_agents_that_stepped() if a not in rl_module]
        metrics_logger.log_value("agents_without_module", len(missing), reduce="sum")


def _runner_states(algo):
    return algo.env_runner_group.foreach_env_runner(
        lambda r: {m: {k: v.detach().clone() for k, v in r.module[m].state_dict().items()}
                   for m in r.module.keys()}, local_env_runner=False)


# Every algorithm, and both join modes for RoMA and for one baseline each (the runners'
# join path, `roster_sync`, is shared: the suite's time goes where the paths differ).
@pytest.mark.parametrize("algo,mid_episode", [("RoMA", False), ("RoMA", True),
                                              ("MATD3Attention", True), ("MAAC", False)])
def test_new_module_with_learner_weights_on_every_remote_runner_before_first_step(
        ray_session, mid_episode, algo):
    algo = config(num_env_runners=2, algo=algo).callbacks(RecordAgentsWithoutModule) \
        .build_algo()
    try:
        algo.train()
        ids = algo.add_agents("red", mid_episode=mid_episode)
        on_runners = _runner_states(algo)
        assert len(on_runners) == 2
        # Every module on every runner holds the learner's weights, the new one included.
        # RoMA's mean start and the baselines' new encoders (every agent's) differ from
        # what the runners held or built, so equality shows the weights were pushed
        # (add_module's own sync is a no-op).
        lrn_module = learner(algo).module
        for state in on_runners:
            assert ids[0] in state
            for mid, weights in state.items():
                if mid == "__newcomer__":          # RoMA runners' placeholder: owns nothing
                    assert not weights and algo.config.takes_env_started_joins
                    continue
                learner_state = lrn_module[mid].state_dict()
                for k, v in weights.items():
                    assert torch.equal(v, learner_state[k]), (mid, k)
        assert algo.config.env_config["members"] == ["green_0", "red_0", "red_1"]
        seen = set()
        for _ in range(3):
            result = algo.train()
            seen |= set(result["env_runners"].get("agent_episode_returns_mean", {}))
            assert result["env_runners"].get("agents_without_module", 0) == 0
        assert {"green_0", "red_0", "red_1"} <= seen       # old agents keep acting too
    finally:
        algo.stop()


def _env_rosters(algo):
    """Each remote runner's view of the roster: its env_config and every live env's."""
    return algo.env_runner_group.foreach_env_runner(
        lambda r: (r.config.env_config["members"],
                   [e.unwrapped.par_env.members for e in r.env.envs]),
        local_env_runner=False)


class CallCounter:
    """Counts the driver's calls of the learner group's and runner group's methods."""

    METHODS = {"learner_group": ("foreach_learner", "get_state", "set_state", "add_module"),
               "env_runner_group": ("foreach_env_runner", "foreach_env_runner_async",
                                    "sync_weights", "sync_env_runner_states")}

    def __init__(self, algo, monkeypatch):
        self.calls = []
        for group, names in self.METHODS.items():
            obj = getattr(algo, group)
            for name in names:
                monkeypatch.setattr(obj, name, self._wrap(f"{group}.{name}",
                                                          getattr(obj, name)))

    def _wrap(self, label, fn):
        def counted(*args, **kwargs):
            self.calls.append((label, kwargs.get("remote_worker_ids")))
            return fn(*args, **kwargs)
        return counted


def test_a_join_is_one_learner_call_then_one_call_per_runner(ray_session, monkeypatch):
    """Issue 13: module, start, freeze in one learner call; module, weights and roster in
    one call to every runner; every env copy and env_config then hold the driver's roster."""
    algo = config(num_env_runners=2).build_algo()
    try:
        algo.train()
        counter = CallCounter(algo, monkeypatch)
        algo.add_agents("red", mid_episode=True)
        assert counter.calls == [("learner_group.foreach_learner", None),
                                 ("env_runner_group.foreach_env_runner", None)]
        counter.calls.clear()
        algo.remove_agents(["green_0"], mid_episode=False)      # a leave: runners only
        assert counter.calls == [("env_runner_group.foreach_env_runner", None)]
        monkeypatch.undo()
        members = algo.dynamic_agents.members
        assert members == ["red_0", "red_1"]
        assert algo.config.env_config["members"] == members
        assert _env_rosters(algo) == [(members, [members, members])] * 2
        algo.train()                                          # and training goes on
    finally:
        algo.stop()


@pytest.mark.parametrize("algo", ALGORITHMS)
@pytest.mark.parametrize("mid_episode", [False, True])
def test_leave_masks_the_slot_keeps_the_module_and_a_return_needs_no_few_shot(
        ray_session, mid_episode, algo):
    # 30 env steps per env and iteration: iterations end in the middle of episodes.
    algo = config(env_config={"num_green": 2, "num_red": 1, "capacity": 3}, algo=algo).training(
        env_steps_per_cycle=60).build_algo()
    try:
        train_until_learning(algo, iters=1)
        assert any(e.unwrapped.par_env.steps % 25 for e in algo.env_runner.env.envs)
        algo.remove_agents(["green_1"], mid_episode=mid_episode)
        rows_before = algo.replay.num_added
        for _ in range(3):
            result = algo.train()
            assert np.isfinite(result["learners"][SHARED_MODULE_ID]["critic_loss"])
        assert algo.dynamic_agents.members == ["green_0", "red_0"]
        assert algo.config.env_config["members"] == ["green_0", "red_0"]
        assert "green_1" in learner(algo).module.keys()          # kept
        slot = learner(algo).module.slot_of("green_1")
        new_rows = algo.replay._data["agent_slot"][rows_before:algo.replay.num_added]
        in_new = (new_rows == slot).any(axis=1)
        # The episodes running at the leave hold it (up to the leave, or to their end),
        # the later ones do not.
        assert in_new.any() and not in_new[-25:].any()
        terminal = algo.replay._data["terminated"][rows_before:algo.replay.num_added]
        assert terminal[new_rows == slot].any() == mid_episode
        phase = algo.dynamic_agents.phase
        assert algo.add_agents("green") == ["green_1"]          # comes back, same module
        assert algo.dynamic_agents.phase == phase
        assert algo.dynamic_agents.events[-1]["returning"] == ["green_1"]
    finally:
        algo.stop()


def test_module_removed_after_absence_and_old_replay_rows_stay_usable(ray_session):
    algo = config(env_config={"num_green": 2, "num_red": 1, "capacity": 3},
                  remove_module_after_episodes=8).build_algo()
    try:
        train_until_learning(algo, iters=1)
        slot = learner(algo).module.slot_of("green_1")
        algo.remove_agents(["green_1"])
        for _ in range(4):
            result = algo.train()
        assert "green_1" not in learner(algo).module.keys()
        assert all("green_1" not in ks for ks in algo.env_runner_group.foreach_env_runner(
            lambda r: list(r.module.keys())))
        assert (algo.replay._data["agent_slot"] == slot).any()   # rows with it remain
        for _ in range(2):
            result = algo.train()
            assert np.isfinite(result["learners"][SHARED_MODULE_ID]["critic_loss"])
        assert algo.dynamic_agents.events[-1]["event"] == "remove_module"
    finally:
        algo.stop()


def test_schedule_in_env_config_is_applied_by_the_algorithm(ray_session):
    schedule = [{"at_episode": 0, "join": {"red": 1}},
                {"at_episode": 8, "join": {"green": 1}},
                {"at_episode": 16, "at_step": 5, "leave": ["red_0"]}]
    algo = config(env_config={**FH, "schedule": schedule}).build_algo()
    try:
        assert "schedule" not in algo.config.env_config          # taken over by RoMA
        assert algo.config.agent_schedule == schedule
        algo.train()                              # 4 episodes per iteration
        assert algo.dynamic_agents.members == ["green_0", "red_0", "red_1"]
        algo.train()
        assert algo.dynamic_agents.members == ["green_0", "green_1", "red_0", "red_1"]
        assert algo.dynamic_agents.phase == "few_shot"
        assert "green_1" in learner(algo).module.keys()
        for _ in range(2):
            algo.train()
        assert algo.dynamic_agents.members == ["green_0", "green_1", "red_1"]
        assert [e["source"] for e in algo.dynamic_agents.events
                if e["event"] in ("join", "leave")] == ["schedule"] * 3
    finally:
        algo.stop()


def test_dropout_soak_200_episodes(ray_session):
    algo = config(env_config={"num_green": 2, "num_red": 2, "capacity": 3,
                              "dropout_prob": 0.3}).build_algo()
    try:
        losses = []
        while algo.dynamic_agents.episodes < 200:
            result = algo.train()
            loss = result["learners"].get(SHARED_MODULE_ID, {}).get("critic_loss")
            if loss is not None:
                losses.append(float(loss))
        assert len(losses) > 10 and np.all(np.isfinite(losses))
        assert algo.dynamic_agents.events == [] and algo.dynamic_agents.phase == "train"
        d = algo.replay._data
        n = len(algo.replay)
        present = d["agent_slot"][:n] >= 0
        assert np.isfinite(d["rewards"][:n][present]).all()
        assert np.isfinite(d["obs_tokens"][:n]).all()
        # Dropouts are terminal transitions (no bootstrap), and there were many.
        assert d["terminated"][:n][present].sum() > 20
        params, _ = snapshot(learner(algo))
        assert all(torch.isfinite(t).all() for t in params.values())
    finally:
        algo.stop()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_checkpoint_in_the_middle_of_a_few_shot_phase_restores_the_phase(
        ray_session, tmp_path, algo):
    name, algo = algo, config(algo=algo).build_algo()
    try:
        train_until_learning(algo, iters=0)
        algo.add_agents("green")
        algo.train()
        state = algo.dynamic_agents.metrics()
        assert state["phase"] == "few_shot" and state["few_shot_episodes_left"] == 4
        path = algo.save_to_path(str(tmp_path / "ckpt"))
        weights = snapshot(learner(algo))[0]
    finally:
        algo.stop()
    restored = algorithm_class(name).from_checkpoint(path)
    try:
        assert restored.dynamic_agents.metrics() == state
        lrn = learner(restored)
        learning = learning_in_phase(name, ["green_0", "red_0"], ["green_1"])
        assert sorted(lrn.frozen_module_ids()) == sorted(
            {SHARED_MODULE_ID, "green_0", "green_1", "red_0"} - set(learning))
        assert restored.config.env_config["members"] == ["green_0", "green_1", "red_0"]
        p0, _ = snapshot(lrn)
        assert changed(weights, p0) == []
        while len(restored.replay) < restored.config.num_steps_sampled_before_learning_starts:
            restored.train()           # the replay is not in checkpoints: refill first
        p1, _ = snapshot(lrn)
        assert changed(p0, p1) in ([], learning)
        assert restored.dynamic_agents.phase in ("few_shot", "fine_tune")
    finally:
        restored.stop()


def test_checkpoint_of_a_fixed_team_restores_into_a_run_that_adds_agents(
        ray_session, tmp_path):
    algo = config(env_config={"num_green": 2, "num_red": 2, "capacity": 3}).build_algo()
    try:
        train_until_learning(algo, iters=1)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = RoMA.from_checkpoint(path)
    try:
        assert restored.add_agents("green") == ["green_2"]
        assert restored.add_agents("red") == ["red_2"]
        while len(restored.replay) < restored.config.num_steps_sampled_before_learning_starts:
            restored.train()
        result = restored.train()
        assert result["dynamic_agents"]["roster"] == "3 green + 3 red"
        assert np.isfinite(result["learners"][SHARED_MODULE_ID]["critic_loss"])
    finally:
        restored.stop()


def test_bad_roster_changes_raise_one_clear_error_and_the_run_continues(ray_session):
    algo = config().build_algo()
    try:
        algo.train()
        before = (algo.dynamic_agents.members, sorted(algo.config.policies))
        with pytest.raises(ValueError, match=r"unknown team 'blue'; allowed teams"):
            algo.add_agents("blue")
        with pytest.raises(ValueError, match=r"cannot remove 'green_2': it is not in the "
                                             r"roster"):
            algo.remove_agents(["green_2"])
        with pytest.raises(ValueError, match=r"unknown agent id 'green_9'"):
            algo.remove_agents(["green_9"])
        with pytest.raises(ValueError, match=r"cannot add 3 agent\(s\) to team .red.: "
                                             r"it has 1 of 3 "
                                             r"slots filled, so at most 2 more fit"):
            algo.add_agents("red", 3)                             # past capacity
        with pytest.raises(ValueError, match=r"count=0 is not allowed"):
            algo.add_agents("red", 0)
        assert (algo.dynamic_agents.members, sorted(algo.config.policies)) == before
        assert np.isfinite(algo.train()["dynamic_agents"]["episodes"])
    finally:
        algo.stop()


@pytest.mark.parametrize("bad, match", [
    ({"adaptation_mode": "fine_tune"}, r"adaptation_mode='fine_tune' is not allowed"),
    ({"new_agent_init": "zeros"}, r"new_agent_init='zeros' is not allowed"),
    ({"few_shot_episodes": -1}, r"few_shot_episodes=-1 is not allowed"),
    ({"remove_module_after_episodes": 1.5}, r"remove_module_after_episodes=1.5"),
])
def test_bad_dynamic_agents_settings(bad, match):
    with pytest.raises(ValueError, match=match):
        config(**bad).validate()


def test_unknown_dynamic_agents_key():
    with pytest.raises(ValueError, match=r"unknown dynamic_agents setting\(s\) \['budget'\]"):
        RoMAConfig().dynamic_agents(budget=3)


def test_tune_trial_applies_the_schedule(ray_session, tmp_path):
    cfg = config(env_config={**FH, "schedule": [{"at_episode": 4, "join": {"red": 1}}]})
    results = tune_two_iterations(RoMA, cfg, tmp_path)
    assert not results.errors
    dyn = results[0].metrics["dynamic_agents"]
    assert dyn["team_size"] == {"green": 1, "red": 2} and dyn["phase"] == "few_shot"


@pytest.mark.parametrize("ablation", [{"use_id_embedding": False}, {"ensemble_heads": False}])
def test_joins_work_in_the_ablations(ray_session, ablation):
    algo = config().training(**ablation).build_algo()
    try:
        train_until_learning(algo, iters=0)
        algo.add_agents("green")
        p0, _ = snapshot(learner(algo))
        result = algo.train()
        assert np.isfinite(result["learners"][SHARED_MODULE_ID]["critic_loss"])
        assert changed(p0, snapshot(learner(algo))[0]) == ["green_1"]
    finally:
        algo.stop()


def test_a_runner_built_from_the_config_after_changes_agrees(ray_session):
    """What a recreated (or restored) env runner sees: env_config and policies."""
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    algo = config().build_algo()
    try:
        algo.add_agents("green")
        algo.remove_agents(["red_0"], mid_episode=False)
        runner = MultiAgentEnvRunner(config=algo.config)
        try:
            env = runner.env.envs[0].unwrapped.par_env
            assert env.members == ["green_0", "green_1"]
            assert {"green_0", "green_1", "red_0"} <= set(runner.module.keys())
            episodes = runner.sample(num_episodes=1)
            assert sorted(episodes[0].agent_ids) == ["green_0", "green_1"]
        finally:
            runner.stop()
    finally:
        algo.stop()


def test_restore_does_not_apply_a_schedule_entry_twice(ray_session, tmp_path):
    cfg = config(env_config={**FH, "schedule": [{"at_episode": 0, "join": {"red": 1}}]})
    algo = cfg.build_algo()
    try:
        algo.train()
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = RoMA.from_checkpoint(path)
    try:
        restored.train()
        assert restored.dynamic_agents.members == ["green_0", "red_0", "red_1"]
        joins = [e for e in restored.dynamic_agents.events if e["event"] == "join"]
        assert [e["agents"] for e in joins] == [["red_1"]]
    finally:
        restored.stop()


@pytest.mark.parametrize("algo", ["RoMA", "MATD3Attention"])
def test_an_agent_added_on_a_runner_acts_through_the_placeholder_or_is_refused(ray_session,
                                                                              algo):
    """RoMA: an agent the env started (here a direct `add_agent` on a runner's env) acts
    through the placeholder (issue 15). A baseline has none: one clear error, not RLlib's
    bare AssertionError (`MultiAgentEpisode.add_env_step`, ray 2.60)."""
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    cfg = config(algo=algo).with_agent_policies()     # what the algorithm builds from
    cfg.validate()
    runner = MultiAgentEnvRunner(config=cfg)
    try:
        runner.env.envs[0].unwrapped.add_agent("green")
        if algo == "RoMA":
            episodes = runner.sample(num_episodes=2)
            modules = {ep.agent_episodes["green_1"].module_id for ep in episodes
                       if "green_1" in ep.agent_episodes}
            assert modules == {"__newcomer__"}
        else:
            with pytest.raises(ValueError, match=r"agent\(s\) \['green_1'\] act on this env "
                                                 r"runner but have no module here: the env "
                                                 r"started them on its own"):
                runner.sample(num_episodes=2)
    finally:
        runner.stop()


def test_join_example_runs_every_stage_and_prints_phase_and_roster(ray_session, capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    from join_stages import JoinStages, run_join

    algo = run_join(JoinStages(initial_episodes=8, stage_episodes=8, few_shot_episodes=4),
                    num_envs=2)
    try:
        out = capsys.readouterr().out
        lines = [ln for ln in out.splitlines() if ln.startswith("iter")]
        assert len(lines) == algo.training_iteration           # one line per iteration
        for needle in ("| train ", "| few-shot (", "| fine-tune ", "2 green + 2 red",
                       "3 green + 3 red", "4 green + 4 red", "4 green + 3 red"):
            assert any(needle in ln for ln in lines), needle
        assert "normalized" in out and "return/agent" in lines[0]
        assert "newcomer score" in out and "(green_2, red_2)" in out
        assert algo.dynamic_agents.members == ["green_0", "green_1", "green_2", "green_3",
                                               "red_0", "red_2", "red_3"]
    finally:
        algo.stop()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_frozen_parameters_have_requires_grad_false_and_stay_bitwise(ray_session, algo):
    """The contract tools rely on, in all three algorithms: during a few-shot phase a
    parameter that must not move has ``requires_grad == False`` on the learner, and it
    does not move; the modules with trainable parameters are the documented ones."""
    name, algo = algo, config(algo=algo).build_algo()
    try:
        train_until_learning(algo, iters=0)
        algo.add_agents("green")
        lrn = learner(algo)
        p0, _ = snapshot(lrn)
        algo.train()
        p1, _ = snapshot(lrn)
        trainable_modules = set()
        for mid in lrn.module.keys():
            for n, p in lrn.module[mid].named_parameters():
                if n.startswith("target"):
                    assert not p.requires_grad           # targets never train
                    continue
                if not p.requires_grad:
                    assert torch.equal(p0[(mid, n)], p1[(mid, n)]), (mid, n)
                else:
                    trainable_modules.add(mid)
        assert sorted(trainable_modules) == learning_in_phase(name, ["green_0", "red_0"],
                                                              ["green_1"])
        assert changed(p0, p1) == sorted(trainable_modules)
    finally:
        algo.stop()
