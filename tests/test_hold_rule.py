"""Issue 51's hold rule on hand-made curves (`benchmarks.lib.hold_rule.judge_hold`): a run
reaches its target at its first confirmed crossing only if every point from the crossing
to 1200 episodes after the join (or 200 after the crossing, whichever is later) is
>= 0.9 x the target and the last of them (and the final confirm-seed measure) is >= the
target."""

import pytest

from benchmarks.lib.hold_rule import (
    HOLD_RULE,
    first_confirmed_crossing,
    judge_hold,
    search_split,
    window_end,
)

TARGET = 0.8
KEY = "newcomer_score"


def curve(scores: dict, confirmed=(), unconfirmed=()):
    """Points every 50 episodes to the last one named in ``scores`` ({episodes: score};
    unnamed points carry the previous score). A point in ``confirmed`` was re-measured at
    its own score on the confirm seeds, one in ``unconfirmed`` at just below the target."""
    out, score = [], None
    for ep in range(0, max(scores) + 1, 50):
        score = scores.get(ep, score)
        point = {"episodes": ep, KEY: score}
        if ep in confirmed:
            point["confirm"] = {KEY: score}
        if ep in unconfirmed:
            point["confirm"] = {KEY: TARGET - 0.01}
        out.append(point)
    return out


def judge(points, final=None, **kw):
    return judge_hold(points, KEY, TARGET, final={KEY: final or 1.0}, **kw)


def test_a_dip_below_the_floor_after_the_crossing_does_not_reach():
    """Crosses at 100 and dips to 0.85 x target at 600 (the old rule, which looked only
    at the final measure, counted it at 100)."""
    points = curve({0: 0.2, 100: 1.0, 600: 0.85 * TARGET, 650: 1.0, 1200: 1.0},
                   confirmed=(100,))
    v = judge(points)
    assert v["crossed_at"] == 100 and not v["held"] and v["capped"]
    assert v["episodes_to_target"] is None
    assert v["min_after_crossing"] == pytest.approx(0.85 * TARGET)
    assert v["hold_failure"].startswith("point at 600 was 0.680 < 0.9 x target")
    # the same curve without the dip reaches at its crossing
    assert judge(curve({0: 0.2, 100: 1.0, 1200: 1.0}, confirmed=(100,)))["held"]


def test_above_the_floor_but_a_last_point_below_the_target_does_not_reach():
    points = curve({0: 0.2, 100: 1.0, 1150: 0.95 * TARGET}, confirmed=(100,))
    points.append({"episodes": 1200, KEY: 0.95 * TARGET})
    v = judge(points)
    assert not v["held"] and v["last_in_window"] == {"episodes": 1200, KEY: 0.95 * TARGET}
    assert v["hold_failure"].startswith("last point in the window, at 1200")
    points[-1][KEY] = TARGET                              # at the target: it holds
    assert judge(points)["held"]


def test_the_final_confirm_seed_measure_must_hold_the_target_too():
    points = curve({0: 0.2, 100: 1.0, 1200: 1.0}, confirmed=(100,))
    v = judge(points, final=TARGET - 0.05)
    assert not v["held"] and v["hold_failure"].startswith("final measure on the confirm")
    assert judge(points, final=TARGET)["held"]


def test_a_run_that_holds_reaches_at_its_crossing_with_its_lowest_point_after_it():
    points = curve({0: 0.1, 50: 0.5, 100: 0.9, 150: 1.1, 400: 0.75, 450: 1.2, 1200: 1.2},
                   confirmed=(100,))
    v = judge(points)
    assert v["held"] and not v["capped"] and v["hold_failure"] is None
    assert v["episodes_to_target"] == v["crossed_at"] == 100
    assert v["min_after_crossing"] == pytest.approx(0.75)   # 0.9375 x target: >= 0.9
    assert v["min_after_crossing_at"] == 400
    assert v["window_end"] == 1200 and v["hold_window"]["points"] == 23
    assert v["hold_rule"] == HOLD_RULE
    # the points before the crossing do not count
    assert v["min_after_crossing"] > points[1][KEY]


def test_a_crossing_at_1100_needs_its_points_up_to_1300():
    scores = {0: 0.1, 1100: 1.0, 1300: 1.0}
    assert window_end(1100) == 1300 and window_end(100) == 1200
    short = [p for p in curve(scores, confirmed=(1100,)) if p["episodes"] <= 1250]
    v = judge(short)
    assert not v["held"] and v["hold_failure"].startswith("the window is not complete")
    assert judge(curve(scores, confirmed=(1100,)))["held"]
    dip = curve({**scores, 1250: 0.5, 1300: 1.0}, confirmed=(1100,))   # past 1200: counts
    assert judge(dip)["hold_failure"].startswith("point at 1250")


def test_an_unconfirmed_crossing_does_not_count():
    """At 100 the evaluation seeds read the target, the confirm seeds did not; at 200
    nothing re-measured it: the first confirmed crossing is 300, and the window runs from
    there (the dip at 250 is before it)."""
    points = curve({0: 0.1, 100: 1.0, 150: 0.3, 200: 1.0, 250: 0.2, 300: 1.0, 1200: 1.0},
                   confirmed=(300,), unconfirmed=(100,))
    assert first_confirmed_crossing(points, KEY, TARGET) == 300
    v = judge(points)
    assert v["crossed_at"] == v["episodes_to_target"] == 300 and v["held"]
    none = curve({0: 0.1, 100: 1.0, 1200: 1.0}, unconfirmed=(100,))
    v = judge(none)
    assert v["crossed_at"] is None and not v["held"] and v["min_after_crossing"] is None


def test_a_crossing_after_the_cap_does_not_count_and_the_run_goes_on_to_1200():
    points = curve({0: 0.1, 700: 1.0, 1200: 1.0}, confirmed=(700,))
    assert judge(points, cap=600)["crossed_at"] is None
    assert judge(points, cap=700)["held"]
    assert window_end(None, cap=600) == 1200 and window_end(None, cap=3000) == 3000


def test_a_longer_run_is_judged_to_its_end():
    """A fine-tuning phase's end + 200 past 1200 (here 1700): its points count too."""
    points = curve({0: 0.1, 100: 1.0, 1500: 0.3, 1550: 1.0, 1700: 1.0}, confirmed=(100,))
    assert judge(points[:25])["held"]                     # to 1200 only
    v = judge(points, min_episodes=1700)
    assert v["window_end"] == 1700 and v["hold_failure"].startswith("point at 1500")


def test_the_floor_is_inclusive_and_scales_with_the_target():
    points = curve({0: 0.1, 100: 1.0, 500: 0.9 * TARGET, 550: 1.0, 1200: 1.0},
                   confirmed=(100,))
    assert judge(points)["held"]
    assert not judge(points, floor=0.95)["held"]


def test_episodes_to_target_split_into_search_and_learning():
    events = [{"event": "join", "episode": 0}, {"event": "join", "episode": 0},
              {"event": "init_search", "episode": 100}]
    assert search_split(events, 152) == {"search_episodes": 100, "learning_episodes": 52}
    assert search_split(events, 52) == {"search_episodes": 100, "learning_episodes": 0}
    assert search_split(events, None) == {"search_episodes": 100, "learning_episodes": None}
    shifted = [{"event": "join", "episode": 2000}, {"event": "init_search", "episode": 2050}]
    assert search_split(shifted, 152)["search_episodes"] == 50
    assert search_split([{"event": "join", "episode": 0}], 1200) == {
        "search_episodes": None, "learning_episodes": None}       # a baseline: no search
