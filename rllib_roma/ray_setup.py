"""One `ray.init` for every script: a local Ray of a given size, or a running cluster.

Why: ``ray.init(num_cpus=2)`` raises "When connecting to an existing cluster, num_cpus and
num_gpus must not be provided" (`ray/_private/worker.py`, `init`) as soon as ``RAY_ADDRESS``
points at a cluster. Every script of this repository goes through `init_ray`, so each of
them runs on a laptop and on a cluster unchanged.
"""

from __future__ import annotations

import os

#: `ray.init` arguments that only size or configure a Ray started here; a running cluster
#: already has its resources (`ray/_private/worker.py` rejects them when connecting).
LOCAL_ONLY = ("num_cpus", "num_gpus", "resources", "object_store_memory", "labels",
              "_system_config")


def cluster_address(address: str | None = None) -> str | None:
    """The cluster to connect to: ``address``, else ``RAY_ADDRESS``, else None (local)."""
    return address or os.environ.get("RAY_ADDRESS") or None


def init_ray(address: str | None = None, **kwargs):
    """Starts a local Ray with ``kwargs`` (``num_cpus=2``, ...), or connects to the cluster
    at ``address`` / ``RAY_ADDRESS`` ignoring the local-only sizes. Does nothing when Ray is
    up already. Returns the `ray` module."""
    import ray

    kwargs.setdefault("include_dashboard", False)
    if ray.is_initialized():
        return ray
    address = cluster_address(address)
    if address is None:
        ray.init(**kwargs)
    else:
        ray.init(address=address, **{k: v for k, v in kwargs.items() if k not in LOCAL_ONLY})
    return ray
