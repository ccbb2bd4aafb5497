#!/usr/bin/env bash
# The baselines' parity sweep (issue 10): one seed, Finding Home 2g2r, 2000 episodes, each
# point a separate benchmarks.learn_fixed_team run, all in parallel. MATD3Attention: learning rate
# (actor = critic) 3e-4 / 1e-3 / 3e-3 / 1e-2; MAAC: tau 1e-3 (MAAC's) / 3e-3 / 1e-2 / 3e-2
# (the last of each added when the first three put the best at the edge).
#   bash benchmarks/studies/sweep_baselines.sh                              # every point
#   ONLY='lr1e-2|tau3e-2' bash benchmarks/studies/sweep_baselines.sh        # some points only
# Results: benchmarks/results/sweep/<point>.log/.json;
# summary: python -m benchmarks.studies.sweep_summary
set -euo pipefail
cd "$(dirname "$0")/../.."      # the repository root: `python -m benchmarks...` imports
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
run() {  # name, extra args...
  local name=$1; shift
  [[ "$name" =~ ${ONLY:-.} ]] || return 0
  .venv/bin/python -m benchmarks.learn_fixed_team --seeds 0 --episodes "${EPISODES:-2000}" \
    --eval-every 250 --pp-episodes 0 --out "benchmarks/results/sweep/$name.json" "$@" \
    > "benchmarks/results/sweep/$name.log" 2>&1 &
}
run matd3att_lr3e-4 --algos MATD3Attention --lr 3e-4
run matd3att_lr1e-3 --algos MATD3Attention --lr 1e-3
run matd3att_lr3e-3 --algos MATD3Attention --lr 3e-3
run matd3att_lr1e-2 --algos MATD3Attention --lr 1e-2
run maac_tau1e-3 --algos MAAC --tau 1e-3
run maac_tau3e-3 --algos MAAC --tau 3e-3
run maac_tau1e-2 --algos MAAC --tau 1e-2
run maac_tau3e-2 --algos MAAC --tau 3e-2
wait
