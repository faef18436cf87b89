#!/usr/bin/env bash
# One call of the convergence plan (plan.md), at one thread, from the tree this script is
# in (a frozen worktree): run.sh <suite> <seed> <call 1|2|3>. Resumable: the same command
# again picks up the datasets, chains (per epoch) and rows where they stopped.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
cd "$root"
source scripts/setup_env.sh
export PYTHONPATH="$root" OMP_NUM_THREADS=1
suite="$1" seed="$2" call="$3"
case "$call" in
  1) rows="[incremental,incremental_t0]" refs="[]" ;;
  2) rows="[dkuc]" refs="[replay,ppo]" ;;
  3) rows="[no_data_increment,no_dim_increment,dkrl,dkac,nndm]" refs="[]" ;;
  *) echo "call is 1, 2 or 3 (plan.md)" >&2; exit 2 ;;
esac
python recipes/reproduce/reproduce.py --config-name "$suite" seed="$seed" threads=1 \
  out_dir="results/$suite/cpu-converge/seed$seed" datasets.out_dir="data/$suite/cpu" \
  algorithm.max_iterations=6 algorithm.stop_at_convergence=true \
  "rows=$rows" "reference_rows=$refs" clip.enabled=false
