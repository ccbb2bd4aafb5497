"""Batched evaluation (issue 29): Finding Home episodes stepped as one `FindingHomeBatch`
give the per-env path's numbers; `newcomer_score` plays its three controllers in one pass;
Predator-Prey and rosters that change during an episode keep the per-env path."""

import numpy as np
import pytest
import torch
from rllib_roma.envs import FindingHomeEnv
from rllib_roma.envs.finding_home_batch import FindingHomeBatch, why_not
from rllib_roma.envs.policies import scripted_actions
from roma_helpers import TINY, build_module

import rllib_roma.evaluation as evaluation

MIX = {"green_1": "random", "red_0": "scripted", "red_1": "random"}   # the rest: module


def mixed(env, agent_id):
    return MIX.get(agent_id, "module")


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny forwards: a second thread only waits for the other (the machine has 2 cores)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def paths(monkeypatch):
    """Records which path each `play_episodes`/`newcomer_score` call took, and with how
    many controllers."""
    calls = []

    def recorder(name, play, controllers_at):
        def recording(*args):
            calls.append((name, len(args[controllers_at])))
            return play(*args)
        return recording

    monkeypatch.setattr(evaluation, "_play_batched",
                        recorder("_play_batched", evaluation._play_batched, 4))
    monkeypatch.setattr(evaluation, "_play_per_env",
                        recorder("_play_per_env", evaluation._play_per_env, 5))
    return calls


def per_env(module, env_config, episodes, seed, controller):
    teams = FindingHomeEnv.TEAMS
    return evaluation._play_per_env(module, "finding_home", env_config, episodes, seed,
                                    [controller], teams)[0]


def assert_same(a, b):
    assert a["touches"] == b["touches"]
    for team in b["team_return"]:
        np.testing.assert_allclose(a["team_return"][team], b["team_return"][team],
                                   rtol=0, atol=1e-9)


# ---------------------------------------------------------------- one step
@pytest.mark.parametrize("continuous", [False, True])
def test_batched_step_equals_the_env_step(continuous):
    """From a random crowded state (contacts, collisions, moving bodies, some agents that
    send no action): positions, velocities, rewards, collisions, tokens and scripted
    actions after each step are the env's."""
    rng = np.random.default_rng(0)
    envs = [FindingHomeEnv(num_green=3, num_red=3, capacity=4, continuous_actions=continuous)
            for _ in range(3)]
    for i, env in enumerate(envs):
        env.reset(seed=i)
        for a in env.agents:
            env._bodies[a].state.p_pos = rng.uniform(-0.15, 0.15, 2)
            env._bodies[a].state.p_vel = rng.normal(size=2)
    batch = FindingHomeBatch.from_envs(envs)
    collisions = 0
    for _ in range(3):
        script = batch.scripted_actions()
        actions, acted = batch.no_actions()
        sent = []
        for i, env in enumerate(envs):
            theirs = scripted_actions(env)
            np.testing.assert_array_equal(script[i], [theirs[a] for a in batch.agents])
            sent.append({})
            for j, a in enumerate(batch.agents):
                if rng.random() < 0.8:
                    x = rng.uniform(0, 1, 5).astype(np.float32) if continuous \
                        else int(rng.integers(5))
                    actions[i, j], acted[i, j], sent[i][a] = x, True, x
        reward, coll = batch.step(actions, acted)
        tokens, mask = batch.observations()
        for i, env in enumerate(envs):
            obs, rewards, _, _, infos = env.step(sent[i])
            bodies = [env._bodies[a].state for a in batch.agents]
            np.testing.assert_allclose(batch.pos[i], [b.p_pos for b in bodies], 0, 1e-12)
            np.testing.assert_allclose(batch.vel[i], [b.p_vel for b in bodies], 0, 1e-12)
            assert reward[i] == pytest.approx(rewards["green_0"], abs=1e-12)
            assert coll[i] == infos["green_0"]["collisions"]
            np.testing.assert_allclose(tokens[i], [obs[a]["tokens"] for a in batch.agents],
                                       0, 1e-6)
            np.testing.assert_array_equal(mask, obs["green_0"]["mask"])
            collisions += coll[i]
    assert collisions > 0                                   # the contact path ran


# ---------------------------------------------------------------- play_episodes
CASES = {
    "2g2r": {"num_green": 2, "num_red": 2, "capacity": 4},
    "3g3r": {"num_green": 3, "num_red": 3, "capacity": 4},
    "slot_left_out": {"num_green": 3, "num_red": 3, "capacity": 4,
                      "members": ["green_0", "green_1", "red_0", "red_2"]},
    "continuous": {"num_green": 2, "num_red": 2, "capacity": 4, "continuous_actions": True},
}


@pytest.mark.parametrize("case", list(CASES))
def test_batched_play_gives_the_per_env_returns(case, paths):
    env_config = CASES[case]
    module, _ = build_module(env_config=env_config, inference_only=True, **TINY)
    batched = evaluation.play_episodes(module, "finding_home", env_config, 6, 300, mixed)
    assert paths == [("_play_batched", 1)]
    reference = per_env(module, env_config, 6, 300, mixed)
    assert_same(batched, reference)
    assert len(set(batched["team_return"]["green"])) > 1           # six different episodes


def test_newcomer_score_plays_one_pass_with_the_same_returns(paths, monkeypatch):
    env_config = CASES["3g3r"]
    module, _ = build_module(env_config=env_config, inference_only=True, **TINY)
    forwards = []
    forward = module.forward_inference
    monkeypatch.setattr(module, "forward_inference",
                        lambda batch: forwards.append(batch) or forward(batch))
    newcomers = ["green_1", "red_2"]
    batched = evaluation.newcomer_score(module, "finding_home", env_config, newcomers,
                                        episodes=5, seed=50)
    assert paths == [("_play_batched", 3)]
    assert len(forwards) == 25                     # one forward pass per step, max_cycles
    assert len(forwards[0]["green_0"]["obs"]["tokens"]) == 3 * 5      # all three runs
    assert len(forwards[0]["green_1"]["obs"]["tokens"]) == 5          # its module run only

    monkeypatch.setattr(evaluation, "why_not", lambda env: "forced per-env path")
    fallback = evaluation.newcomer_score(module, "finding_home", env_config, newcomers,
                                         episodes=5, seed=50)
    assert paths[1:] == [("_play_per_env", 3)]
    for kind in evaluation.CONTROLLERS:
        assert batched["returns"][kind] == pytest.approx(fallback["returns"][kind],
                                                         rel=0, abs=1e-9)
        one = per_env(module, env_config, 5, 50,
                      lambda env, a, _k=kind: _k if a in newcomers else "module")
        assert batched["returns"][kind] == pytest.approx(
            np.mean([np.mean(one["team_return"][t]) for t in ("green", "red")]), abs=1e-9)
    assert batched["score"] == pytest.approx(fallback["score"], abs=1e-9)


# ---------------------------------------------------------------- fallback
def test_rosters_that_can_change_and_predator_prey_keep_the_per_env_path(paths):
    fh = {"num_green": 2, "num_red": 2, "capacity": 4}
    scripted = {"controller": lambda env, a: "scripted"}
    out = evaluation.play_episodes(None, "predator_prey", {}, 2, 0, **scripted)
    assert paths == [("_play_per_env", 1)] and sum(out["touches"]) >= 0
    evaluation.play_episodes(None, "finding_home", {**fh, "dropout_prob": 0.5}, 2, 0,
                             **scripted)
    assert paths[1:] == [("_play_per_env", 1)]
    evaluation.play_episodes(None, "finding_home", fh, 2, 0, **scripted)
    assert paths[2:] == [("_play_batched", 1)]
    assert why_not(FindingHomeEnv(**fh, arrival_prob=0.1)) is not None
    assert why_not(FindingHomeEnv(**fh, schedule=[{"at_episode": 1, "join": {"green": 1}}]))


def test_batched_path_rejects_a_bad_controller_and_a_bad_action():
    fh = {"num_green": 1, "num_red": 1, "capacity": 2}
    with pytest.raises(ValueError, match=r"controller gave \{'green_0': 'greedy'\}"):
        evaluation.play_episodes(None, "finding_home", fh, 1, 0, lambda env, a: "greedy")
    env = FindingHomeEnv(**fh)
    env.reset(seed=0)
    batch = FindingHomeBatch.from_envs([env])
    with pytest.raises(ValueError, match=r"action 7 for 'red_0' .*allowed: 0..4"):
        batch.step(np.array([[0, 7]]))
    with pytest.raises(ValueError, match="dropout_prob"):
        FindingHomeBatch(FindingHomeEnv(**fh, dropout_prob=0.2), [])
