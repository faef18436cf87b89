# The items of a row-queue file (lab/queue/row_queue.sh), shared by row_queue.sh and
# carry_queue.sh. Each line of a queue file:
# `<seed> <out_dir> <row>[,<row>...] [<config>] [after=<commit>]`; `#` comments.

queue_open() {  # "$1" the queue file (default flat-go2-cpu.txt): cd to the repository root,
  # set QUEUE (exit 2 if it is missing), install/activate the environment, make runs/queue
  cd "$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)" || exit 1
  QUEUE="${1:-lab/queue/queues/flat-go2-cpu.txt}"
  [ -f "$QUEUE" ] || { echo "no queue file $QUEUE" >&2; exit 2; }
  source scripts/setup_env.sh
  set +e  # setup_env.sh sets -e; the callers read each call's exit status themselves
  mkdir -p runs/queue
}

missing() {  # prints the rows of "$2" (comma-separated) not yet in "$1"/metrics.json, or,
  # with "$3" a commit (an item's after=), written by code older than it
  python lab/queue/queue_rows.py missing "$1" "$2" ${3:+--after "$3"}
}

queue_options() {  # "$1" "$2": the columns after an item's rows -> ITEM_CONFIG, ITEM_AFTER
  # (`[<config>] [after=<commit>]`: a config name, and/or the commit before which its rows
  # are stale and run again)
  ITEM_CONFIG="" ITEM_AFTER=""
  local column
  for column in "$@"; do
    case "$column" in
      after=*) ITEM_AFTER="${column#after=}" ;;
      ?*) ITEM_CONFIG="$column" ;;
    esac
  done
}

queue_item_name() {  # "$1" seed, "$2" rows, "$3" config, "$4" after (may be empty) -> the
  # lock/log name
  local seed="$1" rows="$2" config="${3:-}" after="${4:-}"
  echo "${config:+$config-}${seed}-${rows//,/+}${after:+-after-$after}"
}

queue_unfinished_dirs() {  # the out_dirs of queue "$1" with an item still missing rows
  # (fails when an item's rows cannot be read, rather than count it done)
  local seed out rows config after need
  while read -r seed out rows config after; do
    case "$seed" in ''|'#'*) continue ;; esac
    queue_options "$config" "$after"
    need="$(missing "$out" "$rows" "$ITEM_AFTER")" || exit 1  # the pipeline's subshell
    [ -n "$need" ] && echo "$out"
  done <"$1" | awk '!seen[$0]++'
}

queue_dir_items() {  # queue "$1"'s unfinished items writing to out_dir "$2", a line each:
  # "<name> <rows still missing, comma-separated>" (fails when an item's rows cannot be read)
  local seed out rows config after need
  while read -r seed out rows config after; do
    case "$seed" in ''|'#'*) continue ;; esac
    [ "$out" = "$2" ] || continue
    queue_options "$config" "$after"
    need="$(missing "$out" "$rows" "$ITEM_AFTER")" || return 1
    [ -n "$need" ] && echo "$(queue_item_name "$seed" "$rows" "$ITEM_CONFIG" "$ITEM_AFTER") $need"
  done <"$1"
  return 0
}

queue_item_names() {  # the names of queue "$1"'s unfinished items writing to out_dir "$2"
  # (fails when an item's rows cannot be read)
  local items
  items="$(queue_dir_items "$1" "$2")" || return 1
  [ -z "$items" ] || cut -d' ' -f1 <<<"$items"
}

queue_carry_file() {  # out_dir "$1" -> where carry_queue.sh packs its runs/
  local slug="${1%/}"  # TKOOP_QUEUE_CARRY_DIR: another folder (the tests use one)
  echo "${TKOOP_QUEUE_CARRY_DIR:-checkpoints/queue}/${slug//\//-}.runs.tar"
}
