"""The `rllib` command: bad input is one line and exit code 2; YAML and Python experiment
files train (joins, sweeps, checkpoints, restore, resume); `rllib evaluate` reads the
roster from the checkpoint; results hold only values that Tune's loggers accept."""

import csv
import logging
from pathlib import Path

import pytest
from roma_helpers import TINY

from rllib_roma.cli import main

REPO = Path(__file__).resolve().parents[1]
TINY_YAML = """
tiny_join:
    run: RoMA
    env: finding_home
    stop: {{dynamic_agents/episodes: {episodes}}}
    config:
        env_config:
            num_green: 1
            num_red: 1
            capacity: 4
            schedule: [{{at_episode: 4, join: {{green: 1}}}}]
        num_env_runners: 0
        num_envs_per_env_runner: 2
        num_steps_sampled_before_learning_starts: 50
        train_batch_size_per_learner: 16
        critic_updates_per_cycle: 1
        tau: {tau}
        training: {training}
        dynamic_agents: {{few_shot_episodes: 4, new_agent_init: all_mean}}
"""


def tiny_yaml(tmp_path, episodes=12, tau="0.01"):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_YAML.format(episodes=episodes, tau=tau,
                                     training="{" + ", ".join(f"{k}: {v}" for k, v in
                                                              TINY.items()) + "}"))
    return path


def run_cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ---------------------------------------------------------------------------- bad input
BAD = [
    (["train", "--algo", "PPOX", "--env", "CartPole-v1"], "unknown algorithm 'PPOX'"),
    (["train", "--algo", "PPO", "--env", "CartPol-v1"], "unknown env 'CartPol-v1'"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--config", '{"lrr": 1}'],
     "unknown config key 'lrr'"),
    (["train", "--algo", "RoMA", "--env", "finding_home", "--config",
      '{"dynamic_agents": {"few_shot_episode": 3}}'], "few_shot_episode"),
    (["train", "--algo", "RoMA", "--env", "finding_home", "--config",
      '{"few_shot_episodes": -3}'], "few_shot_episodes=-3"),
    (["train", "--algo", "RoMA", "--env", "finding_home", "--config",
      '{"env_config": {"num_green": 9}}'], "team size 9"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--config", "{bad"], "not valid JSON"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--stop", '{"training_iteration": '
      '"ten"}'], "stop value of 'training_iteration'"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--bogus"], "--bogus"),
    (["train", "-f", "/no/such/file.yaml"], "does not exist"),
    (["train", "file"], "unexpected argument"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--num-cpus", "1", "--ray-address",
      "127.0.0.1:1"], "--num-cpus 1"),
    (["train", "--algo", "PPO", "--env", "CartPole-v1", "--config",
      '{"enable_rl_module_and_learner": false}'], "new API stack only"),
    (["evaluate", "/no/such/checkpoint"], "not an algorithm checkpoint"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
]


@pytest.mark.parametrize("argv,needle", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_input_is_one_line_naming_it_and_exit_code_2(capsys, argv, needle):
    rc, _, err = run_cli(capsys, *argv)
    lines = [ln for ln in err.splitlines() if ln.strip() and "WARNING" not in ln]
    assert rc == 2
    assert len(lines) == 1 and lines[0].startswith("rllib: error: "), err
    assert needle in lines[0] and "Traceback" not in err


@pytest.mark.parametrize("text,needle", [
    ("exp: {run: RoMA, env: finding_home\n", "not valid YAML at line"),
    ("exp: {run: RoMA, envv: finding_home}\n", "unknown key(s) ['envv']"),
    ("exp: {env: finding_home}\n", "has no 'run'"),
    ("exp: {run: RoMA, env: finding_home, config: {few_shot_episodes: "
     "{grid_search: [4, -1]}}}\n", "few_shot_episodes=-1"),
    ("- just a list\n", "must map an experiment name"),
])
def test_bad_experiment_files(capsys, tmp_path, text, needle):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    rc, _, err = run_cli(capsys, "train", "-f", f)
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("name", ["finding_home_2g2r", "finding_home_join", "predator_prey_3v1"])
def test_each_tuned_example_has_a_yaml_twin_with_the_same_config_and_stop(name):
    from rllib_roma.cli.experiments import from_file
    from rllib_roma.cli.train import make_config

    (yml,), (py,) = from_file(REPO / f"tuned_examples/{name}.yaml"), \
        from_file(REPO / f"tuned_examples/{name}.py")
    a, b = (make_config(e, None)[1].to_dict() for e in (yml, py))
    assert {k: str(v) for k, v in a.items()} == {k: str(v) for k, v in b.items()}
    assert yml.stop == py.stop and yml.stop


def test_grid_search_becomes_a_tune_sweep_at_its_path():
    from rllib_roma.cli.configs import algorithm_class, build_config

    config, space = build_config(algorithm_class("RoMA"), "finding_home", {
        "tau": {"grid_search": [0.01, 0.02]},
        "env_config": {"num_green": {"grid_search": [1, 2]}, "num_red": 1}})
    assert config.tau == 0.01 and config.env_config == {"num_green": 1, "num_red": 1}
    assert space["tau"] == {"grid_search": [0.01, 0.02]}
    assert space["env_config"] == {"num_green": {"grid_search": [1, 2]}, "num_red": 1}


# ---------------------------------------------------------------------------- training
def _tbx_warnings():
    """Records what Tune's TBX logger warns (it warns once per process: reset first)."""
    from ray.util.debug import reset_log_once

    reset_log_once("invalid_tbx_value")
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logging.getLogger("ray.tune.logger.tensorboardx").addHandler(handler)
    return records, handler


def _scalars_only(d, path=""):
    bad = []
    for k, v in d.items():
        if isinstance(v, dict):
            bad += _scalars_only(v, f"{path}{k}/")
        elif not isinstance(v, int | float | str | bool | type(None)):
            bad.append(f"{path}{k}={v!r}")
    return bad


def test_yaml_with_a_join_and_a_sweep_trains_checkpoints_and_evaluates(
        ray_session, capsys, tmp_path):
    pytest.importorskip("tensorboardX")     # a dependency of ray[tune]; the TBX logger's
    f = tiny_yaml(tmp_path, tau="{grid_search: [0.01, 0.02]}")
    records, handler = _tbx_warnings()
    try:
        rc, out, err = run_cli(capsys, "train", "file", f, "--storage-path", tmp_path / "res")
    finally:
        logging.getLogger("ray.tune.logger.tensorboardx").removeHandler(handler)
    assert rc == 0, err
    checkpoints = [ln.split("checkpoint: ", 1)[1] for ln in out.splitlines()
                   if ln.startswith("checkpoint: ")]
    assert len(checkpoints) == 2                       # one per grid point
    for c in checkpoints:                              # the joined agent's module is in it
        assert (Path(c) / "learner_group/learner/rl_module/green_1").is_dir()
    assert not [r.getMessage() for r in records if "invalid value" in r.getMessage()]

    trial_dirs = sorted((tmp_path / "res" / "tiny_join").glob("RoMA_*"))
    assert len(trial_dirs) == 2
    for d in trial_dirs:
        rows = list(csv.DictReader(open(d / "progress.csv")))
        assert rows and rows[-1]["dynamic_agents/team_size/green"] == "2"
        assert rows[-1]["dynamic_agents/phase_id"] in ("1", "2")
        assert list(d.glob("events.out.tfevents.*"))
    import json

    last = [json.loads(ln) for ln in open(trial_dirs[0] / "result.json")][-1]
    assert "ProgressLine" in str(last["config"]["callbacks"])   # sweeps print it too
    last.pop("config")                                 # the trial's config, not a metric
    assert _scalars_only(last) == []

    render = tmp_path / "render"
    rc, out, err = run_cli(capsys, "evaluate", checkpoints[0], "--episodes", 3,
                           "--render", render)
    assert rc == 0, err
    assert "roster green_0, green_1, red_0 (2g1r)" in out
    assert out.count("normalized score") == 2           # green and red
    assert (render / "episode.gif").is_file() and len(list(render.glob("frame_*.png"))) == 26

    # --restore: the checkpoint's roster and episode count carry on
    rc, out, err = run_cli(capsys, "train", "--restore", checkpoints[0], "--stop",
                           '{"dynamic_agents/episodes": 20}', "--name", "restored",
                           "--storage-path", tmp_path / "res")
    assert rc == 0, err
    (d,) = (tmp_path / "res" / "restored").glob("RoMA_*")
    rows = list(csv.DictReader(open(d / "progress.csv")))
    assert int(rows[0]["dynamic_agents/episodes"]) > 12         # counted on, not from 0
    assert rows[0]["dynamic_agents/team_size/green"] == "2"

    # --resume of a finished experiment: nothing left to run, same checkpoints
    rc, out, err = run_cli(capsys, "train", "file", f, "--storage-path", tmp_path / "res",
                           "--resume")
    assert rc == 0, err
    assert sorted(ln.split("checkpoint: ", 1)[1] for ln in out.splitlines()
                  if ln.startswith("checkpoint: ")) == sorted(checkpoints)


def test_a_stop_key_no_result_has_is_one_clear_error(ray_session, capsys, tmp_path):
    rc, _, err = run_cli(capsys, "train", "-f", tiny_yaml(tmp_path), "--stop",
                         '{"episodes_totl": 3}', "--storage-path", tmp_path / "res")
    assert rc == 2 and "stop key 'episodes_totl' is not in the results" in err
    assert "training_iteration" in err


def test_any_rllib_algorithm_trains_and_evaluates_from_flags(ray_session, capsys, tmp_path):
    rc, out, err = run_cli(
        capsys, "train", "--algo", "PPO", "--env", "CartPole-v1", "--config",
        '{"num_env_runners": 0, "train_batch_size_per_learner": 256, "minibatch_size": 128,'
        ' "num_epochs": 1}', "--stop", '{"training_iteration": 1}', "--num-samples", 2,
        "--storage-path", tmp_path / "res")
    assert rc == 0, err
    ckpt, other = [ln.split("checkpoint: ", 1)[1] for ln in out.splitlines()
                   if ln.startswith("checkpoint: ")]          # two samples, two trials
    assert Path(ckpt).parent != Path(other).parent
    rc, out, err = run_cli(capsys, "evaluate", ckpt, "--episodes", 2)
    assert rc == 0, err
    assert "PPO on CartPole-v1; 2 greedy episodes" in out and "episode return mean" in out
