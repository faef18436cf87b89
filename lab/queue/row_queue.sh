#!/usr/bin/env bash
# Adds the rows still missing from a CPU-scale reproduction, one call per queue item, in the
# fixed order of QUEUE_FILE (written before any of its results were read), across sittings.
#
#     bash lab/queue/row_queue.sh [QUEUE_FILE]     # default: lab/queue/queues/flat-go2-cpu.txt
#
# Each line of the queue file: `<seed> <out_dir> <row>[,<row>...] [<config>] [after=<commit>]`,
# `<config>` a reproduction config (`recipes/reproduce/config/`, default flat-go2); the
# reference rows (replay, ppo) go to `reference_rows`, the others to `rows`. An item is done
# when every one of its rows is in `<out_dir>/metrics.json`; with `after=<commit>`, when each
# was also written by code that contains <commit> (the `commit` a reproduction records on
# each row): a rerun after a fix, whose stale runs are first set aside
# (`lab/queue/queue_rows.py set-aside`: the old models are not resumed). A running item holds
# a lock (`runs/queue/[<config>-]<seed>-<rows>[-after-<commit>].lock`), so a second copy of
# this script on the other
# core takes the next free item and the two never run the same call. A call stopped midway
# resumes from its committed iterations (`docs/recipes/reproduce.md`, "Rows added in a later
# sitting"). One thread per call (two copies fill two cores); logs beside the locks
# (`runs/queue/[<config>-]<seed>-<rows>.log`).
# An item longer than a sitting carries to the next one: stop the queue, then
# `bash lab/queue/carry_queue.sh QUEUE_FILE` packs each unfinished out_dir's runs/ into
# checkpoints/queue/ (commit it); this script unpacks it into an out_dir without runs/
# before the item runs, and removes it once every item of that out_dir is done.
# TKOOP_QUEUE_DRY_RUN=1: write each call to its log instead of running it.
set -uo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/queue_items.sh"
queue_open "${1:-}"  # cd to the repository root, QUEUE, the environment
export OMP_WAIT_POLICY=PASSIVE

row_args() {  # "$1" (comma-separated rows) -> "rows=[...] reference_rows=[...]"
  local learned=() reference=() all=() row
  IFS=, read -ra all <<<"$1"
  for row in "${all[@]}"; do
    case "$row" in replay|ppo) reference+=("$row") ;; *) learned+=("$row") ;; esac
  done
  local IFS=,
  echo "rows=[${learned[*]}] reference_rows=[${reference[*]}]"
}

drop_carried() {  # removes out_dir "$1"'s carried runs/ once every item writing there, in
  # this queue and every committed one, is done (two queues may share an out_dir)
  local carried queue names
  carried="$(queue_carry_file "$1")"
  [ -f "$carried" ] || return 0
  for queue in "$QUEUE" lab/queue/queues/*.txt; do
    names="$(queue_item_names "$queue" "$1")" || return 0  # unreadable: keep it
    [ -z "$names" ] || return 0
  done
  rm -f "$carried" && echo "every item of $1 is done: removed $carried (commit it)"
}

while read -r seed out rows config after; do
  case "$seed" in ''|'#'*) continue ;; esac
  queue_options "$config" "$after"
  config="$ITEM_CONFIG" after="$ITEM_AFTER"
  need="$(missing "$out" "$rows" "$after")" || { echo "cannot read $out's rows" >&2; exit 4; }
  [ -n "$need" ] || { drop_carried "$out"; continue; }
  name="$(queue_item_name "$seed" "$rows" "$config" "$after")"
  exec 9>"runs/queue/$name.lock"
  if ! flock -n 9; then echo "skip $name: running elsewhere"; continue; fi
  echo "=== $(date -u +%FT%TZ) $name -> $out"
  carried="$(queue_carry_file "$out")"
  if [ -f "$carried" ]; then  # an earlier sitting's (carry_queue.sh), into a fresh checkout
    (  # one copy restores an out_dir at a time; unpacked aside, then renamed (atomic)
      flock 8
      if [ ! -d "$out/runs" ]; then
        rm -rf "$out/.runs.restoring" && mkdir -p "$out/.runs.restoring" \
          && tar -C "$out/.runs.restoring" -xf "$carried" \
          && mv "$out/.runs.restoring/runs" "$out/runs" && rmdir "$out/.runs.restoring" \
          && echo "restored $out/runs from $carried"
      fi
    ) 8>"runs/queue/$(basename "$carried").lock" || exit 1
  fi
  if [ -n "$after" ]; then  # a rerun: its stale models and caches moved aside, not resumed
    python lab/queue/queue_rows.py set-aside "$out" "$rows" --after "$after" || exit 4
  fi
  read -r learned reference <<<"$(row_args "$rows")"
  ${TKOOP_QUEUE_DRY_RUN:+echo} python recipes/reproduce/reproduce.py \
      --config-name "${config:-flat-go2}" seed="$seed" out_dir="$out" threads=1 \
      clip.enabled=false "$learned" "$reference" \
      hydra.run.dir="runs/hydra/queue-$name" </dev/null >"runs/queue/$name.log" 2>&1
  rc=$?
  flock -u 9
  echo "=== $(date -u +%FT%TZ) $name rc=$rc (log runs/queue/$name.log)"
  [ "$rc" -eq 0 ] || exit "$rc"
  if [ -n "$after" ] && [ -z "${TKOOP_QUEUE_DRY_RUN:-}" ] \
      && [ -n "$(missing "$out" "$rows" "$after")" ]; then  # else it would rerun forever
    echo "$name ran but its rows still count as older than $after: the reproduction" \
         "recorded no commit (not a git checkout?); see runs/queue/$name.log" >&2
    exit 5
  fi
  drop_carried "$out"
done <"$QUEUE"
echo "queue $QUEUE: nothing left to run here"
