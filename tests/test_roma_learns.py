"""A short seeded run learns: Finding Home (one green agent) goes from its untrained
greedy return to near the scripted policy's (-6.8; random: -27) in 1–2 minutes, with
Discrete actions and with Box actions (TD3 proper; μ = 0 is no force: about -21).

Denser updates than the paper's (4 critic updates per 20 env steps instead of per 100) and
γ = 0.95 keep it short; everything else is the real algorithm on the real env. τ: 0.01 for
Discrete actions; Box actions at 0.01 reached -6.0 only after 400 iterations (-30 at 300),
at 0.05 -9.5 after 400 (measured, seed 0).
"""

import pytest
from roma_helpers import train_until_return

from rllib_roma import RoMAConfig


@pytest.mark.parametrize("continuous,iterations,tau,margin", [
    (False, 500, 0.01, 10.0),               # 10k env steps
    (True, 400, 0.05, 5.0),                 # 8k env steps
], ids=["discrete", "box"])
def test_short_training_run_raises_finding_home_return(ray_session, continuous, iterations,
                                                       tau, margin):
    env = {"num_green": 1, "num_red": 0, "continuous_actions": continuous}
    config = (RoMAConfig().environment("finding_home", env_config=env)
              .env_runners(num_env_runners=0, num_envs_per_env_runner=4)
              .training(hidden_dim=16, embedding_dim=4, policy_feature_dim=32,
                        value_feature_dim=32, block_hidden_dim=32,
                        env_steps_per_cycle=20, train_batch_size_per_learner=256,
                        num_steps_sampled_before_learning_starts=500,
                        exploration_timesteps=3000, tau=tau, gamma=0.95)
              .debugging(seed=0))
    algo = config.build_algo()
    floor = -15.0 if continuous else -12.0                                # scripted about -7
    try:
        start, end, used = train_until_return(algo, env, margin=margin, floor=floor,
                                              budget=iterations)
    finally:
        algo.stop()
    print(f"learned in {used} of {iterations} iterations: {start:.1f} -> {end:.1f}")
    assert end > start + margin, (start, end, used)
    assert end > floor, (start, end, used)
