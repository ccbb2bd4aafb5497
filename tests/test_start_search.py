"""The start searches: their books when agents leave or modules go (found by the churn
soak: a newcomer's module removed during its search made the next option a KeyError), and
the parallel search's estimate on synthetic games with a planted best option."""

import numpy as np
import pytest

from rllib_roma.algorithms.roma.roster.identity_clusters import (
    clustered_options,
    medoids,
    silhouette,
)
from rllib_roma.algorithms.roma.roster.parallel_start_search import (
    ParallelStartSearch,
    fit_own_effects,
    max_options,
)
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


# ---------------------------------------------------------------- the parallel search
def _play(search, effect, rng, sigma, episodes_per_block=4, team_reward=True):
    """Runs ``search`` to its end on a synthetic game: each episode's own return of a
    searcher is the sum of every searcher's planted option effect (the team reward is
    shared) plus noise. Returns the (agent, option) worn, updated as the search asks."""
    worn = dict(search.add_agents(list(effect), mean_of=[]))
    blocks = 0
    while not search.done:
        blocks += 1
        assert blocks < 1000
        for _ in range(episodes_per_block):
            team = sum(effect[a][worn[a]] for a in effect) + rng.normal(0, sigma)
            search.record_episode({a: team if team_reward else effect[a][worn[a]]
                                   for a in search.undecided()})
        for agent, option in search.step():
            worn[agent] = option
    return blocks


@pytest.mark.parametrize("num_new,options", [(2, [MEAN, "g0", "g1", "r0", "r1"]),
                                             (12, ["g0", "r0"])])
def test_the_parallel_search_finds_every_planted_option_within_100_episodes(num_new,
                                                                            options):
    """Every newcomer at once, decided after 100 own episodes whatever their number, and
    each finds its planted best option although the team reward mixes everyone's: the
    additive fit takes the other newcomers' options out."""
    rng = np.random.default_rng(0)
    effect = {}
    for i in range(num_new):
        best = options[i % len(options)]
        effect[f"new_{i}"] = {o: 0.0 if o == best else -2.0 for o in options}
    search = ParallelStartSearch(options, total_episodes=100, seed=1)
    blocks = _play(search, effect, rng, sigma=1.0)
    assert blocks == 25                                    # 100 episodes, 4 per block
    assert {a: search.chosen[a] for a in effect} == {
        a: max(e, key=e.get) for a, e in effect.items()}
    # Without the others' options in the fit (per-option means), the same data is noisier:
    # the fitted effects of the additive model are closer to the planted ones.
    err_fit = err_means = 0.0
    for a, planted in effect.items():
        means = fit_own_effects(search.blocks, a, options, only_own=True)
        fit = search.estimates[a]
        for o in options:
            err_fit += (fit[o] - fit[options[0]] - planted[o] + planted[options[0]]) ** 2
            err_means += (means[o] - means[options[0]] - planted[o]
                          + planted[options[0]]) ** 2
    if num_new > 2:
        assert err_fit < err_means, (err_fit, err_means)


def test_the_parallel_search_decides_with_own_returns_only_and_resumes_the_same():
    """A checkpoint mid-search (its state through JSON, as in a checkpoint) continues to
    the same design, the same estimates and the same choices as the uninterrupted one."""
    import json

    options = [MEAN, "g0", "r0"]
    effect = {"new_0": {MEAN: -1.0, "g0": 0.0, "r0": -3.0},
              "new_1": {MEAN: -1.0, "g0": -3.0, "r0": 0.0}}

    def run(stop_after=None):
        rng = np.random.default_rng(7)
        s = ParallelStartSearch(options, total_episodes=40, seed=3)
        worn = dict(s.add_agents(list(effect), mean_of=["g0", "r0"]))
        blocks = 0
        while not s.done:
            for _ in range(4):
                team = sum(effect[a][worn[a]] for a in effect) + rng.normal(0, 0.5)
                s.record_episode({a: team for a in s.undecided()})
            for agent, option in s.step():
                worn[agent] = option
            blocks += 1
            if blocks == stop_after:
                s = ParallelStartSearch.from_state(json.loads(json.dumps(s.get_state())))
        return s

    full, resumed = run(), run(stop_after=4)
    assert full.chosen == resumed.chosen == {"new_0": "g0", "new_1": "r0"}
    assert full.estimates == resumed.estimates and full.blocks == resumed.blocks


def test_the_parallel_search_bookkeeping_on_leave_and_removal():
    s = ParallelStartSearch([MEAN, "g0", "r0"], total_episodes=8, seed=0)
    worn = dict(s.add_agents(["new_0", "new_1"], mean_of=["g0", "r0"]))
    assert set(worn) == {"new_0", "new_1"} and set(worn.values()) <= set(s.options)
    assert s.step() == []                                  # no episode yet: no block
    s.record_episode({"new_0": 1.0, "new_1": 1.0})
    s.step()
    (left,) = s.leave("new_0")                             # keeps its best so far
    assert left == ("new_0", worn["new_0"]) and s.undecided() == ["new_1"]
    wearing = s.worn["new_1"]
    moved = s.forget(wearing) if wearing != MEAN else s.forget("g0")
    assert wearing not in s.options or wearing == MEAN
    assert all(o in s.options for _, o in moved)
    assert "g0" not in s.mean_of["new_1"] or wearing != MEAN
    assert s.finish_now() == [("new_1", s.chosen["new_1"])] and s.done


def test_max_options_keeps_the_fit_determined():
    assert max_options(2, 25) == 11          # 1 + 2 x 10 unknowns + 4 spare <= 25
    assert max_options(12, 25) == 2          # never fewer than 2
    for n in range(1, 13):
        k = max_options(n, 25)
        assert k == 2 or 1 + n * (k - 1) + 4 <= 25


def test_medoids_find_planted_identity_clusters_without_labels():
    """Two tight groups of identity vectors (no labels given): one medoid from each."""
    rng = np.random.default_rng(0)
    centres = {"a": np.zeros(8), "b": np.full(8, 5.0)}
    vectors = {f"agent_{i}": centres["ab"[i % 2]] + rng.normal(0, 0.1, 8) for i in range(6)}
    picked = medoids(vectors, 2)
    assert len(picked) == 2
    assert {int(p.split("_")[1]) % 2 for p in picked} == {0, 1}
    assert medoids(vectors, 10) == sorted(vectors)
    with pytest.raises(ValueError, match="k=0 is not allowed"):
        medoids(vectors, 0)


def test_joins_before_any_search_episode_share_one_search_sized_for_all():
    """A green join of 6 and a red join of 6 between two iterations make one parallel
    search whose options fit 12 searchers (`max_options`), not 6: the fit stays
    determined. Options beyond what fits are label-free medoids of the old identities."""
    from types import SimpleNamespace

    from rllib_roma.algorithms.roma.roster.dynamic_agents import DynamicAgents

    cfg = SimpleNamespace(new_agent_init="search", init_search_design="parallel",
                          init_search_total_episodes=100, few_shot_episodes=1000, seed=0,
                          num_env_runners=0, num_envs_per_env_runner=4,
                          get_rollout_fragment_length=lambda: 25)
    dyn = DynamicAgents.__new__(DynamicAgents)
    dyn.config, dyn.max_cycles = cfg, 25
    dyn.modules, dyn.learning, dyn.search, dyn.pending_restart = \
        ["green_0", "green_1", "red_0", "red_1"], [], None, {}
    dyn.episodes, dyn._skip_search_returns = 0, False
    # Behaviour vectors with no clear groups (all equally far apart): no clustering.
    old = list(dyn.modules)
    vectors = {m: np.eye(4)[i] for i, m in enumerate(old)}
    dyn.identity_vectors = lambda ids: {i: vectors[i] for i in ids}
    greens = [f"green_{i}" for i in range(2, 8)]
    reds = [f"red_{i}" for i in range(2, 8)]
    dyn._start_few_shot(greens, old)
    assert dyn.search.options == old                         # 6 searchers: 4 fit, no mean
    dyn._start_few_shot(reds, old)
    assert dyn.search.undecided() == greens + reds
    assert len(dyn.search.options) == max_options(12, 25) == 2
    assert set(dyn.pending_restart) == set(greens + reds)


def test_old_agents_that_act_in_clear_groups_give_one_option_per_group():
    """Behaviour vectors in two tight groups (no labels): the options are one medoid per
    group, even where every agent would fit; no clear groups: the mean and every agent."""
    rng = np.random.default_rng(0)
    grouped = {f"agent_{i}": np.full(6, 5.0 * (i % 2)) + rng.normal(0, 0.1, 6)
               for i in range(4)}
    picked = clustered_options(grouped, limit=11)
    assert len(picked) == 2 and {int(p[-1]) % 2 for p in picked} == {0, 1}
    assert clustered_options({f"agent_{i}": np.eye(4)[i] for i in range(4)}, 11) is None
    assert silhouette(grouped, picked) > 0.9


def test_an_option_removed_after_it_was_worn_still_explains_its_blocks():
    """Found by the churn soak: a decision after an option's module went (and was worn in
    earlier blocks) must not fail; the removed option is never chosen."""
    s = ParallelStartSearch([MEAN, "g0", "r0"], total_episodes=100, seed=0)
    worn = dict(s.add_agents(["new_0"], mean_of=["g0", "r0"]))
    for _ in range(3):
        s.record_episode({"new_0": {MEAN: 0.0, "g0": 5.0, "r0": 1.0}[worn["new_0"]]})
        worn.update(s.step())
    s.forget("g0")
    ((agent, option),) = s.leave("new_0")
    assert agent == "new_0" and option in (MEAN, "r0")
    assert set(s.estimates["new_0"]) == {MEAN, "r0"}
