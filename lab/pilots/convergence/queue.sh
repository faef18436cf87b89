#!/usr/bin/env bash
# The plan's calls for one core, in the plan's order, each resumable: queue.sh <core 1|2>.
# Core 1 takes Flat-ANYmal-D, core 2 Rough-Go2 (seeds 0, 1, 2; call 1 then call 2 of each
# seed). Running it again skips what finished (each call's rows exist) and resumes the rest.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
case "$1" in
  1) suite=flat-anymal-d ;;
  2) suite=rough-go2 ;;
  *) echo "core is 1 or 2" >&2; exit 2 ;;
esac
for seed in 0 1 2; do
  for call in 1 2; do
    echo "== $suite seed $seed call $call: $(date -u +%FT%TZ)"
    bash "$here/run.sh" "$suite" "$seed" "$call"
  done
done
