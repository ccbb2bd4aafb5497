"""The reproduction's bookkeeping: caps, lower bounds, ratios and verdicts are functions of
the runs' JSON (benchmarks/reproduction/reproduce.py, reproduce_report.py), and each can come
out either way."""

from types import SimpleNamespace

import pytest

from benchmarks.reproduction import reproduce
from benchmarks.reproduction import reproduce_report as report


def run(episodes, cap=3000, final=0.8, team=1.0):
    """One run as reproduce_runs writes it; ``episodes=None``: capped before the target."""
    return {"episodes_to_target": episodes, "cap": cap, "key": "newcomer_score",
            "train_seconds_to_target": None if episodes is None else 10.0 * episodes,
            "train_seconds": 10.0 * cap, "final": {"newcomer_score": final,
                                                   "team_score": team}}


def join_table(size, runs_by_method, eval_every=50):
    return {size: {"methods": {m: report.method_summary(r)
                               for m, r in runs_by_method.items()},
                   "ratios": report.ratios(runs_by_method, "few_shot", eval_every)}}


ARGS = SimpleNamespace(eval_every=50, min_cap=2000)


def entry(name, size, roma_runs):
    return {"name": name, "runs": {size: roma_runs}}


def test_cap_is_ten_times_the_seeds_slowest_roma_method_on_whole_intervals():
    e = entry("fig4a_3g3r", "3g3r", {"few_shot": {"0": run(352)},
                                     "few_shot_fine_tune": {"0": run(952)}})
    assert reproduce.cap_for_others(e, "3g3r", 0, ARGS) == 9550   # 9520 -> next multiple of 50
    # a capped RoMA run counts with its cap
    e["runs"]["3g3r"]["few_shot"]["0"] = run(None, cap=3000)
    assert reproduce.cap_for_others(e, "3g3r", 0, ARGS) == 30000
    # never below --min-cap, also when RoMA is at the target from the start
    e["runs"]["3g3r"] = {"few_shot": {"0": run(0)}, "few_shot_fine_tune": {"0": run(0)}}
    assert reproduce.cap_for_others(e, "3g3r", 0, ARGS) == 2000
    # unknown while a RoMA run of that seed is missing
    assert reproduce.cap_for_others(e, "3g3r", 1, ARGS) is None


def test_a_capped_run_counts_with_its_cap_and_makes_the_median_a_lower_bound():
    s = report.method_summary({"0": run(4052, cap=9550), "1": run(None, cap=3550),
                               "2": run(5100, cap=9550)})
    assert s["episodes_to_target"] == {"0": 4052, "1": 3550, "2": 5100}
    assert s["capped"] == {"0": False, "1": True, "2": False}
    assert s["episodes_to_target_median"]["median"] == 4052
    assert s["median_is_lower_bound"]            # the capped 3550 could lift the median
    s = report.method_summary({"0": run(100), "1": run(200), "2": run(None, cap=9550)})
    assert not s["median_is_lower_bound"]        # a capped run above the median cannot


def test_ratios_per_seed_with_their_lower_bounds():
    r = report.ratios({"few_shot": {"0": run(100), "1": run(0), "2": run(None)},
                       "maac": {"0": run(700), "1": run(300), "2": run(400)}},
                      "few_shot", eval_every=50)["maac/few_shot"]
    assert r["per_seed"]["0"] == {"ratio": 7.0, "lower_bound": False}
    # at the target from the start: the evaluation interval stands in, a lower bound
    assert r["per_seed"]["1"] == {"ratio": 6.0, "lower_bound": True}
    # the base never reached its target, the method did: at most 400 / 3000
    assert r["per_seed"]["2"]["ratio"] == pytest.approx(400 / 3000)
    assert r["per_seed"]["2"]["upper_bound"]
    # the lower bound 6.0 is the median: the median is a lower bound, the upper bound
    # below it cannot lift it
    assert r["median"] == 6.0 and r["median_is_lower_bound"]
    assert not r["median_is_upper_bound"]


def test_a_ratio_is_an_upper_bound_where_only_the_base_was_capped_and_none_where_both():
    r = report.ratios({"few_shot": {"0": run(None), "1": run(552), "2": run(None)},
                       "matd3_attention": {"0": run(1200, cap=30000),
                                           "1": run(1400, cap=30000),
                                           "2": run(None, cap=30000)}},
                      "few_shot", eval_every=50)["matd3_attention/few_shot"]
    assert r["per_seed"]["2"]["ratio"] is None              # neither reached the target
    assert r["median"] == pytest.approx((0.4 + 1400 / 552) / 2)
    assert r["median_is_upper_bound"] and report._fmt_ratio(r).startswith("≤ ")
    far = report.ratios({"few_shot": {"0": run(None), "1": run(0), "2": run(100)},
                         "maac": {"0": run(500), "1": run(300), "2": run(200)}},
                        "few_shot", eval_every=50)["maac/few_shot"]
    # ≤ 0.17, ≥ 6.0, 2.0: bounds beyond the median cannot move it
    assert far["median"] == 2.0 and not far["median_is_upper_bound"]
    assert not far["median_is_lower_bound"]
    both = report.ratios({"few_shot": {"0": run(None), "1": run(0), "2": run(100)},
                          "maac": {"0": run(9000, cap=30000), "1": run(50), "2": run(200)}},
                         "few_shot", eval_every=50)["maac/few_shot"]
    # ≤ 3.0, ≥ 1.0, 2.0: either bound can move the median 2.0, so it is not known
    assert both["median"] is None and report._fmt_ratio(both) == "n/a"


def test_the_median_of_an_even_count_moves_with_either_middle_bound():
    assert report.median_can_move([0.4, 2.5], [False, False], [True, False]) == (False, True)
    assert report.median_can_move([0.4, 2.5], [False, True], [False, False]) == (True, False)
    assert report.median_can_move([1, 2, 9], [False, False, True],
                                  [True, False, False]) == (False, False)


@pytest.mark.parametrize("baseline_episodes,verdict", [
    ((70_000, 80_000, 90_000), "reproduced"),
    ((5_000, 6_000, 7_000), "partially"),
    ((900, 800, 1_400), "not_reproduced"),
])
def test_fig4a_verdict_follows_the_measured_ratio(baseline_episodes, verdict):
    fs = {str(s): run(1000) for s in range(3)}
    base = {str(s): run(e, cap=100_000) for s, e in enumerate(baseline_episodes)}
    t = join_table("3g3r", {"few_shot": fs, "matd3_attention": base, "maac": base})
    assert report.verdict_fig4a(t, "3g3r")[0] == verdict


def test_fig4a_is_not_reproduced_when_few_shot_misses_its_target():
    fs = {"0": run(None), "1": run(None), "2": run(300)}
    base = {str(s): run(None, cap=30_000) for s in range(3)}
    t = join_table("3g3r", {"few_shot": fs, "matd3_attention": base, "maac": base})
    assert report.verdict_fig4a(t, "3g3r")[0] == "not_reproduced"


def test_a_capped_baseline_cannot_make_fig4a_reproduced():
    fs = {str(s): run(100) for s in range(3)}
    capped = {str(s): run(None, cap=10_000) for s in range(3)}      # ≥ 100x, but capped
    t = join_table("3g3r", {"few_shot": fs, "matd3_attention": capped, "maac": capped})
    assert report.verdict_fig4a(t, "3g3r")[0] == "partially"


@pytest.mark.parametrize("no_embedding,no_heads,verdict", [
    ((None, None, None), (3000, 4000, 5000), "reproduced"),
    ((None, None, None), (300, 400, 500), "partially"),
    ((200, None, None), (3000, 4000, 5000), "partially"),
    ((200, 300, 400), (300, 400, 500), "not_reproduced"),
])
def test_fig6_verdict(no_embedding, no_heads, verdict):
    t = join_table("3g3r", {
        "few_shot": {str(s): run(e) for s, e in enumerate((900, 350, 950))},
        "no_embedding": {str(s): run(e, cap=9550) for s, e in enumerate(no_embedding)},
        "no_ensemble_heads": {str(s): run(e, cap=9550) for s, e in enumerate(no_heads)}})
    assert report.verdict_fig6(t)[0] == verdict


def table1(stages):
    """{stage: (RoMA's predators vs scratch prey, scratch predators vs RoMA's prey)},
    the same at every size."""
    cell = {str(st): {report.CROSS[0]: {"median": a}, report.CROSS[1]: {"median": b}}
            for st, (a, b) in stages.items()}
    return {size: cell for size in ("4v1", "5v1", "6v1")}


@pytest.mark.parametrize("stages, verdict", [
    ({200: (10.1, 0.05), 2000: (0.97, 0.31)}, "reproduced"),      # the paper's Table I
    ({200: (2.08, 0.33), 2000: (5.18, 0.56)}, "partially"),       # early margin, no closing
    ({200: (0.6, 0.4), 2000: (0.5, 0.4)}, "partially"),           # wins early, by < 2x
    ({200: (0.3, 0.5), 2000: (0.3, 0.3)}, "not_reproduced"),      # scratch wins early
])
def test_table1_verdict_needs_the_early_margin_and_the_gap_closing(stages, verdict):
    assert report.verdict_table1(table1(stages))[0] == verdict


def test_the_others_run_smallest_cap_first_and_a_seed_with_capped_roma_last(tmp_path,
                                                                           monkeypatch):
    """Fig. 5's baselines span sessions: the driver starts the run with the smallest cap
    first, so a seed whose Few-Shot was capped (cap 10x that cap) comes last."""
    few_shot = {"5g5r": {"0": run(500), "1": run(252)},
                "8g8r": {"0": run(None, cap=3000), "1": run(552)}}
    doc = {"targets": {s: {"join_target": 0.6} for s in ("0", "1")},
           "experiments": {"fig5": {"name": "fig5", "runs": {
               size: {"few_shot": runs} for size, runs in few_shot.items()}}}}
    path = tmp_path / "reproduction.json"
    path.write_text(reproduce.json.dumps(doc))
    args = SimpleNamespace(
        seeds=[0, 1], eval_every=50, eval_episodes=40, confirm_episodes=200, num_envs=4,
        hold_episodes=200, join_setting=None,
        leave_min_episodes=500, checkpoint_minutes=30, pp_stages=[200], roma_cap=3000,
        min_cap=2000, parallel=1)
    monkeypatch.setitem(reproduce.EXPERIMENTS, "fig5", {
        "kind": "join", "sizes": ["5g5r", "8g8r"], "roma": ["few_shot"],
        "others": ["matd3_attention"]})
    started = []
    monkeypatch.setattr(reproduce.Driver, "one", lambda self, job: started.append(job))
    reproduce.Driver(args, path).experiments(["fig5"])
    assert [(size, seed, cap) for _, size, _, seed, cap in started] == [
        ("5g5r", 1, 2550), ("5g5r", 0, 5000), ("8g8r", 1, 5550), ("8g8r", 0, 30000)]


def _fig4a_with_roma_runs(tmp_path, methods):
    """A results file whose 3g3r seed 0 has its RoMA runs (so the others can run), and the
    driver's arguments for it."""
    doc = {"targets": {"0": {"join_target": 0.6}},
           "experiments": {"fig4a_3g3r": {"name": "fig4a_3g3r", "runs": {
               "3g3r": {"few_shot": {"0": run(152)},
                        "few_shot_fine_tune": {"0": run(152)}}}}}}
    path = tmp_path / "reproduction.json"
    path.write_text(reproduce.json.dumps(doc))
    return path, SimpleNamespace(
        seeds=[0], eval_every=50, eval_episodes=40, confirm_episodes=200, num_envs=4,
        hold_episodes=200, join_setting=None, leave_min_episodes=500, checkpoint_minutes=30,
        pp_stages=[200], roma_cap=3000, min_cap=2000, parallel=1, methods=methods)


def test_methods_runs_only_the_named_methods_and_leaves_the_rest_to_run(tmp_path,
                                                                          monkeypatch):
    """``--methods``: the paper-faithful baseline and scratch run while the tuned one,
    whose sweep is incomplete, stays among the jobs still to run."""
    path, args = _fig4a_with_roma_runs(tmp_path, methods=["matd3_attention", "scratch"])
    started = []
    monkeypatch.setattr(reproduce.Driver, "one", lambda self, job: started.append(job))
    driver = reproduce.Driver(args, path)
    driver.experiments(["fig4a_3g3r"])
    assert sorted(job[2] for job in started) == ["matd3_attention", "scratch"]
    args.methods = None
    assert sorted(job[2] for job in driver.jobs("fig4a_3g3r", "others")) == [
        "maac", "maac_tuned", "matd3_attention", "matd3_attention_tuned", "scratch"]


def test_an_unknown_method_is_refused_with_the_allowed_ones(capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["fig4a_3g3r", "--methods", "matd3"])
    err = capsys.readouterr().err
    assert "--methods ['matd3'] unknown; allowed: " in err and "matd3_attention_tuned" in err


def with_reference(episodes, randoms, **kw):
    """A run whose curve holds the team return with random newcomers at each point."""
    r = run(episodes, **kw)
    r["curve"] = [{"episodes": 50 * i, "newcomer_returns": {"random": x}}
                  for i, x in enumerate(randoms)]
    return r


def test_old_agents_drift_is_the_largest_fall_of_the_random_newcomer_reference():
    assert report.old_agents_drift(with_reference(552, [-400, -390, -404])) == \
        pytest.approx(0.01)
    assert report.old_agents_drift(with_reference(None, [-400, -420, -560, -550])) == \
        pytest.approx(0.4)
    assert report.old_agents_drift(with_reference(552, [-400, -300])) == 0.0  # rose
    assert report.old_agents_drift(run(552)) is None                         # no curve


def test_drift_note_names_only_frozen_runs_whose_reference_fell():
    by_method = {"few_shot": {"0": with_reference(None, [-400, -560]),
                              "1": with_reference(552, [-400, -404])},
                 # a baseline's old agents train: their reference moves by design
                 "matd3_attention": {"0": with_reference(1000, [-400, -800])}}
    note = report.drift_note({m: report.method_summary(r) for m, r in by_method.items()})
    assert "Few-Shot seed 0 (−40%)" in note
    assert "seed 1" not in note and "MATD3" not in note
    assert report.drift_note(
        {"few_shot": report.method_summary({"1": by_method["few_shot"]["1"]})}) is None


def test_a_run_stopped_by_the_session_is_recorded_apart_and_still_to_run(tmp_path,
                                                                          monkeypatch):
    """A worker that saved itself on SIGTERM (exit 75) leaves its episodes so far in the
    experiment's ``stopped`` record (a fresh checkout loses the checkpoint), not in its
    runs: the next command runs it again, and a finished run clears the record."""
    doc = {"targets": {"0": {"join_target": 0.6}}, "command": "reproduce.py fig5",
           "experiments": {"fig5": {"name": "fig5", "runs": {
               "8g8r": {"few_shot": {"0": run(None, cap=3000)}}}}}}
    path = tmp_path / "reproduction.json"
    path.write_text(reproduce.json.dumps(doc))
    args = SimpleNamespace(
        seeds=[0], eval_every=50, eval_episodes=40, confirm_episodes=200, num_envs=4,
        hold_episodes=200, join_setting=None,
        leave_min_episodes=500, checkpoint_minutes=30, pp_stages=[200], roma_cap=3000,
        min_cap=2000, parallel=1)
    monkeypatch.setitem(reproduce.EXPERIMENTS, "fig5", {
        "kind": "join", "sizes": ["8g8r"], "roma": ["few_shot"],
        "others": ["matd3_attention"]})
    monkeypatch.setattr(reproduce, "INFLIGHT", tmp_path / "inflight")
    key = reproduce.stopped_run_key("join", "matd3_attention", "8g8r", 0, 0.6, 30000, args)
    (tmp_path / "inflight" / key).mkdir(parents=True)
    (tmp_path / "inflight" / key / "loop.json").write_text(reproduce.json.dumps({
        "done": 2100, "train_seconds": 2500.0, "seconds": 2900.0, "reached": None,
        "resumed_at": [], "curve": [{"episodes": 2100, "newcomer_score": 0.3}]}))

    def stopped(self, *a, **kw):
        raise reproduce.subprocess.CalledProcessError(reproduce.STOPPED_RC, "worker")

    monkeypatch.setattr(reproduce.Driver, "run", stopped)
    driver = reproduce.Driver(args, path)
    driver.experiments(["fig5"])
    saved = reproduce.json.loads(path.read_text())["experiments"]["fig5"]
    record = saved["stopped"]["8g8r"]["matd3_attention"]["0"]
    assert (record["episodes"], record["cap"], record["reached"]) == (2100, 30000, None)
    assert "0" not in saved["runs"]["8g8r"]["matd3_attention"]
    assert [j[2:] for j in driver.jobs("fig5", "others")] == [("matd3_attention", 0, 30000)]

    monkeypatch.setattr(reproduce.Driver, "run", lambda self, *a, **kw: run(2400, cap=30000))
    driver.experiments(["fig5"])
    saved = reproduce.json.loads(path.read_text())["experiments"]["fig5"]
    assert saved["runs"]["8g8r"]["matd3_attention"]["0"]["episodes_to_target"] == 2400
    assert saved["stopped"]["8g8r"]["matd3_attention"] == {}


def test_fig5_is_not_reproduced_where_the_baseline_reaches_what_few_shot_does_not():
    """At 8g8r Few-Shot capped on two seeds and MATD3 + Attention at its target on them:
    the median ratio is an upper bound, which cannot show RoMA faster."""
    def fig5(matd3_8g8r):
        return {"5g5r": join_table("5g5r", {"few_shot": {"0": run(500), "1": run(400)},
                                            "matd3_attention": {"0": run(1250),
                                                                "1": run(1000)}})["5g5r"],
                "8g8r": join_table("8g8r", {"few_shot": {"0": run(None), "1": run(552)},
                                            "matd3_attention": matd3_8g8r})["8g8r"]}

    verdict, why = report.verdict_fig5(fig5({"0": run(1200, cap=30000),
                                             "1": run(1400, cap=30000)}))
    assert verdict == "not_reproduced" and "8g8r ≤ 1.5x" in why
    # the baseline also capped on seed 0: seed 1 alone, 2.5x >= 2.5x at 5g5r
    assert report.verdict_fig5(fig5({"0": run(None, cap=30000),
                                     "1": run(1400, cap=30000)}))[0] == "reproduced"


def test_the_tables_name_the_runs_a_session_stopped():
    entry = {"stopped": {"8g8r": {"matd3_attention": {"0": {
        "episodes": 2100, "cap": 30000, "curve": [{"newcomer_score": 0.31},
                                                  {"newcomer_score": 0.12}]}}}}}
    note = report.stopped_note(entry, "8g8r")
    assert "MATD3 + Attention (transfer) seed 0 at episode 2100 of its cap 30000" in note
    assert "best newcomer score 0.31" in note and "lower bound set by the session" in note
    assert report.stopped_note(entry, "5g5r") is None


def test_fig5_needs_few_shot_at_its_target_on_half_of_the_seeds_at_every_size():
    fast_where_reached = {"few_shot": {"0": run(None), "1": run(None), "2": run(300)},
                          "matd3_attention": {s: run(3000, cap=30000) for s in "012"}}
    table = {"5g5r": join_table("5g5r", {"few_shot": {s: run(300) for s in "012"},
                                         "matd3_attention": {s: run(1000, cap=30000)
                                                             for s in "012"}})["5g5r"],
             "8g8r": join_table("8g8r", fast_where_reached)["8g8r"]}
    verdict, why = report.verdict_fig5(table)
    assert verdict == "not_reproduced" and "8g8r (1/3)" in why
    table["8g8r"] = join_table("8g8r", {**fast_where_reached, "few_shot": {
        "0": run(None), "1": run(300), "2": run(300)}})["8g8r"]
    assert report.verdict_fig5(table)[0] == "reproduced"


def test_fig4a_upper_bound_median_does_not_show_few_shot_faster():
    """Few-Shot capped on seed 0 where the baselines reached: the median (2.7x) can fall."""
    fs = {"0": run(None), "1": run(100)}
    base = {"0": run(1000, cap=30000), "1": run(500, cap=30000)}
    t = join_table("3g3r", {"few_shot": fs, "matd3_attention": base, "maac": base})
    assert t["3g3r"]["ratios"]["matd3_attention/few_shot"]["median_is_upper_bound"]
    assert report.verdict_fig4a(t, "3g3r")[0] == "not_reproduced"
    fs["0"] = run(200)
    t = join_table("3g3r", {"few_shot": fs, "matd3_attention": base, "maac": base})
    assert report.verdict_fig4a(t, "3g3r")[0] == "partially"


def leave(roma_episodes, scratch_episodes, finals=(1.0, 1.0, 1.0)):
    runs = {"roma": {str(s): {**run(e), "target": 0.9, "final": {
                "newcomer_score": 0.0, "team_score": f}}
                     for s, (e, f) in enumerate(zip(roma_episodes, finals, strict=True))},
            "scratch": {str(s): run(e, cap=3000) for s, e in enumerate(scratch_episodes)}}
    return join_table("2g1r", runs), runs


@pytest.mark.parametrize("roma,finals,verdict", [
    ((0, 0, 0), (1.0, 1.0, 1.0), "reproduced"),          # at the first evaluation, holds
    ((0, 0, 0), (1.0, 0.8, 1.0), "partially"),           # seed 1 falls below its target
    ((0, 50, 0), (1.0, 1.0, 1.0), "partially"),          # faster, not at the first point
    ((0, None, 0), (1.0, 1.0, 1.0), "not_reproduced"),   # capped on a seed
])
def test_fig4b_verdict(roma, finals, verdict):
    table, runs = leave(roma, (800, 900, 1000), finals)
    assert report.verdict_fig4b(table, runs)[0] == verdict


@pytest.mark.parametrize("recovered,verdict", [
    ({"policy": 0.95, "value": 0.9}, "reproduced"),
    ({"policy": 0.8, "value": 0.1}, "partially"),
    ({"policy": 0.33, "value": 0.0}, "not_reproduced"),
])
def test_fig7_verdict_follows_how_often_a_block_tells_the_teams_apart(recovered, verdict):
    sel = {"match_fraction": {"policy": 0.5, "value": 0.5},
           "type_recovered_fraction": recovered,
           "old_agents_separate_fraction": {"policy": 1.0, "value": 1.0},
           "newcomers": 18, "runs": 6}
    v, why = report.verdict_fig7(sel)
    assert v == verdict and "of 18 newcomers" in why


def test_issue30_join_targets_each_can_fail():
    """Few-Shot at 100 episodes on every seed, 20x faster than both tuned baselines, drift
    0.02: every target met; then each check fails on its own."""
    def curve(drift):                 # the random-newcomer reference falls by ``drift``
        return [{"newcomer_returns": {"random": -100.0}},
                {"newcomer_returns": {"random": -100.0 * (1 + drift)}}]

    def table(fs_eps=(100, 100, 100), drift=0.02, base_eps=2000, base_capped=False):
        fs = {str(s): {**run(e), "curve": curve(drift)} for s, e in enumerate(fs_eps)}
        base = {str(s): run(None if base_capped else base_eps, cap=2000) for s in range(3)}
        return join_table("8g8r", {"few_shot": fs, "matd3_attention_tuned": base,
                                   "maac_tuned": base})["8g8r"]

    ok = report.join_targets(table())
    assert ok["all_met"] and ok["median_episodes"]["moonshot_met"]
    assert ok["ratio_to_maac_tuned"]["value"] == 20.0
    assert ok["old_agents_drift"]["value"] == pytest.approx(0.02)
    slow = report.join_targets(table(fs_eps=(200, 200, 100)))
    assert not slow["median_episodes"]["met"] and not slow["all_met"]
    capped = report.join_targets(table(fs_eps=(None, 100, 100)))
    assert capped["reached_on_every_seed"] == {"met": False, "value": "2/3"}
    drifted = report.join_targets(table(drift=0.15))
    assert not drifted["old_agents_drift"]["met"] and drifted["median_episodes"]["met"]
    close = report.join_targets(table(base_eps=400))           # 4x: short of 5x
    assert not close["ratio_to_matd3_attention_tuned"]["met"]
    # the baselines capped at 2000 where Few-Shot reached: ≥ 20x, a lower bound, met
    bound = report.join_targets(table(base_capped=True))
    assert bound["ratio_to_maac_tuned"]["met"]
    # a tuned baseline with no runs at this size is a target not met, not one skipped
    t = table()
    del t["methods"]["maac_tuned"]
    missing = report.join_targets(t)
    assert missing["ratio_to_maac_tuned"] == {"met": False, "value": None, "text": "not run"}
    assert not missing["all_met"]


def test_another_results_file_keeps_its_plots_apart_from_the_reproductions(tmp_path):
    assert report.plots_dir(tmp_path / "reproduction.json") == tmp_path
    assert report.plots_dir(tmp_path / "reproduction_rerun.json") == \
        tmp_path / "reproduction_rerun"


def test_the_markdown_gives_per_seed_ratios_and_each_issue30_target_met_or_not():
    def curve(drift):
        return [{"newcomer_returns": {"random": -100.0}},
                {"newcomer_returns": {"random": -100.0 * (1 + drift)}}]
    fs = {str(s): {**run(e), "curve": curve(0.02)} for s, e in enumerate((200, 100, 100))}
    base = {"0": run(400, cap=2000), "1": run(None, cap=2000), "2": run(2000, cap=2000)}
    table = join_table("8g8r", {"few_shot": fs, "matd3_attention_tuned": base})
    entry = {"name": "fig5", "spec": {"kind": "join", "roma": ["few_shot"]},
             "results": table, "join_targets": {"8g8r": report.join_targets(table["8g8r"])}}
    md = report.markdown({"experiments": {"fig5": entry}})
    assert "| 2.0 / ≥ 20.0 / 20.0 | — / — / — |" in md   # base capped on seed 1; no curve
    assert "| — | 0.02 / 0.02 / 0.02 |" in md                          # Few-Shot's own row
    line = next(ln for ln in md.splitlines() if ln.startswith("Issue 30's targets at 8g8r"))
    assert "median 100 episodes (≤ 150 met; ≤ 100 met)" in line
    assert "MATD3 + Attention (tuned transfer) / Few-Shot ≥ 20.0x (≥ 5× met)" in line
    assert "MAAC (tuned transfer) / Few-Shot not run (≥ 5× **not met**)" in line
    assert not line.endswith("All met.")


def test_old_agents_drift_is_the_recorded_one_against_the_references_fixed_before_the_join():
    """A transfer that re-initialises the encoders at the join falls at its first point:
    the recorded drift (against the old agents before the join) shows it, and a run
    without old agents has none."""
    def point(random, drift):
        return {"newcomer_returns": {"random": random}, "old_agents_drift": drift}
    transfer = {"curve": [point(-250.0, 1.6), point(-110.0, 0.15), point(-96.0, 0.01)],
                "final": {"old_agents_drift": 0.02}}
    assert report.old_agents_drift(transfer) == pytest.approx(1.6)
    scratch = {"curve": [{"newcomer_returns": {"random": -270.0}},
                         {"newcomer_returns": {"random": -400.0}}], "references": None}
    assert report.old_agents_drift(scratch) is None
    legacy = {"curve": [{"newcomer_returns": {"random": -100.0}},     # before fixed references
                        {"newcomer_returns": {"random": -141.0}}]}
    assert report.old_agents_drift(legacy) == pytest.approx(0.41)


def test_a_stop_saves_the_running_run_and_starts_no_more(tmp_path, monkeypatch):
    """SIGTERM to the driver (`Driver.stop`): the running worker gets the stop and exits as
    saved, it goes into the ``stopped`` record, and no other run starts."""
    import subprocess
    import sys
    import threading
    import time

    from benchmarks.lib import workers

    path, args = _fig4a_with_roma_runs(tmp_path, methods=None)
    ready = tmp_path / "ready"
    worker = (f"import signal, sys, time; signal.signal(signal.SIGTERM, lambda *a: "
              f"sys.exit({reproduce.STOPPED_RC})); open({str(ready)!r}, 'w').close(); "
              "time.sleep(60)")
    monkeypatch.setattr(workers, "module_command", lambda *a: [sys.executable, "-c", worker])
    started, stopped = [], []
    monkeypatch.setattr(reproduce, "run_worker", lambda module, prefix, name, *a: (
        started.append(name), workers.run_module("unused")))
    monkeypatch.setattr(reproduce.Driver, "record_stopped",
                        lambda self, entry, size, method, seed, cap, key: stopped.append(method))
    driver = reproduce.Driver(args, path)
    thread = threading.Thread(target=driver.experiments, args=(["fig4a_3g3r"],))
    thread.start()
    deadline = time.monotonic() + 120
    while not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ready.exists(), "the worker never started"
    driver.stop()
    thread.join(120)
    assert not thread.is_alive()
    assert len(started) == 1 and stopped == [started[0].split(":")[1]]
    assert "stopped" not in reproduce.json.loads(path.read_text())["experiments"][
        "fig4a_3g3r"]["runs"]["3g3r"]
    assert not workers._RUNNING
    # a worker killed before it could save does not stop the driver with a traceback
    monkeypatch.setattr(workers, "module_command",
                        lambda *a: [sys.executable, "-c", "import sys; sys.exit(-15 % 256)"])
    driver.one(("fig4a_3g3r", "3g3r", "scratch", 0, 2000))   # stopping: nothing starts
    assert len(started) == 1
    with pytest.raises(subprocess.CalledProcessError):
        workers.run_module("unused")


def test_a_stopped_tuned_runs_record_is_read_where_its_worker_saved_it(tmp_path, monkeypatch):
    """A tuned baseline's checkpoint name carries its settings' hash (`join_run_key`); the
    driver's stop record reads it there, or a stopped tuned run would leave no record."""
    from benchmarks.reproduction import reproduce_runs

    path, args = _fig4a_with_roma_runs(tmp_path, methods=None)
    monkeypatch.setattr(reproduce, "INFLIGHT", tmp_path / "inflight")
    key = reproduce_runs.join_run_key("maac_tuned", "3g3r", 0, 0.6, 2000, args)
    assert key != reproduce.run_key("join", "maac_tuned", "3g3r", 0, 0.6, 2000)
    (tmp_path / "inflight" / key).mkdir(parents=True)
    (tmp_path / "inflight" / key / "loop.json").write_text(reproduce.json.dumps(
        {"done": 352, "train_seconds": 1.0, "seconds": 2.0, "curve": [], "reached": None,
         "resumed_at": []}))
    driver = reproduce.Driver(args, path)
    driver.record_stopped(driver.doc["experiments"]["fig4a_3g3r"], "3g3r", "maac_tuned", 0,
                          2000, reproduce.stopped_run_key("join", "maac_tuned", "3g3r", 0,
                                                          0.6, 2000, args))
    saved = reproduce.json.loads(path.read_text())["experiments"]["fig4a_3g3r"]["stopped"]
    assert saved["3g3r"]["maac_tuned"]["0"]["episodes"] == 352


def judged(episodes, low, why=None, search=None, target=0.8, **kw):
    """A run as issue 51's rule writes it (`hold_rule.judge_hold`, `search_split`)."""
    r = run(episodes, **kw)
    r.update(hold_rule="issue51", target=target, min_after_crossing=low,
             crossed_at=episodes if why is None else 300, held=why is None,
             hold_failure=why)
    if search is not None:
        r.update(search_episodes=search,
                 learning_episodes=None if episodes is None else episodes - search)
    return r


def test_the_tables_show_the_lowest_point_after_the_crossing_and_search_plus_learning():
    why = "point at 600 was 0.400 < 0.9 x target (0.720)"
    fs = {"0": judged(152, 0.88, search=100), "1": judged(None, 0.4, why, search=100),
          "2": judged(252, 0.96, search=100)}
    base = {"0": judged(1200, 0.8, cap=2000), "1": judged(None, None, cap=2000),
            "2": judged(1400, 0.76, cap=2000)}
    base["1"]["crossed_at"] = None
    table = join_table("3g3r", {"few_shot": fs, "matd3_attention": base})
    entry = {"name": "fig4a_3g3r", "spec": {"kind": "join", "roma": ["few_shot"]},
             "results": table}
    md = report.markdown({"experiments": {"fig4a_3g3r": entry}})
    header = next(ln for ln in md.splitlines() if ln.startswith("| method |"))
    assert ("| episodes to target | median | min after crossing (× target) per seed | "
            "search + learning episodes per seed | training s") in header
    row = next(ln for ln in md.splitlines() if ln.startswith("| Few-Shot |"))
    assert "| 152 / ≥ 3000 / 252 | 252 | 1.10 / 0.50 / 1.20 | 100 + 52 / 100 + — / " \
           "100 + 152 |" in row
    row = next(ln for ln in md.splitlines() if ln.startswith("| MATD3 + Attention"))
    assert "| 1.00 / — / 0.95 | — / — / — |" in row         # no search; seed 1 never crossed
    lines = md.splitlines()
    rows = lines[lines.index(header):]
    assert all(ln.count("|") == header.count("|") for ln in rows if ln.startswith("|"))
    note = report.not_held_note(table["3g3r"]["methods"])
    assert "did not hold it over the window" in note
    assert f"Few-Shot seed 1 (crossed at 300; {why})" in note
    assert "fell below it by the run's final measure" not in note   # no old-rule run


def test_older_runs_keep_their_tables_and_notes():
    """Runs from before issue 51 (no ``hold_rule``): no new columns, no new keys in the
    summary, the old note."""
    fs = {"0": run(152), "1": {**run(None), "crossed_at": 250, "held": False}}
    table = join_table("3g3r", {"few_shot": fs})
    summary = table["3g3r"]["methods"]["few_shot"]
    assert not {"min_after_crossing", "search_episodes", "hold_failure"} & set(summary)
    entry = {"name": "fig4a_3g3r", "spec": {"kind": "join", "roma": ["few_shot"]},
             "results": table}
    md = report.markdown({"experiments": {"fig4a_3g3r": entry}})
    assert "| method | episodes to target | median | training s to target (median) |" in md
    assert "min after crossing" not in md and "search + learning" not in md
    assert report.not_held_note(table["3g3r"]["methods"]) == (
        "Crossed the target (confirmed) and fell below it by the run's final measure, so "
        "counted as not reached (capped): Few-Shot seed 1 (crossed at 250).")
