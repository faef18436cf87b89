#!/usr/bin/env bash
# The pilot's arms in their fixed order (arms.md), one after another on one core, from the
# frozen worktree /work/pilot; each arm is resumable, so rerunning this script after an
# interruption finishes what is left. A1 starts from A0's T(0) (the same model: T(0) does not
# depend on the change), so only its tracking and later iterations are redone.
set -uo pipefail
pilot=/work/pilot/lab/pilots/flat-h1-balance
export PILOT_OUT=/work/main/lab/pilots/flat-h1-balance
logs=$PILOT_OUT/logs
run() { local arm=$1; shift
  if [ -f "$PILOT_OUT/results/$arm/metrics.json" ]; then echo "$arm done"; return; fi
  bash $pilot/run_arm.sh "$arm" "$@" > "$logs/$arm.log" 2>&1 || echo "$arm failed" >> "$logs/queue.log"
  echo "$arm finished $(date -u +%T)" >> "$logs/queue.log"; }
seed_t0() { local from=$1 to=$2  # the same T(0): copy its model, not its tracking
  mkdir -p "$PILOT_OUT/runs/$to/incremental/models"
  [ -f "$PILOT_OUT/runs/$to/incremental/models/T0.pt" ] || \
    cp "$PILOT_OUT/runs/$from/incremental/models/T0.pt" "$PILOT_OUT/runs/$to/incremental/models/"; }
ARMS_FILE=${ARMS_FILE:-$PILOT_OUT/queue.txt}
while read -r arm from overrides; do
  [ -z "$arm" ] || [[ "$arm" == \#* ]] && continue
  [ "$from" != "-" ] && seed_t0 "$from" "$arm"
  # shellcheck disable=SC2086
  run "$arm" $overrides
done < "$ARMS_FILE"
