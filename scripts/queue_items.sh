# The items of a row-queue file (scripts/row_queue.sh), shared by row_queue.sh and
# carry_queue.sh. Each line of a queue file: `<seed> <out_dir> <row>[,<row>...] [<config>]`;
# `#` comments.

queue_open() {  # "$1" the queue file (default flat-go2-cpu.txt): cd to the repository root,
  # set QUEUE (exit 2 if it is missing), install/activate the environment, make runs/queue
  cd "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || exit 1
  QUEUE="${1:-scripts/queues/flat-go2-cpu.txt}"
  [ -f "$QUEUE" ] || { echo "no queue file $QUEUE" >&2; exit 2; }
  source scripts/setup_env.sh
  set +e  # setup_env.sh sets -e; the callers read each call's exit status themselves
  mkdir -p runs/queue
}

missing() {  # prints the rows of "$2" (comma-separated) not yet in "$1"/metrics.json
  python - "$1" "$2" <<'EOF'
import json, pathlib, sys
path = pathlib.Path(sys.argv[1]) / "metrics.json"
have = set(json.loads(path.read_text())["rows"]) if path.exists() else set()
print(",".join(r for r in sys.argv[2].split(",") if r not in have))
EOF
}

queue_item_name() {  # "$1" seed, "$2" rows, "$3" config (may be empty) -> the lock/log name
  local seed="$1" rows="$2" config="${3:-}"
  echo "${config:+$config-}${seed}-${rows//,/+}"
}

queue_unfinished_dirs() {  # the out_dirs of queue "$1" with an item still missing rows
  local seed out rows config
  while read -r seed out rows config; do
    case "$seed" in ''|'#'*) continue ;; esac
    [ -n "$(missing "$out" "$rows")" ] && echo "$out"
  done <"$1" | awk '!seen[$0]++'
}

queue_item_names() {  # the names of queue "$1"'s unfinished items writing to out_dir "$2"
  local seed out rows config
  while read -r seed out rows config; do
    case "$seed" in ''|'#'*) continue ;; esac
    [ "$out" = "$2" ] && [ -n "$(missing "$out" "$rows")" ] \
      && queue_item_name "$seed" "$rows" "$config"
  done <"$1"
}

queue_carry_file() {  # out_dir "$1" -> where carry_queue.sh packs its runs/
  local slug="${1%/}"  # TKOOP_QUEUE_CARRY_DIR: another folder (the tests use one)
  echo "${TKOOP_QUEUE_CARRY_DIR:-checkpoints/queue}/${slug//\//-}.runs.tar"
}
