"""The start search's books when agents leave or modules go (found by the churn soak: a
newcomer's module removed during its search made the next option a KeyError)."""

from rllib_roma.algorithms.roma.roster.start_search import MEAN, StartSearch


def _search():
    s = StartSearch(["green_0", "red_0"], episodes_per_option=2)
    s.add_agents(["green_1", "red_1"], mean_of=["green_0", "red_0"])
    return s


def test_a_leaving_current_agent_keeps_its_best_option_so_far_and_the_next_one_starts():
    s = _search()
    s.record({"green_1": 1.0})
    s.record({"green_1": 1.0})
    assert s.step() == [("green_1", "green_0")]           # now wears green_0's copy
    s.record({"green_1": 5.0})
    assert s.leave("green_1") == [("green_1", "green_0")]  # best so far: 5 > 1
    assert s.current == ("red_1", MEAN) and s.chosen["green_1"] == "green_0"


def test_a_leaving_waiting_agent_keeps_its_start():
    s = _search()
    assert s.leave("red_1") == []
    assert s.undecided() == ["green_1"] and s.chosen["red_1"] == MEAN


def test_a_removed_module_is_no_option_and_no_part_of_a_mean():
    s = _search()
    s.record({"green_1": 1.0})
    s.record({"green_1": 1.0})
    assert s.step() == [("green_1", "green_0")]
    # green_0's module goes while green_1 wears its copy: green_1 moves on to red_0.
    assert s.forget("green_0") == [("green_1", "red_0")]
    assert s.options == [MEAN, "red_0"]
    assert all("green_0" not in refs for refs in s.mean_of.values())
    assert "green_0" not in s.returns["green_1"]
    # A searched agent's own module going ends its search.
    assert s.forget("green_1") == [("green_1", MEAN)] and s.current == ("red_1", MEAN)
