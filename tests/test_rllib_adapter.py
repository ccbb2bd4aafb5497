"""Our MultiAgentEnv adapter under RLlib's MultiAgentEnvRunner, local and remote, while the
roster changes between episodes and within one.

A PPO config supplies a stock module (one shared policy over flattened tokens): the point
here is the env side, not the learner.
"""

import pytest

import rllib_roma  # noqa: F401  (registers the envs)

SCHEDULE = [
    {"at_episode": 2, "join": {"green": 1}},                  # between episodes
    {"at_episode": 3, "at_step": 5, "join": {"red": 1}},      # within one
    {"at_episode": 4, "at_step": 7, "leave": ["green_0"]},    # within one
]


def _config(num_env_runners, num_envs, env_config):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import FlattenObservations

    return (
        PPOConfig()
        .environment("finding_home", env_config=env_config)
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs,
                     env_to_module_connector=lambda env, spaces=None, device=None:
                     FlattenObservations(multi_agent=True))
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, ep, **kw: "shared")
    )


def _summary(episodes):
    return [{"agents": sorted(e.agent_ids), "len": len(e),
             "steps": {a: len(e.agent_episodes[a]) for a in e.agent_ids},
             "done": e.is_done} for e in episodes]


def test_local_env_runner_one_env_follows_schedule():
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    runner = MultiAgentEnvRunner(config=_config(0, 1, {"schedule": SCHEDULE}))
    eps = _summary(runner.sample(num_episodes=7, random_actions=True))
    # Episode 0 is RLlib's env-checker reset; sampled episodes 0.. are env episodes 1..
    assert eps[0]["agents"] == ["green_0", "green_1", "red_0", "red_1"]
    assert "green_2" in eps[1]["agents"]
    ep3 = eps[2]
    # Joins after step 5, first observed after step 6, acts in steps 7..25.
    assert "red_2" in ep3["agents"] and ep3["steps"]["red_2"] == 25 - 6
    ep4 = eps[3]
    # Leaves after step 7; RLlib already sent its 8th action, which the env ignores and
    # answers with the final observation and terminated=True.
    assert ep4["steps"]["green_0"] == 8 and ep4["len"] == 25
    assert "green_0" not in eps[4]["agents"]
    runner.stop()


@pytest.mark.usefixtures("ray_session")
def test_remote_env_runner_two_envs_with_changing_roster():
    algo = _config(1, 2, {"schedule": SCHEDULE, "dropout_prob": 0.3}).build_algo()
    try:
        def sample(r):
            return _summary(r.sample(num_episodes=10, random_actions=False))

        eps = algo.env_runner_group.foreach_env_runner(sample, local_env_runner=False)[0]
        assert len(eps) >= 10 and all(e["done"] for e in eps)
        assert any("green_2" in e["agents"] for e in eps)        # scheduled joins happened
        assert any("red_2" in e["agents"] and e["steps"]["red_2"] < e["len"] for e in eps)
        # Dropouts: some agent played fewer steps than its episode.
        assert any(min(e["steps"].values()) < e["len"] for e in eps)
        # The two sub-envs are not replaying the same episodes (seeding, see adapter).
        assert len({tuple(sorted(e["steps"].items())) for e in eps}) > len(eps) // 2

        # A Python call on the remote env, mid-episode, between two sample() calls.
        def join_now(r):
            r.sample(num_timesteps=6, random_actions=True)
            out = []
            for env in r.env.envs:
                aid = env.unwrapped.add_agent("red", mid_episode=True)
                out.append((aid, aid in env.unwrapped.agents))    # joined this episode?
            return out

        joined = algo.env_runner_group.foreach_env_runner(join_now, local_env_runner=False)[0]
        now = [aid for aid, in_episode in joined if in_episode]
        assert now, joined
        eps = algo.env_runner_group.foreach_env_runner(
            lambda r: _summary(r.sample(num_timesteps=60, random_actions=True)),
            local_env_runner=False)[0]
        # (`num_timesteps` continues the running episodes; `num_episodes` would reset them.)
        # The running episode now holds the joiner for part of its length.
        assert any(aid in e["steps"] and e["steps"][aid] < e["len"]
                   for e in eps for aid in now)
    finally:
        algo.stop()
