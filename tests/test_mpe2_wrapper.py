"""`EntityTokenWrapper` (issue 14, part 2): stock mpe2 scenarios as entity tokens. Every
number of mpe2's flat vector lands in exactly one token feature (none lost, none twice),
the tokens mean what they say (positions against mpe2's own world state), and RoMA trains
on the wrapped envs; scenarios it does not know are one clear error."""

import numpy as np
import pytest
from mpe2 import simple_adversary_v3, simple_push_v3, simple_spread_v4, simple_tag_v4
from rllib_roma.envs import EntityTokenWrapper, RLlibParallelEnv, make_mpe2_env
from roma_helpers import TINY, local_learner

from rllib_roma import MATD3AttentionConfig, RoMAConfig
from rllib_roma.core.entity_tokens import read_spec

SCENARIOS = {
    "spread_N3": lambda **kw: simple_spread_v4.parallel_env(N=3, **kw),
    "spread_N6": lambda **kw: simple_spread_v4.parallel_env(N=6, **kw),
    "tag_3v1": lambda **kw: simple_tag_v4.parallel_env(**kw),
    "tag_2v3_obstacles1": lambda **kw: simple_tag_v4.parallel_env(
        num_adversaries=2, num_good=3, num_obstacles=1, **kw),
    "adversary_N2": lambda **kw: simple_adversary_v3.parallel_env(N=2, **kw),
    "adversary_N4": lambda **kw: simple_adversary_v3.parallel_env(N=4, **kw),
}


@pytest.mark.parametrize("make", SCENARIOS.values(), ids=SCENARIOS.keys())
def test_every_number_of_the_mpe2_vector_lands_in_exactly_one_token(make):
    raw, env = make(), EntityTokenWrapper(make())
    for agent in env.possible_agents:
        layout = env.layout(agent)
        width = raw.observation_space(agent).shape[0]
        assert len(layout) == width                               # every index has a place
        assert len(set(layout)) == width                          # no two share one
        static = {env.entity_token_spec().self_feature, *range(5, 5 + len(env.kinds))}
        assert not {f for _, f in layout} & static                # none overwrites a flag
        # Distinct numbers in, each found once in the tokens, at its place.
        tokens = env.tokens_of(agent, np.arange(1, width + 1, dtype=np.float32))["tokens"]
        moved = tokens.copy()
        moved[:, sorted(static)] = 0
        assert sorted(moved[moved != 0].tolist()) == list(range(1, width + 1))
    obs_raw, _ = raw.reset(seed=3)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):                                           # and on real play
        for agent, vector in obs_raw.items():
            np.testing.assert_array_equal(env.flat_observation(agent, obs[agent]), vector)
            assert env.observation_space(agent).contains(obs[agent])
        actions = {a: int(rng.integers(5)) for a in raw.agents}
        obs_raw, *_ = raw.step(actions)
        obs, *_ = env.step(actions)


@pytest.mark.parametrize("make", SCENARIOS.values(), ids=SCENARIOS.keys())
def test_tokens_say_what_mpe2_world_holds(make):
    env = EntityTokenWrapper(make())
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
    world = env.unwrapped.world
    agents = world.agents
    landmarks = [lm for lm in world.landmarks if not getattr(lm, "boundary", False)]
    S, kind = len(agents), {k: 5 + i for i, k in enumerate(env.kinds)}
    for i, me in enumerate(agents):
        tokens, mask = obs[me.name]["tokens"], obs[me.name]["mask"]
        assert tokens[i, 4] == 1 and tokens[:, 4].sum() == 1      # is_self on its own token
        for j, other in enumerate(agents):
            assert tokens[j, kind["agent"]] == 1 and mask[j] == 1
            if j != i:
                np.testing.assert_allclose(tokens[j, :2], other.state.p_pos - me.state.p_pos,
                                           rtol=1e-6)
        for k, lm in enumerate(landmarks):
            assert tokens[S + k, kind["landmark"]] == 1
            np.testing.assert_allclose(tokens[S + k, :2], lm.state.p_pos - me.state.p_pos,
                                       rtol=1e-6)
        if env.scenario_name == "simple_adversary":               # the goal: good agents only
            if me.adversary:
                assert mask[-1] == 0 and not tokens[-1].any()
            else:
                np.testing.assert_allclose(tokens[-1, :2],
                                           me.goal_a.state.p_pos - me.state.p_pos, rtol=1e-6)
        if env.scenario_name == "simple_tag":                     # a good agent's velocity
            for j, other in enumerate(agents):
                if j != i and not other.adversary:
                    np.testing.assert_allclose(tokens[j, 2:4], other.state.p_vel, rtol=1e-6)


def test_the_spec_gives_mpe2s_teams_and_passes_validation():
    env = RLlibParallelEnv(EntityTokenWrapper(simple_tag_v4.parallel_env(num_adversaries=2)))
    spec = read_spec(env)
    assert spec.types() == ["adversary", "agent"]
    assert spec.agent_slots == ("adversary_0", "adversary_1", "agent_0")
    assert env.max_cycles == 25


def test_actions_pass_through_unchanged_continuous_too():
    env = EntityTokenWrapper(simple_spread_v4.parallel_env(N=3, continuous_actions=True))
    assert env.action_space("agent_0").shape == (5,)
    env.reset(seed=0)
    obs, rewards, *_ = env.step({a: np.full(5, 0.5, np.float32) for a in env.agents})
    assert set(obs) == set(rewards) == {"agent_0", "agent_1", "agent_2"}


def test_a_scenario_it_does_not_know_is_one_clear_error():
    with pytest.raises(ValueError, match=r"EntityTokenWrapper knows the mpe2 scenarios "
                                         r"\['simple_adversary', 'simple_spread', "
                                         r"'simple_tag'\]; got raw_env with scenario "
                                         r"'mpe2.simple_push.simple_push'"):
        EntityTokenWrapper(simple_push_v3.parallel_env())


def test_partial_observability_is_refused_by_name():
    with pytest.raises(ValueError, match=r"needs mpe2's full observability; got "
                                         r"\{'num_agent_neighbors': 1\}"):
        EntityTokenWrapper(simple_spread_v4.parallel_env(N=3, num_agent_neighbors=1))


def test_a_wrong_scenario_argument_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"env_config keys \['num_agents'\] are not arguments "
                                         r"of mpe2.simple_spread_v4; allowed: \['N', "):
        make_mpe2_env("mpe2_simple_spread", num_agents=3)


@pytest.mark.parametrize("config_cls,env_name,env_config", [
    (RoMAConfig, "mpe2_simple_tag", {"num_adversaries": 2, "num_good": 1}),
    (MATD3AttentionConfig, "mpe2_simple_spread", {"N": 3}),
    (RoMAConfig, "mpe2_simple_adversary", {"N": 2}),
])
def test_roma_and_its_baseline_train_on_the_wrapped_scenarios(ray_session, config_cls,
                                                              env_name, env_config):
    algo = (config_cls().environment(env_name, env_config=env_config)
            .env_runners(num_env_runners=0)
            .training(num_steps_sampled_before_learning_starts=50,
                      train_batch_size_per_learner=16, **TINY)
            .debugging(seed=0)).build_algo()
    try:
        updates = 0
        for _ in range(3):
            result = algo.train()
            updates = int(local_learner(algo).module.shared.critic_update_count)
        assert updates > 0
        assert np.isfinite(result["learners"]["__shared__"]["critic_loss"])
        assert algo.dynamic_agents.members == list(
            algo.config.make_probe_env().possible_agents)
        with pytest.raises(ValueError, match=r"env EntityTokenWrapper has no set_roster"):
            algo.add_agents("agent")                      # mpe2 cannot change N
    finally:
        algo.stop()


def test_common_reset_seeds_work_for_any_pettingzoo_env():
    """RoMA's parallel start search replays fixed reset seeds (`fix_reset_seed`); through
    the generic adapter that works for any PettingZoo env: the same start every reset while
    fixed, then fresh starts again, reproducibly and distinct per env copy."""
    def first_obs(env, seed=None):
        obs, _ = env.reset(seed=seed)
        return np.concatenate([np.ravel(obs[a]["tokens"]) for a in sorted(obs)])

    def adapter(worker, copy=0):
        return RLlibParallelEnv(EntityTokenWrapper(simple_spread_v4.parallel_env(N=2)),
                                worker_index=worker, vector_index=copy)

    # twin: the same copy in another run of the same script; other: the runner's next copy
    env, other, twin = adapter(1), adapter(1, copy=1), adapter(1)
    first_obs(env, seed=0)
    env.fix_reset_seed(123)
    fixed = [first_obs(env) for _ in range(3)]
    assert all(np.array_equal(fixed[0], o) for o in fixed)
    env.fix_reset_seed(None)
    after = [first_obs(env) for _ in range(2)]
    assert not np.array_equal(after[0], after[1])
    assert not any(np.array_equal(fixed[0], o) for o in after)
    # the same calls give the same episodes afterwards on the same copy in another run,
    # and other ones on another copy
    for copy in (twin, other):
        first_obs(copy, seed=0)
        copy.fix_reset_seed(123)
        [first_obs(copy) for _ in range(3)]
        copy.fix_reset_seed(None)
    assert np.array_equal(first_obs(twin), after[0])
    assert not np.array_equal(first_obs(other), after[0])
