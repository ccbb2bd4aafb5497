"""What a benchmark records about a RoMA model besides its score: a digest of the frozen
weights (bitwise check), every agent's selectors, and whether the selectors follow the
agents' true teams (the paper's Fig. 7). The team labels are read here only to judge the
selectors, never by a method."""

from __future__ import annotations

import hashlib

import numpy as np


def module_of(algo):
    return algo.learner_group._learner.module


def selectors(algo) -> dict:
    """{agent: {"policy": softmax(ζ), "value": softmax(ψ)}} for every agent module."""
    import torch

    m = module_of(algo)
    with torch.no_grad():
        return {a: {"policy": torch.softmax(m[a].policy_selector, -1).tolist(),
                    "value": torch.softmax(m[a].critic_selector, -1).tolist()}
                for a in m.agent_module_ids()}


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
