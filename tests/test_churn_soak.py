"""The churn soak's short version (issue 13, part 4; the 1000-episode run is
`benchmarks/churn_soak.py`): 100 episodes on 2 remote env runners, random joins and
leaves through the Python API, schedule entries, dropout 0.2, overlapping few-shot
phases; every iteration's invariants hold."""

import json

from benchmarks import churn_soak


def test_short_churn_soak_keeps_every_invariant(ray_session, tmp_path):
    # Busier churn than the 1000-episode run, so that 100 episodes see every kind of event:
    # joins inside running few-shot phases, module removals, slots rejoining anew.
    out = churn_soak.main(["--episodes", "100", "--small-network", "--batch-size", "64",
                           "--join-prob", "0.5", "--leave-prob", "0.4", "--remove-after", "8",
                           "--arrival-prob", "0.1",
                           "--out", str(tmp_path / "soak.json")], init_ray_here=False)
    assert out["violations"] == []
    c = out["counts"]
    assert out["rows"][-1]["episodes"] >= 100
    assert c["joins"] >= 3 and c["leaves"] >= 3
    assert c["schedule_changes"] == 3                 # 2 joins and red_0's leave
    assert c["dropouts"] > 0
    assert c["few_shot_phases"] >= 3 and c["overlapping_joins"] >= 1
    assert c["modules_removed"] >= 1
    assert c["env_started_joins"] >= 1 and c["frozen_checks"] >= 3
    sizes = {r["num_agents"] for r in out["rows"]}
    assert len(sizes) >= 3                            # the roster really changed
    assert all(r["runner_rss_mb"] and len(r["runner_rss_mb"]) == 2 for r in out["rows"])
    saved = json.loads((tmp_path / "soak.json").read_text())
    assert saved["memory"]["per_100_episodes"] and (tmp_path / "soak.png").stat().st_size
