"""Reference returns (anchors) and the normalized score built on them.

``benchmarks/anchors.py`` measures the mean returns of the scripted and random reference
policies (`rllib_roma.envs.policies`) and writes them to ``rllib_roma/anchors.json`` (package
data, so an installed package has them);
this module reads that file and computes

    normalized score = (R - R_random) / (R_scripted - R_random)

so 0 means "as good as random" and 1 "as good as the scripted policy". The anchors:

* ``finding_home``: random = both teams random, scripted = both teams scripted (the team
  reward is shared, so ``team`` may be left out, or be ``"green"`` or ``"red"``).
* ``predator_prey``, ``team="predator"``: random = predator=random vs prey=scripted,
  scripted = predator=scripted vs prey=scripted (the predator return).
* ``predator_prey``, ``team="prey"``: random = prey=random vs predator=scripted,
  scripted = both scripted (the prey return).
"""

from __future__ import annotations

import json
import math
import numbers
from pathlib import Path

DEFAULT_PATH = Path(__file__).resolve().parent / "anchors.json"

ENV_NAMES = ("finding_home", "predator_prey")
_FH_TEAMS = (None, "green", "red")
_PP_TEAMS = ("predator", "prey")
# team -> (results key of the random anchor, of the scripted anchor, return field)
_PP_ANCHORS = {
    "predator": ("predator=random,prey=scripted", "predator=scripted,prey=scripted",
                 "predator_return"),
    "prey": ("predator=scripted,prey=random", "predator=scripted,prey=scripted",
             "prey_return"),
}


def load_anchors(path: str | Path | None = None) -> dict:
    """The whole anchors document (``anchors["results"]`` holds the numbers).

    ``path`` defaults to the package's ``anchors.json``.
    """
    p = Path(path) if path is not None else DEFAULT_PATH
    if not p.is_file():
        raise FileNotFoundError(
            f"anchors file {str(p)!r} does not exist; create it with "
            "`python -m benchmarks.anchors` (from the repository root)"
        )
    doc = json.loads(p.read_text())
    if not isinstance(doc, dict) or "results" not in doc:
        raise ValueError(f"anchors file {str(p)!r} has no 'results' key; is it the output "
                         "of benchmarks/anchors.py?")
    return doc


def anchor_returns(env_name: str, setting: str, team: str | None = None,
                   anchors: dict | None = None) -> tuple[float, float]:
    """``(R_random, R_scripted)`` for one env, setting (e.g. ``"2g2r"``, ``"3v1"``) and team."""
    doc = anchors if anchors is not None else load_anchors()
    results = doc["results"] if "results" in doc else doc
    if env_name not in ENV_NAMES:
        raise ValueError(f"env_name {env_name!r} is not allowed; allowed: {list(ENV_NAMES)}")
    settings = results.get(env_name, {})
    if setting not in settings:
        raise ValueError(f"setting {setting!r} is not allowed for {env_name!r}; allowed "
                         f"(those in the anchors file): {sorted(settings)}")
    r = settings[setting]
    if env_name == "finding_home":
        if team not in _FH_TEAMS:
            raise ValueError(f"team {team!r} is not allowed for 'finding_home' (the team "
                             f"return is shared); allowed: {list(_FH_TEAMS)}")
        return float(r["random"]["mean"]), float(r["scripted"]["mean"])
    if team not in _PP_TEAMS:
        raise ValueError(f"team {team!r} is not allowed for 'predator_prey'; allowed: "
                         f"{list(_PP_TEAMS)}")
    random_key, scripted_key, field = _PP_ANCHORS[team]
    return float(r[random_key][field]["mean"]), float(r[scripted_key][field]["mean"])


def normalized_score(env_name: str, setting: str, value: float, team: str | None = None,
                     *, anchors: dict | None = None) -> float:
    """(value - R_random) / (R_scripted - R_random); see the module docstring for anchors.

    Args:
        env_name: ``"finding_home"`` or ``"predator_prey"``.
        setting: e.g. ``"2g2r"``, ``"8g8r"`` or ``"3v1"``, ``"6v1"``.
        value: the mean episode return to normalize (team return; for Predator-Prey the
            return of ``team``).
        team: None / ``"green"`` / ``"red"`` for Finding Home; ``"predator"`` or ``"prey"``
            (required) for Predator-Prey.
        anchors: an already loaded anchors document (default: `load_anchors()`).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value):
        raise ValueError(f"value {value!r} is not allowed; it must be a finite number")
    r_random, r_scripted = anchor_returns(env_name, setting, team, anchors)
    if r_scripted == r_random:
        raise ValueError(f"anchors for {env_name!r} {setting!r} team {team!r} are equal "
                         f"({r_random}); the normalized score is undefined")
    return (float(value) - r_random) / (r_scripted - r_random)


def anchors_on_seeds(env_name: str, env_config: dict, episodes: int, seed: int) -> dict:
    """{team: (R_random, R_scripted)} measured now on ``episodes`` fixed seeds (``seed``,
    ``seed + 1``, ...) with the definitions above, for a roster that the anchors file does
    not cover (e.g. 2g1r after a leave)."""
    import numpy as np

    from rllib_roma.evaluation import play_episodes

    def team_returns(kind_of_team) -> dict:
        out = play_episodes(None, env_name, env_config, episodes, seed,
                            lambda env, a: kind_of_team(env.team_of(a)))
        return {t: float(np.mean(v)) for t, v in out["team_return"].items()}

    if env_name == "finding_home":
        rnd, scr = team_returns(lambda t: "random"), team_returns(lambda t: "scripted")
        return {t: (rnd[t], scr[t]) for t in rnd}
    if env_name == "predator_prey":
        scr = team_returns(lambda t: "scripted")
        return {t: (team_returns(lambda u, _t=t: "random" if u == _t else "scripted")[t], scr[t])
                for t in _PP_TEAMS}
    raise ValueError(f"env_name {env_name!r} is not allowed; allowed: {list(ENV_NAMES)}")
