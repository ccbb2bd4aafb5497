"""The join measure the method cannot move (issue 30): the newcomer score's references are
fixed at the join and every point reports the old agents' drift against them; a crossing
reaches the target only if it holds over issue 51's window (every point to 1200 episodes
after the join, or ``hold_episodes`` after the crossing, >= 0.9 x the target, the last and
the final measure >= the target; `benchmarks.lib.hold_rule`, tests/test_hold_rule.py)."""

from types import SimpleNamespace

import pytest
from rllib_roma.envs import make_env
from test_few_shot import ScriptedModule
from test_run_checkpoint import ARGS, FakeAlgo, rising_measure

from benchmarks.lib.evaluation import EVAL_SEED, Measure, fh_config, reference_key
from benchmarks.reproduction import reproduce_runs


def falling_after(algo, top):
    """Rises as `rising_measure` (0.5 at episode 50), then falls to 0.1 after ``top``."""
    rising = rising_measure(algo)

    def measure(episodes, seed):
        if algo.dynamic_agents.episodes > top:
            return {"newcomer_score": 0.1, "team_score": 0.1}
        return rising(episodes, seed)
    return measure


@pytest.mark.parametrize("falls", [False, True])
def test_a_crossing_counts_only_if_it_holds(falls):
    algo = FakeAlgo()
    measure = falling_after(algo, 60) if falls else rising_measure(algo)
    out = reproduce_runs.run_to_target(algo, measure, "newcomer_score", 0.5, 200, ARGS,
                                       "test", hold_episodes=40)
    first = next(p["episodes"] for p in out["curve"] if p["newcomer_score"] >= 0.5)
    assert out["crossed_at"] == first == 52               # evaluations at 4-episode steps
    assert out["episodes"] >= first + 40                  # trained on after it
    assert out["held"] is (not falls)
    assert out["episodes_to_target"] == (None if falls else first)
    assert out["capped"] is falls


@pytest.mark.parametrize("falls", [False, True])
def test_a_crossing_at_the_cap_is_held_for_the_whole_window_past_it(falls):
    """The cap (52 here) bounds where a crossing may come, not its hold: a crossing at
    the cap trains on ``hold_episodes`` past it, and counts only if it holds there."""
    algo = FakeAlgo()
    measure = falling_after(algo, 60) if falls else rising_measure(algo)
    out = reproduce_runs.run_to_target(algo, measure, "newcomer_score", 0.5, 52, ARGS,
                                       "test", hold_episodes=40)
    assert out["crossed_at"] == 52 and out["episodes"] >= 52 + 40
    assert out["held"] is (not falls)
    assert out["episodes_to_target"] == (None if falls else 52)


@pytest.mark.parametrize("mode, hide", [("few_shot_fine_tune", False),
                                        ("few_shot_fine_tune", True), ("few_shot", True)])
def test_a_fine_tuning_run_is_measured_past_its_phases_end(mode, hide):
    """With fine-tuning after the phase a run trains on to the phase's end + the hold,
    hidden embeddings or not (the phase itself can decay, and its end changes what trains
    and what the old agents see), and a score that falls before then counts as not
    reached. With "few_shot" the phase is the run: it stops at its crossing + the hold."""
    algo = FakeAlgo()
    algo.config = SimpleNamespace(hide_newcomer_embedding=hide, few_shot_episodes=100,
                                  adaptation_mode=mode)
    fine_tunes = mode == "few_shot_fine_tune"
    minimum = reproduce_runs.fine_tune_episodes(algo, 40)
    assert minimum == (140 if fine_tunes else 0)
    out = reproduce_runs.run_to_target(algo, falling_after(algo, 120), "newcomer_score", 0.5,
                                       200, ARGS, "test", hold_episodes=40,
                                       min_episodes=minimum)
    assert out["crossed_at"] == 52
    assert out["episodes"] >= (140 if fine_tunes else 92) and out["held"] is (not fine_tunes)


def test_the_references_stay_put_when_the_old_agents_inputs_change():
    """At the join the references are measured once; later the old agents act worse (here:
    two of them turn random, as a newcomer's trained embedding could make them). The score
    keeps the join's references, the drift shows the fall, and a measure without fixed
    references would have moved its normalizer with it."""
    size, newcomers = "3g3r", ["green_2", "red_2"]
    members = make_env("finding_home", **fh_config(size)).members
    algo = SimpleNamespace(learner_group=SimpleNamespace(_learner=SimpleNamespace(
        module=ScriptedModule(seed=EVAL_SEED))), dynamic_agents=SimpleNamespace(members=members))
    measure = Measure(algo, size, newcomers)
    fixed = measure.fix_references((20, EVAL_SEED))[reference_key(20, EVAL_SEED)]

    at_join = measure(20, EVAL_SEED)
    assert at_join["references"] == fixed
    assert at_join["old_agents_drift"] == 0.0            # same weights, same seeds
    assert at_join["newcomer_score"] == pytest.approx(1.0)  # scripted newcomers

    algo.learner_group._learner.module = ScriptedModule(["green_0", "red_0"], seed=EVAL_SEED)
    later = measure(20, EVAL_SEED)
    assert later["references"] == fixed                  # not moved by the old agents
    assert later["newcomer_returns"]["random"] < fixed["random"]
    assert later["old_agents_drift"] > 0.05
    assert later["newcomer_score"] == pytest.approx(
        (later["newcomer_returns"]["module"] - fixed["random"])
        / (fixed["scripted"] - fixed["random"]))
    moving = Measure(algo, size, newcomers)(20, EVAL_SEED)   # today's references, per point
    assert "references" not in moving and "old_agents_drift" not in moving
    assert moving["newcomer_returns"]["random"] != fixed["random"]


def test_the_report_counts_a_crossing_that_fell_as_capped_and_names_it():
    from test_reproduce_report import run

    from benchmarks.reproduction import reproduce_report as report

    held = {**run(300), "crossed_at": 300, "held": True}
    fell = {**run(None), "crossed_at": 250, "held": False}     # as run_to_target writes it
    summary = report.method_summary({0: held, 1: fell})
    assert summary["capped"] == {0: False, 1: True}
    assert summary["crossed_not_held"] == {1: 250}
    note = report.not_held_note({"few_shot": summary})
    assert "seed 1 (crossed at 250)" in note and "seed 0" not in note
    assert report.not_held_note({"few_shot": report.method_summary({0: held})}) is None


def test_join_settings_sweep_levers_per_method_or_for_all():
    items = ["few_shot_lr=3e-3", "few_shot:newcomer_embedding_bound=old_agents_range",
             "matd3_attention:few_shot_episodes=250", "maac:few_shot_lr=null"]
    assert reproduce_runs.join_settings("few_shot", items) == {
        "few_shot_lr": 3e-3, "newcomer_embedding_bound": "old_agents_range"}
    assert reproduce_runs.join_settings("matd3_attention", items) == {
        "few_shot_lr": 3e-3, "few_shot_episodes": 250}
    assert reproduce_runs.join_settings("maac", items) == {"few_shot_lr": None}
    assert reproduce_runs.join_settings("scratch", items) == {}       # it has no join
    for bad, needle in (("few_shot_lr", "use KEY=VALUE or METHOD:KEY=VALUE"),
                        ("fewshot:few_shot_lr=1", "method 'fewshot' is not one of"),
                        ("scratch:few_shot_lr=1", "scratch has no join"),
                        ("few_shot:lr=1", "'lr' is not a dynamic_agents setting")):
        with pytest.raises(ValueError, match=needle):
            reproduce_runs.parse_join_settings([bad])


def test_a_bad_join_setting_is_one_clear_error_before_any_run(capsys):
    from benchmarks.reproduction import reproduce

    with pytest.raises(SystemExit) as err:
        reproduce.main(["fig4a_3g3r", "--join-setting", "nope"])
    assert err.value.code == 2
    assert "--join-setting 'nope' is not allowed" in capsys.readouterr().err


def test_runs_with_other_join_settings_go_to_another_file(tmp_path):
    import json

    from benchmarks.reproduction import reproduce

    def args(join_setting, **kw):
        return SimpleNamespace(**{
            "seeds": [0], "eval_every": 50, "eval_episodes": 40, "confirm_episodes": 200,
            "num_envs": 4, "hold_episodes": 200, "join_setting": join_setting,
            "leave_min_episodes": 500, "checkpoint_minutes": 30, "pp_stages": [200],
            "roma_cap": 3000, "min_cap": 2000, "parallel": 1, **kw})

    path = tmp_path / "reproduction.json"
    settings = {"eval_every": 50, "eval_episodes": 40, "confirm_episodes": 200,
                "hold_episodes": 200}
    path.write_text(json.dumps({"settings": settings}))   # measured before issue 51
    with pytest.raises(SystemExit, match="another hold rule .before issue 51.*--out"):
        reproduce.Driver(args(None), path)
    path.write_text(json.dumps({"settings": {**settings, "hold_rule": "issue51",
                                             "hold_after_join": 1200}}))
    reproduce.Driver(args(None), path)                    # the same rules: continues
    with pytest.raises(SystemExit, match="holds runs measured with other settings"):
        reproduce.Driver(args(["few_shot:few_shot_lr=3e-3"]), path)
    with pytest.raises(SystemExit, match="holds runs measured with other settings"):
        reproduce.Driver(args(None, hold_after_join=600), path)    # another window


def test_the_references_see_the_old_agents_as_before_the_join():
    """references_at_join measures with the pre-join weights of every old module and puts
    the join's weights back afterwards, bitwise (a transfer re-initialises encoders)."""
    import torch

    class FakeModule(dict):
        def keys(self):
            return list(super().keys())

    lin = {m: torch.nn.Linear(2, 2) for m in ("green_0", "green_2")}
    module = FakeModule(lin)
    algo = SimpleNamespace(learner_group=SimpleNamespace(
        _learner=SimpleNamespace(module=module)))
    before = reproduce_runs.module_states(algo)
    with torch.no_grad():
        lin["green_0"].weight.add_(1.0)                  # the join's re-initialisation
    after = reproduce_runs.module_states(algo)
    seen = {}

    class FakeMeasure:
        def __init__(self, algo, size, newcomers):
            pass

        def fix_references(self, *runs):
            seen["w"] = lin["green_0"].weight.clone()
            return {"ok": True}

    args = SimpleNamespace(eval_episodes=1, confirm_episodes=1)
    original = reproduce_runs.Measure
    reproduce_runs.Measure = FakeMeasure
    try:
        assert reproduce_runs.references_at_join(algo, "3g3r", ["green_2"],
                                                 {"green_0": before["green_0"]}, args)
    finally:
        reproduce_runs.Measure = original
    assert torch.equal(seen["w"], before["green_0"]["weight"])     # measured pre-join
    assert torch.equal(lin["green_0"].weight, after["green_0"]["weight"])   # restored


# ---------------------------------------------------------------------------- issue 51
HOLD = {"hold_after_join": 1200, "hold_episodes": 200}


def scores_at(algo, scores: dict):
    """The newcomer score at the algorithm's episode: the value of the last key <= it."""
    def measure(episodes, seed):
        done = algo.dynamic_agents.episodes
        score = scores[max(k for k in scores if k <= done)]
        return {"newcomer_score": score, "team_score": score}
    return measure


def test_every_run_trains_to_1200_after_the_join_and_is_judged_over_the_window():
    """Crossing at 52 with the rule's window: the run goes on to 1200 (the old rule
    stopped at 52 + 200), and holds."""
    algo = FakeAlgo()
    out = reproduce_runs.run_to_target(algo, rising_measure(algo), "newcomer_score", 0.5,
                                       3000, ARGS, "test", **HOLD)
    assert out["crossed_at"] == out["episodes_to_target"] == 52 and out["held"]
    assert out["episodes"] >= 1200 and algo.dynamic_agents.episodes >= 1200
    assert out["curve"][-1]["episodes"] == out["episodes"] < 1200 + ARGS.eval_every
    assert out["hold_rule"] == "issue51" and out["hold_window"]["to"] == 1200
    assert out["min_after_crossing"] == pytest.approx(0.52)
    assert out["last_in_window"]["episodes"] == out["episodes"]


def test_a_dip_after_the_crossing_is_not_reached_though_the_final_measure_holds():
    """Crosses at 52, falls to 0.3 (< 0.9 x 0.5) between 600 and 700, recovers: the old
    rule (the final measure only, 200 after the crossing) counted 52; issue 51's does not,
    and says why."""
    algo = FakeAlgo()
    measure = scores_at(algo, {0: 0.0, 52: 1.0, 600: 0.3, 700: 1.0})
    out = reproduce_runs.run_to_target(algo, measure, "newcomer_score", 0.5, 3000, ARGS,
                                       "test", **HOLD)
    assert out["crossed_at"] == 52 and out["final"]["newcomer_score"] == 1.0
    assert not out["held"] and out["capped"] and out["episodes_to_target"] is None
    assert out["min_after_crossing"] == 0.3
    assert out["hold_failure"].startswith("point at 600 was 0.300 < 0.9 x target")
    assert out["episodes"] >= 1200


def test_a_late_crossing_trains_to_200_past_it():
    algo = FakeAlgo()
    measure = scores_at(algo, {0: 0.0, 1100: 1.0})
    out = reproduce_runs.run_to_target(algo, measure, "newcomer_score", 0.5, 3000, ARGS,
                                       "test", **HOLD)
    assert out["crossed_at"] == 1100 and out["held"]
    assert out["episodes"] >= 1300 and out["hold_window"]["to"] == 1300


def test_an_unreached_run_with_a_short_cap_still_trains_to_1200_and_crosses_only_by_it():
    algo = FakeAlgo()
    measure = scores_at(algo, {0: 0.0, 700: 1.0})
    out = reproduce_runs.run_to_target(algo, measure, "newcomer_score", 0.5, 600, ARGS,
                                       "test", **HOLD)
    assert out["episodes"] >= 1200
    assert out["crossed_at"] is None and out["capped"]
    assert not any("confirm" in p for p in out["curve"])     # nothing past the cap counts


@pytest.mark.parametrize("mode, phase, model, minimum", [
    ("few_shot", 3000, "RoMA", 1200),                 # Few-Shot included
    ("few_shot_fine_tune", 1000, "RoMA", 1200),       # phase end + 200 = 1200
    ("few_shot_fine_tune", 1500, "MAAC", 1700),       # a longer phase: its end + 200
    ("few_shot_fine_tune", 500, "MAAC", 1200),        # a tuned phase of 500: still 1200
    ("few_shot", 3000, None, 1200)])                  # scratch: 1200 from its start
def test_every_join_method_trains_to_at_least_1200(mode, phase, model, minimum):
    algo = FakeAlgo()
    algo.config = SimpleNamespace(adaptation_mode=mode, few_shot_episodes=phase)
    args = SimpleNamespace(min_episodes=0, **HOLD)
    assert reproduce_runs.join_min_episodes(algo, model, args) == minimum
    args.min_episodes = 2000                          # a study's diagnostic: longer
    assert reproduce_runs.join_min_episodes(algo, model, args) == max(2000, minimum)


def test_a_run_stopped_under_the_old_rule_is_neither_continued_nor_mixed(tmp_path):
    """The checkpoint name carries the rule and its window, and a stopped run's loop
    without the rule (saved by the code before issue 51) is refused."""
    args = SimpleNamespace(join_setting=None, **HOLD)
    key = reproduce_runs.join_run_key("few_shot", "3g3r", 0, 0.6, 3000, args)
    assert key.endswith("_hold-issue51-1200-200")
    assert key != reproduce_runs.join_run_key("few_shot", "3g3r", 0, 0.6, 3000,
                                              SimpleNamespace(join_setting=None,
                                                              hold_after_join=600,
                                                              hold_episodes=200))
    algo = FakeAlgo(40)
    old_loop = {"start": 0, "curve": [{"episodes": 0, "newcomer_score": 0.1}],
                "reached": None, "at_target": None, "train_seconds": 1.0, "seconds": 1.0,
                "next_eval": 50, "resumed_at": []}
    with pytest.raises(ValueError, match="saved under hold rule before issue 51"):
        reproduce_runs.run_to_target(algo, rising_measure(algo), "newcomer_score", 0.5,
                                     3000, ARGS, "test", loop=old_loop, **HOLD)
    out = reproduce_runs.run_to_target(algo, rising_measure(algo), "newcomer_score", 0.5,
                                       3000, ARGS, "test",
                                       loop={**old_loop, "hold_rule": "issue51"}, **HOLD)
    assert out["resumed_at_episodes"] == [40] and out["held"]


def test_a_probe_row_carries_the_hold_verdict_and_the_search_split():
    """join_probes' row takes run_to_target's verdict (one rule, `judge_hold`) and the
    same `search_split` as the reproduction's runs."""
    from benchmarks.lib.hold_rule import judge_hold
    from benchmarks.studies.join_probes import summarize

    curve = [{"episodes": e, "newcomer_score": s, "old_agents_drift": 0.0}
             for e, s in ((0, 0.1), (100, 0.9), (150, 0.3), (1200, 0.9))]
    curve[1]["confirm"] = {"newcomer_score": 0.9}
    final = {"newcomer_score": 0.9, "team_score": 1.0, "old_agents_drift": 0.0}
    verdict = judge_hold(curve, "newcomer_score", 0.6, final=final)
    run = {"curve": curve, "final": final, "target": 0.6, "cap": 1500, "episodes": 1200,
           "wall_seconds": 1.0, "code": None, **verdict,
           "events": [{"event": "join", "episode": 0},
                      {"event": "init_search", "episode": 100,
                       "chosen": {"green_2": "green_0"}}]}
    row = summarize(run)
    assert row["crossed_at"] == 100 and row["held"] is False and row["capped"] is True
    assert row["min_after_crossing"] == 0.3 and row["hold_rule"] == "issue51"
    assert row["hold_failure"].startswith("point at 150 was 0.300")
    assert (row["search_episodes"], row["learning_episodes"]) == (100, None)
    curve[2]["newcomer_score"] = 0.7                       # above 0.9 x 0.6: it holds
    row = summarize({**run, **judge_hold(curve, "newcomer_score", 0.6, final=final)})
    assert row["episodes_to_target"] == 100 and row["min_after_crossing"] == 0.7
    assert (row["search_episodes"], row["learning_episodes"]) == (100, 0)


def test_join_probes_adds_no_row_to_a_file_of_another_hold_rule(tmp_path, capsys):
    import json

    from benchmarks.studies import join_probes

    path = tmp_path / "transfer_sweep.json"
    path.write_text(json.dumps({"targets": {}, "runs": {"parallel/3g3r/10": {"seed": 10}}}))
    assert join_probes.other_rule_rows(path) == ["parallel/3g3r/10"]
    before = path.read_text()
    with pytest.raises(SystemExit) as err:
        join_probes.main(["--seeds", "10", "--out", str(path)])
    assert err.value.code == 2 and "another hold rule" in capsys.readouterr().err
    assert path.read_text() == before                       # not even its metadata
    path.write_text(json.dumps({"targets": {}, "runs": {
        "parallel/3g3r/10": {"seed": 10, "hold_rule": "issue51"}}}))
    assert join_probes.other_rule_rows(path) == []
    assert join_probes.other_rule_rows(tmp_path / "new.json") == []


def test_a_run_in_bfloat16_is_its_own_run_and_maac_has_no_dtype():
    """``--token-encoder-dtype``: a bfloat16 run never continues a float32 one's checkpoint
    (float32's key is the one runs had before the option), and MAAC, which has no token
    encoders, gets no dtype setting at all."""
    from benchmarks.lib.models import dtype_training

    def key(dtype):
        return reproduce_runs.join_run_key("few_shot", "3g3r", 0, 0.6, 3000, SimpleNamespace(
            join_setting=None, token_encoder_dtype=dtype, **HOLD))

    assert key("float32") == key(None)
    assert key("bfloat16") != key("float32") and key("bfloat16").endswith("_bfloat16")
    assert dtype_training("RoMA", "bfloat16") == {"token_encoder_dtype": "bfloat16"}
    assert dtype_training("MAAC", "bfloat16") == {}
    assert dtype_training("RoMA", None) == {}
