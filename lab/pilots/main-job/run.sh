#!/usr/bin/env bash
# One candidate of the main-job pilot (plan.md) at one thread. PILOT_OUT: where results/,
# runs/ and data/ go (default: this folder), so a frozen worktree can run it.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
out="${PILOT_OUT:-$here}"
cd "$root"
source scripts/setup_env.sh
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
arm="$1"; shift
case "$arm" in
  M1) set -- "datasets.overrides=['initial.num_trajectories=512','references.num_trajectories=384','references.num_envs=384','scale=small']" \
        train.epochs="[50,40]" clip.references=1 "$@" ;;
  *) echo "unknown candidate $arm" >&2; exit 2 ;;
esac
python recipes/reproduce/reproduce.py --config-name flat-go2-small threads=1 \
  out_dir="$out/results/$arm" runs_dir="$out/runs/$arm" datasets.out_dir="$out/data/$arm" "$@"
