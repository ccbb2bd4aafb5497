"""The measures the reproduction and the studies share: fixed evaluation seeds, team sizes,
the newcomer and team scores of a model at its roster, a pretrained model's score, and
the median with its range that every table reports."""

from __future__ import annotations

import re

import numpy as np

from benchmarks.lib.models import FH_2G2R, SETTINGS
from benchmarks.lib.probes import embedding_distances

EVAL_SEED = 10_000
CONFIRM_SEED = 20_000
EPISODE_STEPS = 25                      # Finding Home's max_cycles
FH_CAPACITY = FH_2G2R["capacity"]


def team_sizes(size: str) -> tuple[int, int]:
    """"3g3r" -> (3, 3); "2g1r" -> (2, 1)."""
    m = re.fullmatch(r"(\d+)g(\d+)r", size)
    if not m:
        raise ValueError(f"size {size!r} is not allowed; use '<green>g<red>r', e.g. '3g3r'")
    return int(m.group(1)), int(m.group(2))


def fh_config(size: str) -> dict:
    g, r = team_sizes(size)
    return {"num_green": g, "num_red": r, "capacity": FH_CAPACITY}


def median_range(values) -> dict:
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def team_anchors(size: str, episodes: int, seed: int) -> tuple[float, float]:
    """(R_random, R_scripted): the team return at ``size`` with every agent random /
    scripted, on the same fixed seeds as the measure (so the team score of a size that
    `benchmarks/anchors.py` does not cover is defined the same way)."""
    from rllib_roma.anchors import anchors_on_seeds

    return anchors_on_seeds("finding_home", fh_config(size), episodes, seed)["green"]


def reference_key(episodes: int, seed: int) -> str:
    return f"{episodes}@{seed}"


class Measure:
    """Newcomer score and team score of an algorithm's greedy policy at its roster
    (no newcomers: the team score alone).

    `fix_references` (at the join, before any training) fixes the newcomer score's R_rand
    and R_scripted for the rest of the run: measured then, with the newcomers' tokens
    carrying what they carry at the join (their initial ID embedding, before the start
    search picks a start). Later points score against those, and report the old-agent
    drift: how far the old agents' return with random newcomers fell below its value at
    the join, relative to it. ``references``: a resumed run's `references`."""

    def __init__(self, algo, size: str, newcomers=(), references: dict | None = None):
        self.algo, self.size, self.newcomers = algo, size, list(newcomers)
        self.anchors = {}                       # (episodes, seed) -> team anchors
        self.references = dict(references or {})   # reference_key -> {random, scripted}

    def fix_references(self, *runs: tuple[int, int]) -> dict:
        """R_rand and R_scripted now, for each (episodes, seed) in ``runs``."""
        from rllib_roma.evaluation import newcomer_score

        for episodes, seed in runs:
            ns = newcomer_score(self.algo.learner_group._learner.module, "finding_home",
                                self._env_config(), self.newcomers, episodes=episodes,
                                seed=seed)
            self.references[reference_key(episodes, seed)] = {
                k: ns["returns"][k] for k in ("random", "scripted")}
        return self.references

    def _env_config(self) -> dict:
        return {**fh_config(self.size), "members": self.algo.dynamic_agents.members}

    def __call__(self, episodes: int, seed: int) -> dict:
        from rllib_roma.evaluation import newcomer_score, play_episodes

        module = self.algo.learner_group._learner.module
        env_config = self._env_config()
        if (episodes, seed) not in self.anchors:
            self.anchors[episodes, seed] = team_anchors(self.size, episodes, seed)
        lo, hi = self.anchors[episodes, seed]
        if self.newcomers:
            fixed = self.references.get(reference_key(episodes, seed))
            ns = newcomer_score(module, "finding_home", env_config, self.newcomers,
                                episodes=episodes, seed=seed, references=fixed)
            team = ns["returns"]["module"]
            out = {"newcomer_score": ns["score"], "newcomer_returns": ns["returns"]}
            if fixed is not None:
                out["references"] = ns["references"]
                out["old_agents_drift"] = old_agents_drift(fixed["random"],
                                                           ns["returns"]["random"])
            distances = embedding_distances(module, self.newcomers)
            if distances is not None:
                out["embedding_distances"] = distances
        else:
            team = float(np.mean(play_episodes(module, "finding_home", env_config, episodes,
                                               seed)["team_return"]["green"]))
            out = {}
        return {**out, "team_return": team, "team_score": (team - lo) / (hi - lo)}


def old_agents_drift(at_join: float, now: float) -> float:
    """The relative fall of the old agents' return with random newcomers below its value
    at the join (0.41: 41 % lower; negative: higher). Their weights may be frozen, but each
    newcomer's trained ID embedding sits on its token in their inputs."""
    return float((at_join - now) / abs(at_join)) if at_join != 0 else float("nan")


def model_score(module, env: str, episodes: int) -> dict:
    """Finding Home: the greedy team return and its normalized score. Predator-Prey:
    touches per episode of the trained predators against the scripted prey, and of the
    scripted predators against the trained prey (the paper's Table I counts touches)."""
    from rllib_roma.anchors import normalized_score
    from rllib_roma.evaluation import evaluate

    setting, env_config = SETTINGS[env]
    if env == "finding_home":
        ret = evaluate(module, env, env_config, episodes=episodes)["team_return"]["green"]
        return {"greedy_team_return": ret,
                "normalized_score": normalized_score(env, setting, ret)}
    return {"touches_trained_predators_vs_scripted_prey": evaluate(
                module, env, env_config, episodes=episodes, scripted_teams=("prey",))["touches"],
            "touches_scripted_predators_vs_trained_prey": evaluate(
                module, env, env_config, episodes=episodes,
                scripted_teams=("predator",))["touches"]}
