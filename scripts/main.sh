#!/usr/bin/env bash
# The main job: the Flat-Go2 reproduction (five methods, two ablations, replay and ppo rows,
# plain protocol and push sweep) at the small scale, about 10 minutes on 2 CPU cores, from
# the committed walking policy. Extra arguments are hydra overrides, e.g.
#   bash scripts/main.sh --config-name flat-go2   # the CPU scale: about 7 core-hours a seed
#   bash scripts/main.sh --config-name flat-a1    # any suite: flat-anymal-d, rough-go2, ...
set -euo pipefail
source "$(dirname "$0")/setup_env.sh"
cd "$(dirname "$0")/.."
if [ "$#" -eq 0 ]; then
  set -- --config-name flat-go2-small
fi
python recipes/reproduce/reproduce.py "$@"
