"""What the reproduction records about a model besides its score (benchmarks/lib/probes.py)."""

from types import SimpleNamespace

import pytest
import torch

from benchmarks.lib.probes import embedding_distances


class FakeMultiModule(dict):
    """Agent id -> an object with a policy embedding, as RoMA's multi-module gives."""

    def agent_module_ids(self):
        return list(self)


def modules(**embeddings):
    return FakeMultiModule({a: SimpleNamespace(policy_embedding=torch.tensor(e, dtype=torch.float))
                            for a, e in embeddings.items()})


def test_embedding_distances_to_the_nearest_old_agent_and_the_old_agents_scale():
    m = modules(green_0=[0, 0], red_0=[3, 4], green_1=[0, 1], red_1=[30, 40])
    d = embedding_distances(m, ["green_1", "red_1"])
    assert d["green_1"] == pytest.approx(1.0)        # next to green_0
    assert d["red_1"] == pytest.approx(45.0)         # far outside: nearest is red_0
    assert d["old_agents"] == pytest.approx(5.0)


def test_embedding_distances_is_none_without_embeddings_or_roma_modules():
    no_embedding = FakeMultiModule(green_0=SimpleNamespace(), green_1=SimpleNamespace())
    assert embedding_distances(no_embedding, ["green_1"]) is None
    assert embedding_distances({"green_0": None}, ["green_1"]) is None   # MAAC's module
