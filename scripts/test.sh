#!/usr/bin/env bash
# Fresh machine -> installed package with dev extras -> the whole test suite (README, CI).
# Fails when pytest ran no test (exit code 5) instead of passing silently.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then "$PY" -m venv .venv || exit 1; fi
.venv/bin/python -m pip install -q -e ".[dev]" 2>&1 | grep -v "^WARNING: Location"
[ "${PIPESTATUS[0]}" -eq 0 ] || { echo "install failed"; exit 1; }
# Every Ray node and driver on 127.0.0.1 (tests/conftest.py sets it too, for plain pytest).
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
# Two pytest workers (pytest-xdist), each with its own Ray (num_cpus=2, conftest.py): most
# tests leave one core idle while they wait on an actor or train in one process, so two
# workers take about 2/3 of one's time on 2 cores. PYTEST_WORKERS=0 runs in one process;
# a -n given here as an argument wins.
.venv/bin/python -m pytest -n "${PYTEST_WORKERS:-2}" --dist worksteal "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing on purpose (a green run must execute tests)"
  exit 1
fi
exit "$rc"
