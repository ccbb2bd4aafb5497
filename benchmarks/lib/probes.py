"""What a benchmark records about a RoMA model besides its score: a digest of the frozen
weights (bitwise check), every agent's selectors, and whether the selectors follow the
agents' true teams (the paper's Fig. 7). The team labels are read here only to judge the
selectors, never by a method."""

from __future__ import annotations

import hashlib

import numpy as np

from benchmarks.lib.plotting import pyplot, save


def module_of(algo):
    return algo.learner_group._learner.module


def selectors(algo) -> dict | None:
    """{agent: {"policy": softmax(ζ), "value": softmax(ψ)}} for every agent module; None
    for a model without ensemble heads (Fig. 6's No Ensemble Heads has no selectors)."""
    import torch

    m = module_of(algo)
    if not all(hasattr(m[a], "policy_selector") for a in m.agent_module_ids()):
        return None
    with torch.no_grad():
        return {a: {"policy": torch.softmax(m[a].policy_selector, -1).tolist(),
                    "value": torch.softmax(m[a].critic_selector, -1).tolist()}
                for a in m.agent_module_ids()}


def embedding_distances(module, newcomers) -> dict | None:
    """How far each newcomer's policy ID embedding sits from the old agents': {newcomer:
    distance to the nearest old agent's}, and "old_agents": the smallest distance between
    two old agents (the scale a trained embedding keeps). The embedding is also the
    newcomer's token embedding in every old agent's observation, so a newcomer far
    outside the old agents' range feeds the frozen old policies an input they never saw.
    None for a model without embeddings."""
    import torch

    if not hasattr(module, "agent_module_ids"):          # MAAC: not RoMA's module
        return None
    old = [a for a in module.agent_module_ids() if a not in newcomers]
    if not old or not hasattr(module[old[0]], "policy_embedding"):
        return None
    with torch.no_grad():
        emb = {a: module[a].policy_embedding.detach() for a in module.agent_module_ids()}
        nearest = {a: min(float(torch.dist(emb[a], emb[b])) for b in old)
                   for a in newcomers if a in emb}
        pairs = [float(torch.dist(emb[a], emb[b])) for i, a in enumerate(old)
                 for b in old[i + 1:]]
    return {**nearest, "old_agents": min(pairs) if pairs else None}


def frozen_digest(algo, newcomers) -> str:
    """Hash of every parameter and buffer except the newcomers' (and the update
    counter, which is bookkeeping): equal before and after = bitwise frozen."""
    m, h = module_of(algo), hashlib.sha256()
    for mid in sorted(m.keys()):
        if mid in newcomers:
            continue
        for name, t in sorted(m[mid].state_dict().items()):
            if name != "critic_update_count":
                h.update(mid.encode() + name.encode() + t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def team_blocks(sel, agents, network) -> int:
    return int(np.argmax(np.mean([sel[a][network] for a in agents], axis=0)))


def selector_match(run) -> dict:
    """Per newcomer: do the argmax of its policy / value selectors equal the argmax of
    its old teammates' mean selector?"""
    sel, out = run["selectors"], {}
    for a in run["newcomers"]:
        team = a.rsplit("_", 1)[0]
        mates = [b for b in sel if b.startswith(team + "_") and b not in run["newcomers"]]
        out[a] = {net: int(np.argmax(sel[a][net])) == team_blocks(sel, mates, net)
                  for net in ("policy", "value")}
    return out


def old_selectors_by_type(sel, newcomers) -> dict:
    """Do the old agents' selectors separate by type (both agents of a team on one
    block, the two teams on different blocks)?"""
    out = {}
    for net in ("policy", "value"):
        blocks = {t: {int(np.argmax(sel[a][net])) for a in sel
                      if a.startswith(t + "_") and a not in newcomers} for t in ("green", "red")}
        out[net] = all(len(b) == 1 for b in blocks.values()) and \
            blocks["green"] != blocks["red"]
    return out


def plot_selector_scatter(runs, title: str, path) -> None:
    """The paper's Fig. 7: every agent's selectors after softmax (block 0 vs block 1
    weight, jittered), coloured by true team; newcomers as outlined triangles."""
    plt = pyplot()
    rng = np.random.default_rng(0)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, net, name in ((axes[0], "value", "(a) value candidate selectors"),
                          (axes[1], "policy", "(b) policy candidate selectors")):
        for run in runs:
            for a, s in run["selectors"].items():
                new = a in run["newcomers"]
                x, y = np.array(s[net][:2]) + rng.normal(0, 0.01, 2)
                ax.scatter(x, y, c="green" if a.startswith("green") else "red",
                           marker="^" if new else "o", alpha=0.7,
                           edgecolors="black" if new else "none")
        ax.set_xlabel("weight of block 0")
        ax.set_ylabel("weight of block 1")
        ax.set_title(name)
    axes[1].scatter([], [], c="gray", marker="o", label="old agent")
    axes[1].scatter([], [], c="gray", marker="^", edgecolors="black", label="newcomer")
    axes[1].legend(fontsize=8)
    fig.suptitle(title)
    save(fig, path)
