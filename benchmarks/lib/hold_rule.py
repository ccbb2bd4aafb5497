"""Issue 51's hold rule (docs/reproduction.md rule 3), one pure function for every method.

A run reaches its target at its **first confirmed crossing** (the first evaluation point
at or above the target whose re-measure on the confirm seeds is too, at or before the
cap) only if, over the **window** from the crossing to ``after_join`` episodes after the
join or ``after_crossing`` after the crossing, whichever is later (and to the run's end
where it must train longer, ``min_episodes``):

* every evaluation point is >= ``floor`` x the target, and
* the last point is >= the target: the window's last evaluation point and, where given,
  the final measure on the confirm seeds at the same weights (both: the stricter reading).

`window_end` is also where a run may stop (`reproduce_runs.run_to_target`), so the run
trains exactly over the window it is judged on. Scratch has no join: its window counts
from its start; the leave's from the leave. Nothing here trains or measures: the
functions read a recorded curve (``{"episodes", key, "confirm": {key}}`` points).
"""

from __future__ import annotations

#: The version tag each judged run records (``"hold_rule"``); files and run checkpoints
#: name it, so that no run or file is judged by a mix of rules.
HOLD_RULE = "issue51"
AFTER_JOIN = 1200       # every run is measured to at least this many episodes after the join
AFTER_CROSSING = 200    # ... and to this many after a later crossing
FLOOR = 0.9             # every point in the window >= FLOOR x the target


def first_confirmed_crossing(curve, key: str, target: float, cap: int | None = None):
    """The episodes of the first point at or above ``target`` whose confirm-seed re-measure
    (``point["confirm"][key]``) is too, at or before ``cap``; None without one."""
    for point in curve:
        if cap is not None and point["episodes"] > cap:
            return None
        confirm = point.get("confirm")
        if point[key] >= target and confirm is not None and confirm[key] >= target:
            return point["episodes"]
    return None


def window_end(crossed_at: int | None, *, start: int = 0, after_join: int = AFTER_JOIN,
               after_crossing: int = AFTER_CROSSING, min_episodes: int = 0,
               cap: int | None = None) -> int:
    """Where the window ends (and the run may stop; the first evaluation at or after it):
    ``after_join`` past ``start`` (the join), ``after_crossing`` past the crossing, or the
    run's ``min_episodes``, whichever is latest. Without a crossing: the cap (the run may
    still cross up to it), and never before ``start + after_join``."""
    after = (cap or 0) if crossed_at is None else crossed_at + after_crossing
    return max(start + after_join, min_episodes, after)


def judge_hold(curve, key: str, target: float, *, final: dict | None = None,
               start: int = 0, after_join: int = AFTER_JOIN,
               after_crossing: int = AFTER_CROSSING, floor: float = FLOOR,
               min_episodes: int = 0, cap: int | None = None) -> dict:
    """Issue 51's verdict on one run's ``curve`` (its evaluation points in order; episodes
    since ``start``'s reference, the join): ``crossed_at`` (the first confirmed crossing),
    ``held``, ``episodes_to_target`` (the crossing if held, else None), ``capped``,
    ``min_after_crossing`` (the lowest point in the window, the crossing's included),
    ``last_in_window``, ``window_end``, ``hold_window`` (the window and its constants),
    ``hold_failure`` (why it did not hold; None if it did) and ``hold_rule``.
    ``final``: the measure on the confirm seeds at the last point's weights (its ``key``
    must be >= the target too). A curve that stops short of the window's end does not
    hold ("the window is not complete")."""
    crossed = first_confirmed_crossing(curve, key, target, cap)
    end = window_end(crossed, start=start, after_join=after_join,
                     after_crossing=after_crossing, min_episodes=min_episodes, cap=cap)
    out = {"hold_rule": HOLD_RULE, "crossed_at": crossed, "held": False,
           "episodes_to_target": None, "capped": True, "min_after_crossing": None,
           "last_in_window": None, "window_end": end,
           "hold_window": {"from": crossed, "to": end, "start": start,
                           "after_join": after_join, "after_crossing": after_crossing,
                           "floor": floor, "floor_score": floor * target,
                           "min_episodes": min_episodes, "points": 0,
                           "last_point_and_final": "both >= target"},
           "hold_failure": None}
    if crossed is None:
        out["hold_failure"] = "no confirmed crossing" + (f" by the cap ({cap})"
                                                         if cap is not None else "")
        return out
    window = []
    for point in curve:
        if point["episodes"] < crossed:
            continue
        window.append(point)
        if point["episodes"] >= end:
            break
    low = min(window, key=lambda p: p[key])
    last = window[-1]
    out.update(min_after_crossing=low[key], min_after_crossing_at=low["episodes"],
               last_in_window={"episodes": last["episodes"], key: last[key]})
    out["hold_window"]["points"] = len(window)
    failure = None
    below = next((p for p in window if p[key] < floor * target), None)
    if below is not None:
        failure = (f"point at {below['episodes']} was {below[key]:.3f} < {floor:g} x target "
                   f"({floor * target:.3f})")
    elif last["episodes"] < end:
        failure = (f"the window is not complete: its last point is at {last['episodes']}, "
                   f"its end at {end}")
    elif last[key] < target:
        failure = (f"last point in the window, at {last['episodes']}, was {last[key]:.3f} "
                   f"< target ({target:.3f})")
    elif final is not None and final[key] < target:
        failure = (f"final measure on the confirm seeds, at {last['episodes']}, was "
                   f"{final[key]:.3f} < target ({target:.3f})")
    out["hold_failure"] = failure
    if failure is None:
        out.update(held=True, episodes_to_target=crossed, capped=False)
    return out


def search_split(events, episodes_to_target: int | None, start: int = 0) -> dict:
    """A RoMA join run's episodes to target split into its start search's episodes (from
    the join to the episode where the search decided: the roster's first ``init_search``
    event) and the learning after it (episodes to target − search; 0 where the run
    reached before its search decided; None where it did not reach). Both None for a run
    without a start search (the baselines, scratch). ``start``: the join's episode where
    the events carry no ``join`` event."""
    search = next((e for e in events or () if e.get("event") == "init_search"), None)
    if search is None:
        return {"search_episodes": None, "learning_episodes": None}
    join = next((e["episode"] for e in events if e.get("event") == "join"), start)
    searched = search["episode"] - join
    return {"search_episodes": searched,
            "learning_episodes": None if episodes_to_target is None
            else max(0, episodes_to_target - searched)}
