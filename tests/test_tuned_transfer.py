"""The tuned baselines take the levers the sweep on the tuning seeds picked, by the sweep's
one rule, and only from a complete sweep (benchmarks/reproduction/tuned_transfer.py)."""

import json

import pytest

from benchmarks.reproduction import reproduce_runs
from benchmarks.reproduction.tuned_transfer import tuned_transfer
from benchmarks.studies.join_probes import (
    SWEEP,
    VARIANTS,
    finalists,
    missing_sweep_runs,
    pick_over_sizes,
)


def sweep_file(tmp_path, episodes_of, skip=(), scale_of=None, final_of=None):
    """A transfer_sweep.json with every sweep variant on seeds 10 and 11 at 3g3r, and each
    method's finalists at 8g8r; ``episodes_of(variant, seed)``: its episodes to target at
    3g3r (None: not reached at 1500), ``scale_of``: at 8g8r (default: the same);
    ``final_of(variant, seed)``: its final newcomer score (default 0.0)."""
    def row(variant, size, seed, episodes):
        return {"variant": variant, "method": VARIANTS[variant][0], "size": size,
                "seed": seed, "settings": VARIANTS[variant][1],
                "episodes_to_target": episodes, "cap": 1500, "max_old_agents_drift": 0.5,
                "final_newcomer_score": final_of(variant, seed) if final_of else 0.0}

    runs = {f"{v}/3g3r/{s}": row(v, "3g3r", s, episodes_of(v, s))
            for v in SWEEP for s in (10, 11) if (v, s) not in skip}
    doc = {"targets": {}, "runs": runs}
    for method in ("few_shot", "matd3_attention", "maac"):
        if missing_sweep_runs(doc, method):
            continue
        for v in finalists(doc, method):
            for s in (10, 11):
                runs[f"{v}/8g8r/{s}"] = row(v, "8g8r", s, (scale_of or episodes_of)(v, s))
    path = tmp_path / "transfer_sweep.json"
    path.write_text(json.dumps(doc))
    return path


def test_the_pick_is_the_smallest_median_over_the_tuning_seeds(tmp_path):
    # phase250_lr1e-2 is best on seed 10 alone; phase500 is best over both seeds
    table = {("matd3_attention_phase250_lr1e-2", 10): 300,
             ("matd3_attention_phase500", 10): 600, ("matd3_attention_phase500", 11): 700}
    assert {v for v, _ in table} <= set(SWEEP)

    def episodes(variant, seed):
        return table.get((variant, seed))

    pick = tuned_transfer("matd3_attention_tuned", sweep_file(tmp_path, episodes))
    assert pick["variant"] == "matd3_attention_phase500"
    assert pick["settings"] == {"few_shot_episodes": 500}
    assert len(pick["sweep_sha256"]) == 64


def test_an_incomplete_sweep_is_refused_with_the_command_that_completes_it(tmp_path):
    path = sweep_file(tmp_path, lambda v, s: None, skip={("maac_phase250", 11)})
    runs = 2 * sum(VARIANTS[v][0] == "maac" for v in SWEEP)     # both tuning seeds
    with pytest.raises(SystemExit, match=f"lacks 1 of its {runs} runs at 3g3r.*maac_phase250 "
                                         "seed 11.*join_probes"):
        tuned_transfer("maac_tuned", path)
    # MATD3 + Attention's part of the same sweep is complete
    assert tuned_transfer("matd3_attention_tuned", path)["variant"].startswith("matd3_")
    with pytest.raises(ValueError, match="'maac' is not a tuned transfer"):
        tuned_transfer("maac", path)


def test_one_setting_serves_both_sizes_the_best_at_3g3r_loses_if_it_breaks_at_8g8r(
        tmp_path):
    # RoMA's case: the best at 3g3r (bound, lr 3e-2) collapses at 8g8r; the second holds
    at_3g3r = {"parallel_bound_lr3e-2": 100, "parallel_lr3e-2": 150, "parallel": 200,
               "parallel_lr1": 250}
    path = sweep_file(tmp_path, lambda v, s: at_3g3r.get(v),
                      scale_of=lambda v, s: None if v == "parallel_bound_lr3e-2" else 100)
    doc = json.loads(path.read_text())
    assert finalists(doc, "few_shot") == ["parallel_bound_lr3e-2", "parallel_lr3e-2",
                                          "parallel"]
    over = pick_over_sizes(doc)["few_shot"]
    assert over["pick"] == "parallel_lr3e-2"
    assert over["finalists"]["parallel_bound_lr3e-2"] == {
        "worst_median_episodes_to_target": 1500.0, "lower_bound": True,
        "worst_median_final_newcomer_score": 0.0, "worst_median_max_old_agents_drift": 0.5}
    # the third finalist wins where the first two both break at 8g8r
    path = sweep_file(tmp_path, lambda v, s: at_3g3r.get(v),
                      scale_of=lambda v, s: 100 if v == "parallel" else None)
    assert pick_over_sizes(json.loads(path.read_text()))["few_shot"]["pick"] == "parallel"
    # the baselines by the same rule
    at_3g3r = {"maac_phase250": 300, "maac_phase500": 400}
    path = sweep_file(tmp_path, lambda v, s: at_3g3r.get(v),
                      scale_of=lambda v, s: {"maac_phase250": 1400, "maac_phase500": 900}.get(v))
    assert tuned_transfer("maac_tuned", path)["variant"] == "maac_phase500"


def test_where_nothing_reaches_the_variants_that_came_closest_are_the_finalists(tmp_path):
    # MAAC's case: every variant at the cap (the same drift for all); the final newcomer
    # score orders them, and a variant that reached ranks before a lower bound of the
    # same median
    final = {"maac_phase500_lr3e-3": 0.3, "maac_phase100": 0.25, "maac_phase250": 0.2,
             "maac_phase1000": 0.1}
    path = sweep_file(tmp_path, lambda v, s: None,
                      final_of=lambda v, s: final.get(v, -1.0) + (0.05 if s == 10 else 0.0))
    doc = json.loads(path.read_text())
    assert finalists(doc, "maac") == ["maac_phase500_lr3e-3", "maac_phase100",
                                      "maac_phase250"]
    # the pick over sizes by the worse size's final score
    for run in doc["runs"].values():
        if run["size"] == "8g8r" and run["variant"] == "maac_phase100":
            run["final_newcomer_score"] = 0.9
        if run["size"] == "8g8r" and run["variant"] == "maac_phase500_lr3e-3":
            run["final_newcomer_score"] = -0.5
    assert pick_over_sizes(doc)["maac"]["pick"] == "maac_phase100"
    # reached at the cap on one seed, and not on the other: the same median, reached first
    reached = {("maac_phase1000", 10): 1500, ("maac_phase1000", 11): 1500}
    path = sweep_file(tmp_path, lambda v, s: reached.get((v, s)),
                      final_of=lambda v, s: final.get(v, -1.0))
    assert finalists(json.loads(path.read_text()), "maac")[0] == "maac_phase1000"


def test_a_sweep_without_its_finalists_at_8g8r_is_refused(tmp_path):
    path = sweep_file(tmp_path, lambda v, s: None)
    doc = json.loads(path.read_text())
    del doc["runs"][next(k for k in doc["runs"] if k.startswith("maac_") and "/8g8r/11" in k)]
    path.write_text(json.dumps(doc))
    with pytest.raises(SystemExit, match="maac_tuned needs its finalists at 8g8r.*lacks 1"):
        tuned_transfer("maac_tuned", path)
    assert "maac" not in pick_over_sizes(doc)
    # before the 3g3r sweep is whole there are no finalists to run
    del doc["runs"]["maac_phase100/3g3r/10"]
    with pytest.raises(SystemExit, match="maac's finalists need its whole 3g3r sweep"):
        finalists(doc, "maac")


def test_tuned_methods_are_join_methods_that_take_join_settings():
    assert reproduce_runs.JOIN_METHODS["maac_tuned"][0] == "MAAC"
    assert reproduce_runs.join_settings(
        "maac_tuned", ["maac_tuned:few_shot_lr=3e-3"]) == {"few_shot_lr": 3e-3}


def test_a_sweep_whose_runs_started_from_different_models_is_refused(tmp_path):
    path = sweep_file(tmp_path, lambda v, s: None)
    doc = json.loads(path.read_text())
    for run in (r for r in doc["runs"].values() if r["method"] == "maac"):
        # the lr-3e-3 runs of each seed from another model than the rest
        run["pretrained_model"] = {"file": f"2g2r_MAAC_seed{run['seed']}.pkl",
                                   "sha256": ("b" if "lr3e-3" in run["variant"] else "a") * 64}
    path.write_text(json.dumps(doc))
    with pytest.raises(SystemExit, match="maac runs on seed 10 started from 2 different"):
        tuned_transfer("maac_tuned", path)


def test_a_tuned_pick_equal_to_the_papers_transfer_is_the_paper_faithful_run(tmp_path,
                                                                              monkeypatch):
    from benchmarks.reproduction import reproduce
    from benchmarks.reproduction import tuned_transfer as tt

    def episodes(variant, seed):            # the paper's own phase (1000, lr 1e-3) wins
        return 1200 if variant == "maac_phase1000" else None

    monkeypatch.setattr(tt, "SWEEP_FILE", sweep_file(tmp_path, episodes))
    faithful = {"episodes_to_target": 1200, "cap": 2000}
    entry = {"runs": {"3g3r": {"maac": {"0": faithful}}}}
    same = reproduce.same_transfer_run(entry, "3g3r", "maac_tuned", 0, None)
    assert same == {**faithful, "same_as": "maac"}
    # and the other way round, once the tuned run is in
    entry = {"runs": {"3g3r": {"maac_tuned": {"0": faithful}}}}
    assert reproduce.same_transfer_run(entry, "3g3r", "maac", 0, None)["same_as"] == \
        "maac_tuned"
    # a --join-setting for one of the two only makes them different runs
    assert reproduce.same_transfer_run(entry, "3g3r", "maac", 0,
                                       ["maac:few_shot_lr=3e-3"]) is None


def test_a_tuned_pick_other_than_the_papers_transfer_runs_on_its_own(tmp_path, monkeypatch):
    from benchmarks.reproduction import reproduce
    from benchmarks.reproduction import tuned_transfer as tt

    monkeypatch.setattr(tt, "SWEEP_FILE", sweep_file(
        tmp_path, lambda v, s: 300 if v == "maac_phase250" else None))
    entry = {"runs": {"3g3r": {"maac": {"0": {"episodes_to_target": 1200}}}}}
    assert reproduce.same_transfer_run(entry, "3g3r", "maac_tuned", 0, None) is None


def test_a_baseline_variants_named_lr_is_its_lr_with_any_number_of_newcomers():
    """RoMA's `few_shot_lr_full_up_to` shares the phase lr out among many learning agents;
    a baseline variant named for an lr keeps that lr at 8g8r's 12 newcomers."""
    from types import SimpleNamespace

    from rllib_roma import MAACConfig, MATD3AttentionConfig
    from rllib_roma.algorithms.roma.roma import RoMA

    configs = {"matd3_attention": MATD3AttentionConfig, "maac": MAACConfig}
    named = {v: s for v, (m, s) in VARIANTS.items() if m in configs and "few_shot_lr" in s}
    assert len(named) >= 8
    twelve = [f"agent_{i}" for i in range(12)]
    for variant, settings in named.items():
        config = configs[VARIANTS[variant][0]]().dynamic_agents(**settings)
        assert RoMA._few_shot_lr(SimpleNamespace(config=config), twelve) == \
            settings["few_shot_lr"], variant
    # RoMA's default shares it out: 1.0 × 2 / 12
    from rllib_roma import RoMAConfig
    assert RoMA._few_shot_lr(SimpleNamespace(config=RoMAConfig()), twelve) == \
        pytest.approx(1 / 6)


def test_the_tuned_settings_are_the_8g8r_finalists_as_they_ran(tmp_path):
    def episodes(variant, seed):
        return 400 if variant == "matd3_attention_phase250_lr1e-2" else None

    path = sweep_file(tmp_path, episodes)
    doc = json.loads(path.read_text())
    for row in doc["runs"].values():                    # a 3g3r row from before the pin
        if row["size"] == "3g3r":
            row["settings"].pop("few_shot_lr_full_up_to", None)
    path.write_text(json.dumps(doc))
    pick = tuned_transfer("matd3_attention_tuned", path)
    assert pick["variant"] == "matd3_attention_phase250_lr1e-2"
    assert pick["settings"] == {"few_shot_episodes": 250, "few_shot_lr": 1e-2,
                                "few_shot_lr_full_up_to": None}


def test_a_sweep_row_records_the_code_its_worker_loaded_not_the_checkout_at_its_end():
    from benchmarks.studies.join_probes import summarize

    loaded = {"path": "/checkout", "commit": "a" * 40, "dirty": False}
    run = {"curve": [{"old_agents_drift": 0.1}], "events": [], "episodes_to_target": 100,
           "crossed_at": 100, "held": True, "capped": False, "cap": 1500, "episodes": 300,
           "target": 0.6, "wall_seconds": 1.0, "code": loaded,
           "final": {"newcomer_score": 0.9, "team_score": 1.1, "old_agents_drift": 0.0}}
    assert summarize(run)["code"] == loaded


def test_a_tuned_run_that_is_the_paper_faithful_run_waits_for_it(tmp_path, monkeypatch):
    """With --parallel 2 the two twins started together and ran the same run twice; the
    tuned one now starts after, and is the paper-faithful run."""
    from types import SimpleNamespace

    from benchmarks.reproduction import reproduce
    from benchmarks.reproduction import tuned_transfer as tt

    monkeypatch.setattr(tt, "SWEEP_FILE", sweep_file(       # MATD3's pick: the paper's
        tmp_path, lambda v, s: 1200 if v in ("matd3_attention_phase1000",
                                             "maac_phase250") else None))
    few_shot = {"episodes_to_target": 152, "cap": 3000}
    doc = {"targets": {"0": {"join_target": 0.6}},
           "experiments": {"fig4a_3g3r": {"name": "fig4a_3g3r", "runs": {
               "3g3r": {"few_shot": {"0": few_shot}, "few_shot_fine_tune": {"0": few_shot}}}}}}
    path = tmp_path / "reproduction.json"
    path.write_text(json.dumps(doc))
    args = SimpleNamespace(
        seeds=[0], eval_every=50, eval_episodes=40, confirm_episodes=200, num_envs=4,
        hold_episodes=200, join_setting=None, leave_min_episodes=500, checkpoint_minutes=30,
        pp_stages=[200], roma_cap=3000, min_cap=2000, parallel=2, methods=None)
    waves = []
    monkeypatch.setattr(reproduce.Driver, "pool_map",
                        lambda self, fn, jobs: waves.append(sorted(j[2] for j in jobs)))
    reproduce.Driver(args, path).experiments(["fig4a_3g3r"])
    assert [w for w in waves if w] == [["maac", "maac_tuned", "matd3_attention", "scratch"],
                                       ["matd3_attention_tuned"]]
