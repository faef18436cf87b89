#!/usr/bin/env bash
# The main job on its embedded default. Until the method lands (see CHANGELOG), this is the
# foundation demo: build the Go2 env, hold the standing pose, print throughput.
set -euo pipefail
source "$(dirname "$0")/setup_env.sh"
python -m tkoop.demo "$@"
