"""The docs show each experiment from the newest results file where it is complete."""

import pytest

from benchmarks.reproduction.current import current


def _doc(**status):
    return {"experiments": {name: {"status": s, "verdict": f"v-{s}"}
                            for name, s in status.items()}}


def test_a_complete_rerun_supersedes_and_an_incomplete_one_does_not():
    old = _doc(fig4a_3g3r="complete", fig5="complete", table1="complete")
    rerun = _doc(fig4a_3g3r="complete", fig5="incomplete: 17/48 runs", fig7="complete")
    out = current({"reproduction.json": old, "reproduction_rerun.json": rerun})["experiments"]
    assert out["fig4a_3g3r"]["source"] == "reproduction_rerun.json"
    assert out["fig5"]["source"] == "reproduction.json"
    assert out["fig5"]["status"] == "complete"
    assert out["table1"]["source"] == "reproduction.json"
    # an experiment that only the rerun has is shown from it, after the old file's order
    assert out["fig7"]["source"] == "reproduction_rerun.json"
    assert list(out) == ["fig4a_3g3r", "fig5", "table1", "fig7"]
    # the inputs are not changed
    assert "source" not in rerun["experiments"]["fig4a_3g3r"]


def test_an_experiment_complete_nowhere_comes_from_the_newest_file():
    out = current({"reproduction.json": _doc(fig5="incomplete: 3/24 runs"),
                   "reproduction_rerun.json": _doc(fig5="incomplete: 17/48 runs")})
    assert out["experiments"]["fig5"]["source"] == "reproduction_rerun.json"


def test_an_unknown_file_is_refused_by_name():
    with pytest.raises(ValueError, match="probe.json"):
        current({"reproduction.json": _doc(fig5="complete"), "probe.json": _doc()})
