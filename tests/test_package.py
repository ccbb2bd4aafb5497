"""The package's public entry points."""

import numpy as np
import pytest
from pettingzoo import ParallelEnv


def test_import_registers_envs_with_tune():
    from ray.tune.registry import ENV_CREATOR, _global_registry

    import rllib_roma  # noqa: F401

    for name in ("finding_home", "predator_prey"):
        assert _global_registry.contains(ENV_CREATOR, name)
        env = _global_registry.get(ENV_CREATOR, name)({})
        assert list(env.possible_agents) == list(env.par_env.possible_agents)


@pytest.mark.parametrize("name,kwargs,agents", [
    ("finding_home", {"num_green": 3, "num_red": 1},
     ["green_0", "green_1", "green_2", "red_0"]),
    ("predator_prey", {"num_predators": 2, "num_prey": 2},
     ["predator_0", "predator_1", "prey_0", "prey_1"]),
])
def test_make_env_returns_the_parallel_env(name, kwargs, agents):
    import rllib_roma

    env = rllib_roma.make_env(name, **kwargs)
    assert isinstance(env, ParallelEnv)
    env.reset(seed=0)
    assert env.agents == agents


def test_env_package_does_not_claim_a_top_level_name():
    import rllib_roma.envs

    assert rllib_roma.envs.__name__ == "rllib_roma.envs"
    assert rllib_roma.envs.FindingHomeEnv.__module__.startswith("rllib_roma.envs.")


@pytest.mark.parametrize("name", ["finding_home", "predator_prey"])
def test_rgb_array_render_returns_a_frame(name):
    import rllib_roma

    env = rllib_roma.make_env(name, render_mode="rgb_array")
    env.reset(seed=3)
    env.step({a: 2 for a in env.agents})
    frame = env.render()
    assert frame.shape == (700, 700, 3) and frame.dtype == np.uint8
    # Not a blank canvas: bodies are drawn in colour.
    assert (frame != 255).any(axis=-1).mean() > 0.001
    env.close()


def test_version_is_the_one_in_pyproject():
    import re
    from pathlib import Path

    import rllib_roma

    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert rllib_roma.__version__ == re.search(r'^version = "(.+)"', pyproject, re.M)[1]


def test_progress_line_shows_a_dash_before_the_first_update_and_the_loss_after():
    from rllib_roma.callbacks import progress_line

    base = {"training_iteration": 3, "time_this_iter_s": 0.5,
            "env_runners": {"num_env_steps_sampled": 100,
                            "num_env_steps_sampled_lifetime": 300}}
    before = progress_line(base)
    assert "critic loss        — | actor loss        —" in before and "nan" not in before
    after = progress_line({**base, "learners": {"__shared__": {"critic_loss": 0.5,
                                                                "actor_loss": -1.25}}})
    assert "critic loss   0.5000 | actor loss  -1.2500" in after
    assert "env steps      300" in after and "env steps/s   200.0" in after
