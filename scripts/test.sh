#!/usr/bin/env bash
# The whole test suite (what CI runs).
set -euo pipefail
source "$(dirname "$0")/setup_env.sh"
python -m pytest -q --durations=25 "$@"
