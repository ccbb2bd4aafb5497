#!/usr/bin/env bash
# The baselines' parity sweep (issue 10): one seed, Finding Home 2g2r, 2000 episodes, each
# point a separate learn_fixed_team.py run, all in parallel. MATD3Attention: learning rate
# (actor = critic) 3e-4 / 1e-3 (default) / 3e-3; MAAC: tau 1e-3 (default) / 3e-3 / 1e-2.
# Results: benchmarks/results/sweep/*.json (+ PNG); summary: python benchmarks/sweep_summary.py
set -euo pipefail
cd "$(dirname "$0")/.."
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
run() {  # name, extra args...
  local name=$1; shift
  .venv/bin/python benchmarks/learn_fixed_team.py --seeds 0 --episodes "${EPISODES:-2000}" \
    --eval-every 250 --pp-episodes 0 --out "benchmarks/results/sweep/$name.json" "$@" \
    > "benchmarks/results/sweep/.$name.log" 2>&1 &
}
run matd3att_lr3e-4 --algos MATD3Attention --lr 3e-4
run matd3att_lr1e-3 --algos MATD3Attention --lr 1e-3
run matd3att_lr3e-3 --algos MATD3Attention --lr 3e-3
run maac_tau1e-3 --algos MAAC --tau 1e-3
run maac_tau3e-3 --algos MAAC --tau 3e-3
run maac_tau1e-2 --algos MAAC --tau 1e-2
wait
