"""The normalized score maps the recorded anchors to 0 and 1, and rejects bad input."""

import pytest

from rllib_roma.anchors import anchor_returns, load_anchors, normalized_score


def test_anchors_map_to_zero_and_one():
    for env, setting, team in [("finding_home", "2g2r", None), ("finding_home", "8g8r", None),
                               ("predator_prey", "3v1", "predator"),
                               ("predator_prey", "6v1", "prey")]:
        r_random, r_scripted = anchor_returns(env, setting, team)
        assert r_scripted > r_random
        assert normalized_score(env, setting, r_random, team) == pytest.approx(0.0)
        assert normalized_score(env, setting, r_scripted, team) == pytest.approx(1.0)
    assert load_anchors()["results"]["finding_home"]["2g2r"]["scripted"]["n"] >= 100


@pytest.mark.parametrize("args,needle", [
    (("finding_hom", "2g2r", 0.0), "finding_hom"),
    (("finding_home", "5g5r", 0.0), "5g5r"),
    (("predator_prey", "3v1", 0.0, "wolf"), "wolf"),
    (("finding_home", "2g2r", float("nan")), "nan"),
])
def test_bad_arguments(args, needle):
    with pytest.raises(ValueError, match=needle):
        normalized_score(*args)
