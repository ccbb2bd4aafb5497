"""Joins that the env starts (issue 15): an agent the env spawns on its own acts at once
through the env runners' type-agnostic placeholder, the runner reports it, and the driver
gives it its own module through the same join path as `add_agents` (few-shot phase,
shared weights bitwise frozen). Nothing in RLlib asserts."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from rllib_roma.envs import FindingHomeEnv
from roma_helpers import TINY, changed, local_learner, snapshot

from rllib_roma import RoMA, RoMAConfig
from rllib_roma.algorithms.roma.default_roma_rl_module import (
    NEWCOMER_MODULE_ID,
    SHARED_MODULE_ID,
)
from rllib_roma.core.entity_tokens import EntityTokenSpec

FH = {"num_green": 1, "num_red": 1, "capacity": 3}


# ---------------------------------------------------------------------------- the env
def play(env, episodes, seed=0):
    """(agents at reset, agents that joined mid-episode with their step) per episode."""
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        start, mid = sorted(obs), []
        while env.agents:
            before = set(env.agents)
            obs, *_ = env.step({a: 0 for a in env.agents})
            mid += [(env.steps, a) for a in sorted(set(obs) - before)]
        out.append((start, mid))
    return out


def test_arrivals_are_seeded_stop_at_capacity_and_respect_the_teams():
    runs = [play(FindingHomeEnv(**FH, arrival_prob=0.5), 8, seed=3) for _ in range(2)]
    assert runs[0] == runs[1]                                  # seeded
    assert any(mid for _, mid in runs[0]) and len(runs[0][-1][0]) == 6   # up to capacity 3+3
    only_red = play(FindingHomeEnv(**FH, arrival_prob=1.0, arrival_teams=["red"]), 3)
    joined = {a for start, mid in only_red for a in start + [m for _, m in mid]}
    assert joined == {"green_0", "red_0", "red_1", "red_2"}


def test_no_arrivals_draw_nothing_so_old_runs_stay_the_same():
    a, b = FindingHomeEnv(**FH), FindingHomeEnv(**FH, arrival_prob=0.0)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    for _ in range(5):
        np.testing.assert_array_equal(oa["green_0"]["tokens"], ob["green_0"]["tokens"])
        oa, *_ = a.step({x: 1 for x in a.agents})
        ob, *_ = b.step({x: 1 for x in b.agents})


@pytest.mark.parametrize("kwargs,needle", [
    ({"arrival_prob": 1.5}, r"arrival_prob is 1.5; it must be in \[0, 1\]"),
    ({"arrival_teams": ["blue"]}, r"arrival_teams is \['blue'\]; it must be a non-empty list "
                                  r"of teams from \['green', 'red'\]"),
    ({"schedule": [{"at_episode": 1, "join": {"red": 1}, "by": "nobody"}]},
     r"by='nobody' is not allowed; allowed: \['algorithm', 'env'\]"),
])
def test_bad_arrival_settings(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        FindingHomeEnv(**FH, **kwargs)


def test_schedule_entries_by_env_stay_in_the_env():
    schedule = [{"at_episode": 2, "join": {"red": 1}},
                {"at_episode": 3, "at_step": 5, "join": {"green": 1}, "by": "env"}]
    cfg = RoMAConfig().environment("finding_home", env_config={**FH, "schedule": schedule})
    cfg.training(**TINY).validate()
    assert cfg.agent_schedule == [schedule[0]]                 # the driver applies this one
    assert cfg.env_config["schedule"] == [schedule[1]]         # each env copy this one


@pytest.mark.parametrize("algo", ["MATD3Attention", "MAAC"])
@pytest.mark.parametrize("env_config", [
    {"arrival_prob": 0.2},
    {"schedule": [{"at_episode": 1, "join": {"red": 1}, "by": "env"}]},
], ids=["arrival_prob", "schedule_by_env"])
def test_the_baselines_refuse_env_started_joins_at_once(algo, env_config):
    import rllib_roma

    cfg = getattr(rllib_roma, f"{algo}Config")().environment(
        "finding_home", env_config={**FH, **env_config})
    with pytest.raises(ValueError, match=rf"{algo} takes no joins that the env starts"):
        cfg.validate()


# ---------------------------------------------------------------------------- the placeholder
def test_the_placeholder_acts_like_a_zero_embedding_and_uniform_selectors(ray_session):
    """Type-agnostic: the newcomer's rows go through the shared layers with its slot's
    table rows, which are zeros (no module yet): the same logits as an agent module
    whose ID embedding is 0 and whose selectors are uniform."""
    cfg = RoMAConfig().environment("finding_home", env_config=FH).training(**TINY)
    cfg.validate()
    runner_module = cfg.get_multi_rl_module_spec(inference_only=True).build()
    assert NEWCOMER_MODULE_ID in runner_module
    env = FindingHomeEnv(**{**FH, "members": ["green_0", "green_1", "red_0"]})
    obs, _ = env.reset(seed=1)
    rows = {k: torch.as_tensor(v[None]) for k, v in obs["green_1"].items()}
    placeholder = runner_module.forward_inference(
        {NEWCOMER_MODULE_ID: {"obs": rows}})[NEWCOMER_MODULE_ID]
    slot = runner_module.cfg["slot_index"]["green_1"]
    assert runner_module.observer_slots(rows).tolist() == [slot]
    spec = cfg.get_multi_rl_module_spec(inference_only=True).rl_module_specs["green_0"]
    runner_module.add_module("green_1", spec.build())
    with torch.no_grad():
        runner_module["green_1"].policy_embedding.zero_()
        runner_module["green_1"].policy_selector.zero_()
    own = runner_module.forward_inference({"green_1": {"obs": rows}})["green_1"]
    torch.testing.assert_close(placeholder["action_dist_inputs"], own["action_dist_inputs"])


# ---------------------------------------------------------------------------- the algorithm
def config(env_config, num_env_runners=2, **dynamic):
    return (RoMAConfig().environment("finding_home", env_config=env_config)
            .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(**{"few_shot_episodes": 8, "new_agent_init": "all_mean",
                               **dynamic})
            .debugging(seed=0))


def runner_modules(algo):
    return algo.env_runner_group.foreach_env_runner(
        lambda r: sorted(r.module.keys()), local_env_runner=False)


def test_arrivals_on_two_remote_runners_become_modules_with_the_phase_frozen(ray_session):
    algo = config({**FH, "arrival_prob": 0.5}, few_shot_episodes=40).build_algo()
    try:
        lrn = local_learner(algo)
        frozen_checked = placeholder_rows_checked = False
        while algo.dynamic_agents.episodes < 50:
            known = set(algo.dynamic_agents.modules)
            before, _ = snapshot(lrn)
            in_phase = algo.dynamic_agents.phase == "few_shot"
            updates = int(lrn.module.shared.critic_update_count)
            algo.train()
            new = set(algo.dynamic_agents.modules) - known
            after, _ = snapshot(lrn)
            if in_phase and algo.dynamic_agents.phase == "few_shot" and \
                    lrn.module.shared.critic_update_count > updates:   # it learned, and
                moved = set(changed(before, after))
                learning = set(algo.dynamic_agents.trainable_now() or ())
                assert SHARED_MODULE_ID not in moved                    # bitwise frozen,
                assert moved <= learning, moved - learning              # old agents too
                frozen_checked |= bool(known - learning - {SHARED_MODULE_ID})
            for aid in new:        # its steps before its module existed: in its slot
                slot = lrn.module.cfg["slot_index"][aid]
                rows = algo.replay.rows_with_slots([slot])
                assert len(rows) > 0
                cols = algo.replay._data["agent_slot"][rows] == slot
                own = algo.replay._data["obs_tokens"][rows][cols]
                col = list(algo.replay.token_cols).index(slot)
                assert (own[:, col, runner_module_self_feature(lrn)] == 1).all()
                placeholder_rows_checked = True
        joined = [e for e in algo.dynamic_agents.events if e["source"] == "env"]
        assert joined and frozen_checked and placeholder_rows_checked
        modules = sorted([SHARED_MODULE_ID, *algo.dynamic_agents.modules])
        assert sorted(lrn.module.keys()) == modules
        for on_runner in runner_modules(algo):
            assert on_runner == sorted([*modules, NEWCOMER_MODULE_ID])
    finally:
        algo.stop()


def runner_module_self_feature(lrn):
    return lrn.module.cfg["is_self_feature"]


def test_two_runners_reporting_one_id_make_one_module(ray_session):
    from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

    from rllib_roma.algorithms.roma.roster.dynamic_agents_callback import PLACEHOLDER_STEPS_KEY

    def runner_report(steps):            # what a runner's `get_metrics()` returns
        logger = MetricsLogger()
        for aid, n in steps.items():
            logger.log_value((PLACEHOLDER_STEPS_KEY, aid), n, reduce="sum",
                             clear_on_reduce=True)
        return logger.reduce()

    algo = config(dict(FH), num_env_runners=0).build_algo()
    try:
        reports = [runner_report({"green_1": 30}), runner_report({"green_1": 12, "red_1": 4})]
        algo._ingest([], reports)                      # two runners' metrics, one id twice
        algo.update_roster()
        assert sorted(algo.dynamic_agents.modules) == ["green_0", "green_1", "red_0", "red_1"]
        assert [e["new"] for e in algo.dynamic_agents.events if e["source"] == "env"] == \
            [["green_1", "red_1"]]
        algo._ingest([], reports[:1])                  # reported again later: nothing new
        algo.update_roster()
        assert len([e for e in algo.dynamic_agents.events if e["source"] == "env"]) == 1
    finally:
        algo.stop()


def test_a_checkpoint_after_an_env_started_join_restores_with_its_module(ray_session,
                                                                       tmp_path):
    algo = config({**FH, "arrival_prob": 1.0}, num_env_runners=0).build_algo()
    try:
        while not [e for e in algo.dynamic_agents.events if e["source"] == "env"]:
            algo.train()
        modules = sorted(algo.dynamic_agents.modules)
        path = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    restored = RoMA.from_checkpoint(path)
    try:
        assert sorted(restored.dynamic_agents.modules) == modules
        assert set(modules) <= set(local_learner(restored).module.keys())
        restored.train()
    finally:
        restored.stop()


# ---------------------------------------------------------------------------- third party
SLOTS = ("rover_0", "rover_1", "rover_2")


class Spawner(MultiAgentEnv):
    """Written here, not built on rllib_roma.envs: rovers drive to a beacon; at step 7 of
    every episode one more rover comes online by itself (no set_roster: the env alone
    decides who plays). Tokens: the rover slots, then the beacon; (dx, dy, is_self)."""

    ghost = None                         # an id the env may not have (error test)

    def __init__(self, config=None):
        super().__init__()
        self.possible_agents = list(SLOTS)
        space = gym.spaces.Dict({"tokens": gym.spaces.Box(-9, 9, (4, 3), np.float32),
                                 "mask": gym.spaces.Box(0, 1, (4,), np.float32)})
        self.observation_spaces = {a: space for a in SLOTS}
        self.action_spaces = {a: gym.spaces.Discrete(5) for a in SLOTS}
        self.rng = np.random.default_rng(0)

    def entity_token_spec(self):
        return EntityTokenSpec(num_tokens=4, token_dim=3, self_feature=2,
                               agent_slots=SLOTS, agent_types={a: "rover" for a in SLOTS})

    def _obs(self):
        out = {}
        for a in self.agents:
            tokens, mask = np.zeros((4, 3), np.float32), np.zeros(4, np.float32)
            for b in self.agents:
                i = SLOTS.index(b) if b in SLOTS else 0
                tokens[i, :2] = self.pos[b] - (0 if b == a else self.pos[a])
                tokens[i, 2], mask[i] = float(b == a), 1.0
            tokens[3, :2], mask[3] = self.beacon - self.pos[a], 1.0
            out[a] = {"tokens": tokens, "mask": mask}
        return out

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.agents, self.t = ["rover_0"], 0
        self.pos = {"rover_0": self.rng.uniform(-1, 1, 2).astype(np.float32)}
        self.beacon = self.rng.uniform(-1, 1, 2).astype(np.float32)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        moves = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], np.float32) * 0.1
        for a, act in actions.items():
            self.pos[a] = np.clip(self.pos[a] + moves[int(act)], -2, 2)
        if self.t == 7:                                        # a rover comes online
            new = type(self).ghost or "rover_1"
            self.agents.append(new)
            self.pos[new] = self.rng.uniform(-1, 1, 2).astype(np.float32)
        obs = self._obs()
        rewards = {a: -float(np.linalg.norm(self.beacon - self.pos[a])) for a in obs}
        done = self.t >= 20
        return (obs, rewards, {**{a: False for a in obs}, "__all__": False},
                {**{a: done for a in obs}, "__all__": done}, {a: {} for a in obs})


def test_roma_trains_through_a_third_party_env_that_spawns_an_agent_at_step_7(ray_session):
    algo = (RoMAConfig().environment(Spawner)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=2)
            .training(num_steps_sampled_before_learning_starts=100,
                      train_batch_size_per_learner=32, critic_updates_per_cycle=2, **TINY)
            .dynamic_agents(few_shot_episodes=8, new_agent_init="all_mean")
            .debugging(seed=0)).build_algo()
    try:
        assert algo.dynamic_agents.modules == ["rover_0"]
        seen, own_module = set(), set()
        for _ in range(8):
            result = algo.train()
            seen |= set(result["env_runners"].get("agent_episode_returns_mean", {}))
            own_module |= set(result["env_runners"].get("module_episode_returns_mean", {}))
        assert algo.dynamic_agents.modules == ["rover_0", "rover_1"]
        assert "rover_1" in local_learner(algo).module.keys()
        assert "rover_1" in seen
        assert {"rover_1", NEWCOMER_MODULE_ID} <= own_module   # first the placeholder, then
        # its own module (RLlib's per-module returns name the module each episode used)
        assert np.isfinite(result["learners"]["__shared__"]["critic_loss"])
    finally:
        algo.stop()


def test_an_env_started_id_that_is_no_slot_is_one_clear_error(ray_session):
    ghost = type("GhostSpawner", (Spawner,), {"ghost": "drone_9"})
    algo = (RoMAConfig().environment(ghost).env_runners(num_env_runners=0)
            .training(**TINY)).build_algo()
    try:
        with pytest.raises(Exception, match=r"the env started agent 'drone_9', which is not "
                                            r"a slot of the env"):
            for _ in range(3):
                algo.train()
    finally:
        algo.stop()
