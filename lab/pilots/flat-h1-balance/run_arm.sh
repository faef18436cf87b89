#!/usr/bin/env bash
# One arm of the Flat-H1 balance pilot: the reproduction recipe at the pilot scale
# (config/flat-h1-pilot.yaml) with the arm's overrides (arms.md).
# Usage: bash lab/pilots/flat-h1-balance/run_arm.sh <arm> [overrides...]
# Resumable: rerun the same line after an interruption. PILOT_OUT: where results/ and runs/
# go (default: this folder), so that a frozen copy of the code (a git worktree) can run the
# arms while the working tree changes.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
out="${PILOT_OUT:-$here}"
cd "$root"
source scripts/setup_env.sh
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"  # this tree's tkoop, not the installed one
arm="$1"; shift
python recipes/reproduce/reproduce.py --config-dir "$here/config" --config-name flat-h1-pilot \
  out_dir="$out/results/$arm" runs_dir="$out/runs/$arm" "$@"
