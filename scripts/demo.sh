#!/usr/bin/env bash
# Fresh machine -> installed package -> the main job (README). Python 3.11 required.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q -e . 2>&1 | grep -v "^WARNING: Location" || true
exec .venv/bin/python examples/demo.py "$@"
