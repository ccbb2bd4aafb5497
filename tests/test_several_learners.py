"""Two learners (torch DDP's process group, gloo) with a remote env runner: after every
update both learners hold the same modules and bitwise the same weights; inside a few-shot
phase every frozen parameter stays bitwise unchanged on each learner while the newcomers'
move; the runner acts with the learners' weights. Through a join from every path (a
schedule, `add_agents`, for RoMA also an env-started arrival), a checkpoint restored inside
the phase, a leave and the removal of the left agent's module."""

import numpy as np
import pytest
import torch
from roma_helpers import ALGORITHMS, TINY, algorithm_class, config_class

from rllib_roma.algorithms.roma.default_roma_rl_module import NEWCOMER_MODULE_ID

FH = {"num_green": 1, "num_red": 1, "capacity": 4}


def config(name):
    schedule = [{"at_episode": 2, "join": {"red": 1}}]
    if name == "RoMA":                       # the baselines refuse env-started joins
        schedule.append({"at_episode": 6, "join": {"green": 1}, "by": "env"})
    return (config_class(name)().environment("finding_home",
                                             env_config={**FH, "schedule": schedule})
            .env_runners(num_env_runners=1, num_envs_per_env_runner=2,
                         num_cpus_per_env_runner=0.5)
            .learners(num_learners=2, num_cpus_per_learner=0.5)
            .training(num_steps_sampled_before_learning_starts=64,
                      train_batch_size_per_learner=16, critic_updates_per_cycle=2, **TINY)
            # 40: a phase's iterations also play the newcomers' checks (4 episodes each)
            .dynamic_agents(few_shot_episodes=40, remove_module_after_episodes=2,
                            **({"new_agent_init": "all_mean"} if name == "RoMA" else {})))
    # No seed: each learner draws its own random starts, which the first one's must replace.


def learner_view(lrn):
    """(every module's state, the optimizer parameters that may not move now, updates)."""
    state = {(m, n): t.detach().cpu().clone() for m in lrn.module.keys()
             for n, t in lrn.module[m].unwrapped().state_dict().items()}
    frozen = set()
    for m in lrn.module.keys():
        names = {id(p): n for n, p in lrn.module[m].named_parameters()}
        frozen |= {(m, names[id(p)]) for _, p in lrn._optimizer_params(m)
                   if not p.requires_grad}
    return state, frozen, int(lrn.module.shared.critic_update_count)


def runner_state(runner):
    return {m: s for m, s in runner.module.get_state().items() if m != NEWCOMER_MODULE_ID}


class Checks:
    """Runs the invariants after every `train()` and counts what they saw."""

    def __init__(self, algo):
        self.algo, self.seen = algo, {"updates": 0, "frozen_checked": 0, "newcomer_moved": 0}
        self.views = self.check()

    def check(self):
        results = self.algo.learner_group.foreach_learner(learner_view).result_or_errors
        views = [r.get() for r in results]
        assert len(views) == 2
        (s0, f0, n0), (s1, f1, n1) = views
        assert s0.keys() == s1.keys() and f0 == f1 and n0 == n1
        different = [k for k in s0 if not torch.equal(s0[k], s1[k])]
        assert not different, f"the learners differ in {different[:5]}"
        for state in self.algo.env_runner_group.foreach_env_runner(runner_state,
                                                                   local_env_runner=False):
            for m, sd in state.items():
                for n, v in sd.items():
                    assert np.array_equal(v, s0[(m, n)].numpy()), (m, n)
        return views

    def train(self):
        before = self.views
        self.algo.train()
        self.views = self.check()
        (s0, frozen, n0) = before[0]
        if self.views[0][2] == n0:
            return
        self.seen["updates"] += 1
        if frozen and self.views[0][1] == frozen:           # one phase, before and after
            for (s_before, _, _), (s_after, _, _) in zip(before, self.views, strict=True):
                moved = [k for k in frozen if not torch.equal(s_before[k], s_after[k])]
                assert not moved, f"frozen parameters moved: {moved[:5]}"
            self.seen["frozen_checked"] += 1
            newcomers = set(self.algo.dynamic_agents.trainable_now() or ())
            learning = [k for k in s0 if k in self.views[0][0] and k not in frozen
                        and k[0] in newcomers]
            if any(not torch.equal(s0[k], self.views[0][0][k]) for k in learning):
                self.seen["newcomer_moved"] += 1


@pytest.mark.parametrize("name", ALGORITHMS)
def test_two_learners_stay_identical_through_joins_a_restore_and_a_leave(
        ray_session, tmp_path, name):
    algo = config(name).build_algo()
    try:
        run = Checks(algo)
        while algo.dynamic_agents.episodes < 4 or run.seen["updates"] < 2:
            run.train()                                        # the scheduled join at 2
        assert "red_1" in algo.dynamic_agents.modules
        algo.add_agents("green")
        for _ in range(2):
            run.train()
        assert algo.dynamic_agents.phase == "few_shot"
        path = algo.save_to_path(str(tmp_path / "ckpt"))
        saved = run.views[0]
    finally:
        algo.stop()
    restored = algorithm_class(name).from_checkpoint(path)
    try:
        run2 = Checks(restored)
        state, frozen, _ = run2.views[0]
        assert frozen == saved[1]
        assert all(torch.equal(saved[0][k], state[k]) for k in saved[0])
        while restored.dynamic_agents.episodes < 8 or run2.seen["updates"] < 2:
            run2.train()
        if name == "RoMA":                                     # the env's arrival at 6
            assert "green_2" in restored.dynamic_agents.modules
        restored.remove_agents(["red_1"])
        while "red_1" in restored.dynamic_agents.modules:
            run2.train()
        assert all(m != "red_1" for m, _ in run2.views[0][0])
        seen = {k: run.seen[k] + run2.seen[k] for k in run.seen}
        # The newcomers learned: a step they kept, or one their check put back on both
        # learners alike (`few_shot_check_episodes`; the checkpoint kept the events).
        seen["restored"] = sum(e["event"] == "restore_best"
                               for e in restored.dynamic_agents.events)
        assert seen["frozen_checked"] >= 2, seen
        assert seen["newcomer_moved"] + seen["restored"] >= 1, seen
    finally:
        restored.stop()
