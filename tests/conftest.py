"""Shared fixtures. Ray starts at most once per test session (per pytest-xdist worker:
`scripts/test.sh` runs two), with 2 CPUs, and only for the tests that ask for it."""

import os
import warnings

import pytest

os.environ.setdefault("RAY_DEDUP_LOGS", "0")
# Ray binds every node to 127.0.0.1 instead of the outward interface (DEVELOPERS.md).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


@pytest.fixture(scope="session")
def ray_session():
    import ray

    # Workers must import test modules: functions defined in them (e.g. for
    # `foreach_env_runner`) are pickled by reference.
    tests_dir = os.path.dirname(os.path.abspath(__file__))
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True,
             logging_level="ERROR", log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": tests_dir}})
    yield ray
    ray.shutdown()


@pytest.fixture
def pettingzoo_checks():
    return run_pettingzoo_checks


def run_pettingzoo_checks(env_fn, num_cycles=60):
    """pettingzoo's parallel API and seed tests; only the one warning our reserved slots
    cause by design is tolerated (slots up to capacity are never all present)."""
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    expected = "No agents present but not all possible_agents are terminated or truncated"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env_fn(), num_cycles=num_cycles)
        parallel_seed_test(env_fn, num_cycles=num_cycles)
    unexpected = [str(w.message) for w in caught if expected not in str(w.message)]
    assert not unexpected, unexpected
