"""The reproduction as it stands: each experiment from the newest results file in which it
is complete.

Why: issue 30's rerun (`reproduction_rerun.json`: fixed references, crossings that must
hold, tuned baselines) reruns Fig. 4a, Fig. 5 and Fig. 7 in the same schema as v0.4's
`reproduction.json`. An experiment the rerun has finished supersedes the older one; one it
has not finished keeps the older, complete result until it has, so the docs never show a
partial experiment in place of a finished one. Each entry names the file it came from.
"""

from __future__ import annotations

#: results files, newest first
SOURCES = ("reproduction_rerun.json", "reproduction.json")


def current(docs: dict[str, dict]) -> dict:
    """{"experiments": name -> entry (plus ``"source"``: its file)} from ``docs`` (file
    name -> loaded JSON, any of `SOURCES`): per experiment, the newest file whose entry is
    complete, else the newest file that has it. Experiments keep the oldest file's order."""
    files = [f for f in SOURCES if f in docs]
    unknown = sorted(set(docs) - set(SOURCES))
    if unknown or not files:
        raise ValueError(f"results files {unknown or list(docs)} unknown; allowed: {SOURCES}")
    names = list(docs[files[-1]]["experiments"])
    names += [n for f in files for n in docs[f]["experiments"] if n not in names]
    out = {}
    for name in names:
        having = [f for f in files if name in docs[f]["experiments"]]
        complete = [f for f in having
                    if docs[f]["experiments"][name].get("status") == "complete"]
        source = (complete or having)[0]
        out[name] = dict(docs[source]["experiments"][name], source=source)
    return {"experiments": out}
