"""The package's public entry points."""

import os
from pathlib import Path

import numpy as np
import pytest
from pettingzoo import ParallelEnv

REPO = Path(__file__).resolve().parents[1]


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


def test_version_is_the_one_in_pyproject_and_the_changelog():
    """One version: pyproject's, the installed package's and the CHANGELOG's top release
    heading (`## X.Y.Z — date`; an "Unreleased" heading above it is allowed)."""
    import re

    import rllib_roma

    pyproject = re.search(r'^version = "(.+)"', (REPO / "pyproject.toml").read_text(), re.M)[1]
    changelog = re.search(r"^## (\d+\.\d+\.\d+)\b", (REPO / "CHANGELOG.md").read_text(), re.M)
    assert changelog is not None, "CHANGELOG.md has no '## X.Y.Z' release heading"
    assert rllib_roma.__version__ == pyproject == changelog[1]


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
    no_policy_step = progress_line({**base, "learners": {"__shared__": {
        "critic_loss": 0.5, "actor_loss": float("nan")}}})
    assert "critic loss   0.5000 | actor loss        —" in no_policy_step


def test_a_non_editable_install_ships_its_data_and_the_rllib_command(ray_session, tmp_path):
    """`pip install --no-deps .` into a fresh venv (the dependencies come from this
    interpreter's site-packages through a .pth line, which loads no editable finder), then
    `rllib evaluate` on a tiny checkpoint from outside the source tree: anchors.json must
    come with the package, and the command must be installed."""
    import shutil
    import subprocess
    import sys
    import sysconfig

    from roma_helpers import TINY

    from rllib_roma import RoMAConfig

    algo = (RoMAConfig().environment("finding_home", env_config={"num_green": 2, "num_red": 2,
                                                                "capacity": 4})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
            .training(**TINY).build_algo())
    try:
        ckpt = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()

    src = tmp_path / "src"                       # a copy: the build writes into its tree
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for pkg in ("rllib_roma", "envs"):
        shutil.copytree(REPO / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    (site / "deps_from_outer_venv.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    py = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAY_ADDRESS")}
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-build-isolation", str(src)], check=True, env=env,
                   cwd=tmp_path, capture_output=True)
    where = subprocess.run([str(py), "-c", "import rllib_roma; print(rllib_roma.__file__)"],
                           env=env, cwd=tmp_path, capture_output=True, text=True, check=True)
    assert where.stdout.strip().startswith(str(site))            # not the source tree
    out = subprocess.run([str(venv / "bin" / "rllib"), "evaluate", ckpt, "--episodes", "2"],
                         env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.count("normalized score") == 2, out.stdout      # green and red
    assert "(normalized: 0 = random, 1 = scripted; anchors file, 2g2r)" in out.stdout
