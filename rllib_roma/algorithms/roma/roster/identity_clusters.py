"""Label-free clusters of the old agents' identities, for a start search with few options.

Why: the parallel start search (`parallel_start_search.py`) can afford only a few options
when many agents join at once (its least-squares estimate needs more blocks than unknowns).
The shared layers know every old identity; agents of one type act alike. So the old
agents' behaviour vectors (`RoMA._identity_vectors`: one observer's action probabilities
wearing each agent's own parameters, on the same observations) are split into ``k``
clusters by k-medoids, and each cluster's medoid — a real agent's identity, which the frozen
layers were trained with, not an average of several — becomes one option. No team label or
type field is read: only what each identity does.
"""

from __future__ import annotations

import numpy as np

#: Least mean silhouette at which the old agents count as clustered (`clustered_options`).
MIN_SILHOUETTE = 0.5


def silhouette(vectors: dict[str, np.ndarray], centres: list[str]) -> float:
    """Mean silhouette of the clusters around ``centres`` (each vector to its nearest);
    a singleton cluster scores 0, as usual."""
    ids = sorted(vectors)
    x = np.stack([np.asarray(vectors[i], dtype=np.float64).ravel() for i in ids])
    dist = np.linalg.norm(x[:, None] - x[None, :], axis=-1)
    label = dist[:, [ids.index(c) for c in centres]].argmin(axis=1)
    scores = []
    for i in range(len(ids)):
        same = (label == label[i]) & (np.arange(len(ids)) != i)
        if not same.any():
            scores.append(0.0)
            continue
        a = dist[i, same].mean()
        b = min(dist[i, label == other].mean() for other in set(label) if other != label[i])
        scores.append((b - a) / max(a, b))
    return float(np.mean(scores))


def clustered_options(vectors: dict[str, np.ndarray], limit: int) -> list[str] | None:
    """The medoids of the clearest clustering of the old agents with 2 to ``limit``
    clusters (highest mean silhouette, fewer clusters on ties), or None when none reaches
    `MIN_SILHOUETTE` (no clear structure: the caller keeps every agent as an option)."""
    best, best_score = None, MIN_SILHOUETTE
    for k in range(2, min(limit, len(vectors) - 1) + 1):
        centres = medoids(vectors, k)
        score = silhouette(vectors, centres)
        if score > best_score + 1e-9:
            best, best_score = centres, score
    return best


def medoids(vectors: dict[str, np.ndarray], k: int) -> list[str]:
    """The ids of ``k`` medoids of ``vectors`` (PAM: greedy build, then swaps while the
    total distance to the nearest medoid falls). Deterministic: ties go to the earlier id
    in sorted order. ``k >= len(vectors)`` returns every id."""
    if k < 1:
        raise ValueError(f"k={k!r} is not allowed; it must be >= 1")
    ids = sorted(vectors)
    if k >= len(ids):
        return ids
    x = np.stack([np.asarray(vectors[i], dtype=np.float64).ravel() for i in ids])
    dist = np.linalg.norm(x[:, None] - x[None, :], axis=-1)

    def cost(chosen):
        return dist[:, chosen].min(axis=1).sum()

    chosen: list[int] = []
    for _ in range(k):                    # build: each step the best next medoid
        rest = [i for i in range(len(ids)) if i not in chosen]
        chosen.append(min(rest, key=lambda i: (cost(chosen + [i]), i)))
    improved = True
    while improved:                       # swap: any medoid for any non-medoid
        improved = False
        best = cost(chosen)
        for pos in range(k):
            for cand in range(len(ids)):
                if cand in chosen:
                    continue
                trial = chosen[:pos] + [cand] + chosen[pos + 1:]
                if cost(trial) < best - 1e-12:
                    chosen, best, improved = trial, cost(trial), True
    return [ids[i] for i in sorted(chosen)]
