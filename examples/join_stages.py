"""Finding Home with a growing team: 2g2r → 3g3r → 4g4r, then one red agent leaves.

The README's main job (`examples/demo.py`) runs it short;
`tuned_examples/finding_home_join.py` and `.yaml` hold the same schedule at full length for
`rllib train`. The roster changes are a schedule in ``env_config`` — RoMA applies it from
the driver (`rllib_roma/algorithms/roma/roster/dynamic_agents.py`): each join
creates the new agents' modules, runs a few-shot phase, then fine-tunes everything.

After each stage the greedy policy plays fixed-seed episodes at the current roster; the
team return is normalized with the anchors of `benchmarks/anchors.py` where they exist
(2g2r, 3g3r, 4g4r; 0 = random, 1 = scripted).
"""

from __future__ import annotations

from dataclasses import dataclass

from rllib_roma.anchors import load_anchors, normalized_score
from rllib_roma.evaluation import evaluate, newcomer_score


@dataclass
class JoinStages:
    initial_episodes: int = 1500      # at 2g2r before the first join
    stage_episodes: int = 1000        # after each change
    few_shot_episodes: int = 500
    init_search_episodes: int = 20    # the "search" start: episodes per option

    def schedule(self) -> list[dict]:
        first = self.initial_episodes
        return [{"at_episode": first, "join": {"green": 1, "red": 1}},
                {"at_episode": first + self.stage_episodes, "join": {"green": 1, "red": 1}},
                {"at_episode": first + 2 * self.stage_episodes, "leave": ["red_1"]}]

    def boundaries(self) -> list[int]:
        """Episode counts at which a stage ends (the last one: the end of the run)."""
        return [self.initial_episodes + k * self.stage_episodes for k in range(4)]


def join_config(stages: JoinStages, num_envs: int = 4, seed: int = 0):
    from rllib_roma import RoMAConfig

    return (RoMAConfig()
            .environment("finding_home", env_config={"num_green": 2, "num_red": 2,
                                                     "capacity": 8,
                                                     "schedule": stages.schedule()})
            .env_runners(num_env_runners=1, num_envs_per_env_runner=num_envs)  # RoMAConfig's
            .dynamic_agents(few_shot_episodes=stages.few_shot_episodes,
                            init_search_episodes=stages.init_search_episodes,
                            adaptation_mode="few_shot_fine_tune")
            .debugging(seed=seed))


def greedy_score(algo, members: list[str], episodes: int = 10, newcomers=()) -> str:
    """"3 green + 3 red: greedy team return -81.2, normalized 0.950, per agent -13.5"
    (+ ", newcomer score 0.71" of ``newcomers``, `rllib_roma.evaluation.newcomer_score`:
    the team score hardly sees two newcomers)."""
    counts = {t: sum(1 for m in members if m.startswith(t + "_")) for t in ("green", "red")}
    env_config = {**algo.config.env_config, "members": list(members)}
    module = algo.learner_group._learner.module
    r = evaluate(module, "finding_home", env_config, episodes=episodes)["team_return"]["green"]
    size = f"{counts['green']}g{counts['red']}r"
    line = f"{counts['green']} green + {counts['red']} red: greedy team return {r:8.2f}"
    if size in load_anchors()["results"]["finding_home"]:
        line += f", normalized {normalized_score('finding_home', size, r):6.3f}"
    n = sum(counts.values())
    line += f", per agent {r / n:7.2f}"
    if newcomers:
        ns = newcomer_score(module, "finding_home", env_config, newcomers, episodes=episodes)
        line += f", newcomer score {ns['score']:6.3f} ({', '.join(newcomers)})"
    return line


def run_join(stages: JoinStages, num_envs: int = 4, seed: int = 0):
    """Trains through every stage; prints a progress line per iteration (phase, roster,
    return) and the greedy score at every stage boundary. Returns the algorithm."""
    from rllib_roma.callbacks import ProgressLine

    algo = join_config(stages, num_envs, seed).callbacks(ProgressLine).build_algo()
    dyn = algo.dynamic_agents
    joined: list[str] = []
    print(f"== before training: {greedy_score(algo, dyn.members)}", flush=True)
    for end in stages.boundaries():
        while dyn.episodes < end:
            before, phase = dyn.members, dyn.phase
            algo.train()
            if dyn.members != before:
                print(f"== {dyn.episodes} episodes, before the change: "
                      f"{greedy_score(algo, before)}", flush=True)
                joined = [m for m in dyn.members if m not in before]
                what = (f"new agents as initialised ({algo.config.new_agent_init}), before "
                        "any few-shot update" if joined else "right after the leave")
                print(f"== roster change -> {dyn.members}; {what}: "
                      f"{greedy_score(algo, dyn.members, newcomers=joined)}", flush=True)
            elif phase == "few_shot" and dyn.phase != "few_shot":
                print(f"== few-shot phase over after {dyn.episodes} episodes: "
                      f"{greedy_score(algo, dyn.members, newcomers=joined)}", flush=True)
    print(f"== end, {dyn.episodes} episodes: {greedy_score(algo, dyn.members)}", flush=True)
    return algo
