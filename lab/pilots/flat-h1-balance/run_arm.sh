#!/usr/bin/env bash
# One arm of the Flat-H1 balance pilot: the reproduction recipe at the pilot scale
# (config/flat-h1-pilot.yaml) with the arm's overrides (arms.md).
# Usage: bash lab/pilots/flat-h1-balance/run_arm.sh <arm> [overrides...]
# Resumable: rerun the same line after an interruption.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here/../../.."
source scripts/setup_env.sh
arm="$1"; shift
python recipes/reproduce/reproduce.py --config-dir "$here/config" --config-name flat-h1-pilot \
  out_dir="$here/results/$arm" runs_dir="$here/runs/$arm" "$@"
