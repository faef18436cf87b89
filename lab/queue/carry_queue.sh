#!/usr/bin/env bash
# Carries the unfinished items of a row queue (lab/queue/row_queue.sh) to a later sitting: a
# fresh checkout has no `runs/` (not committed), so an item longer than a sitting would start
# again from nothing every time. For each out_dir of QUEUE_FILE with an item still missing
# rows, this packs `<out_dir>/runs` (models, partial trainings, D_incre, records: the state a
# stopped call resumes from, docs/recipes/reproduce.md "Resuming") into
# `checkpoints/queue/<out_dir with / as ->.runs.tar` (temporary file, then rename), to be
# committed; row_queue.sh unpacks it into an out_dir that has no `runs/` before the item
# runs, and deletes it once every item of that out_dir is done.
#
#     bash lab/queue/carry_queue.sh [QUEUE_FILE]   # default: lab/queue/queues/flat-go2-cpu.txt
#
# Refused while an item of the queue runs (its lock is held): stop the queue first (kill its
# process group, `kill -- -<pid>`; a stopped call loses at most one epoch). The datasets under
# `data/` are not carried: the next sitting rebuilds them, equal to rounding (reproduce.md,
# "Across machines and sittings"). Left out too, to keep the tar small (Flat-G1 after T(0):
# 213 of its runs/' 222 MB, `du -sh`): each chain's tracking caches (`<chain>/tracking/`,
# re-tracked from the saved models when needed: seeded, the same numbers) and each chain's
# D_incre (`increments/`, 200 MB on Flat-Go2 after T(1): the resumed chain rebuilds it from
# its saved models, tracking the increment references again, `IncrementalLearner.run`), and
# the stale runs a rerun set aside (`runs/<chain>.before-<commit>`, lab/queue/queue_rows.py).
# The rows' `runs/tracking/` is kept for the rows still to run: a protocol tracked there (its
# `.partial.pt`) can be half an hour of a shooting MPC (NNDM on ANYmal-D: 10 s a step); the
# caches of rows already in `metrics.json` are left out (a later call reads those rows from
# `metrics.json`; a reference row's cache holds its trajectories, 31 MB each on Flat-H1).
# Left out as well: the models of every chain that no unfinished item writing to the out_dir
# (in this queue or any committed one) reads, i.e. of rows already in `metrics.json` (a
# baseline's model is 3-7 MB; their records stay); the ablations read Algorithm 1's T(0).
set -uo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/queue_items.sh"
queue_open "${1:-}"  # cd to the repository root, QUEUE, the environment
mkdir -p "${TKOOP_QUEUE_CARRY_DIR:-checkpoints/queue}"

unfinished="$(queue_unfinished_dirs "$QUEUE")" \
  || { echo "cannot read the rows of $QUEUE's items (see above)" >&2; exit 4; }
for out in $unfinished; do
  names="$(queue_item_names "$QUEUE" "$out")" || exit 4
  for name in $names; do
    if ! flock -n "runs/queue/$name.lock" true 2>/dev/null; then
      echo "item $name is running (its lock runs/queue/$name.lock is held): stop the queue" \
           "first, then carry" >&2
      exit 3
    fi
  done
done
needed_rows() {  # "$1" out_dir: the rows still missing of every queue's items writing there,
  # comma-separated (fails when an item's rows cannot be read)
  local queue items
  for queue in "$QUEUE" lab/queue/queues/*.txt; do
    items="$(queue_dir_items "$queue" "$1")" || return 1
    [ -z "$items" ] || cut -d' ' -f2 <<<"$items"
  done | paste -sd,
}
slim_excludes() {  # "$1" out_dir, "$2" its needed rows: tar --exclude options for what a
  # resumed call rebuilds or no item reads
  python - "$1" "$2" <<'EOF'
import pathlib, sys
from tkoop.experiment.rows import CHAINS, ROWS
rows = {r for r in sys.argv[2].split(",") if r}
needed = {ROWS[r].chain for r in rows} - {None}
if any(CHAINS[c].method == "incremental" for c in needed):  # the ablations' shared T(0)
    needed.add("incremental")
for chain in sorted(p for p in (pathlib.Path(sys.argv[1]) / "runs").iterdir() if p.is_dir()):
    if chain.name == "tracking":  # the rows' caches: kept for the rows still to run
        for cache in sorted(chain.glob("*.pt")):
            key = cache.name.removesuffix(".pt")
            if key.endswith(".partial"):  # a row stopped midway: kept
                continue
            # "<row>" (a reference row) or "[<tuning>-]<chain>-T<j>" (tracking.py's keys)
            row_chain = key.rsplit("-T", 1)[0].split("-")[-1] if "-T" in key else None
            if (key in ROWS and ROWS[key].chain is None and key not in rows
                    or row_chain in CHAINS and row_chain not in needed):
                print(f"--exclude=runs/tracking/{cache.name}")  # its row is done
        continue
    if ".before-" in chain.name:  # stale runs set aside by a rerun (queue_rows.py)
        print(f"--exclude=runs/{chain.name}")
        continue
    print(f"--exclude=runs/{chain.name}/tracking")
    if chain.name in CHAINS and chain.name not in needed:  # its rows are all done
        print(f"--exclude=runs/{chain.name}/models")
    print(f"--exclude=runs/{chain.name}/increments")  # rebuilt on resume (see above)
EOF
}

carried=0
for out in $unfinished; do
  [ -d "$out/runs" ] || continue
  dest="$(queue_carry_file "$out")"
  rows="$(needed_rows "$out")" || exit 4
  excludes=()
  listed="$(slim_excludes "$out" "$rows")" || exit 4
  [ -z "$listed" ] || mapfile -t excludes <<<"$listed"
  tar -C "$out" "${excludes[@]}" -cf "$dest.tmp" runs && mv "$dest.tmp" "$dest" \
    || { rm -f "$dest.tmp"; exit 1; }
  echo "carried $out/runs -> $dest ($(du -h "$dest" | cut -f1))"
  carried=$((carried + 1))
done
echo "queue $QUEUE: $carried out_dir(s) carried; commit ${TKOOP_QUEUE_CARRY_DIR:-checkpoints/queue}/"
