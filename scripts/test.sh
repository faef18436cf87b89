#!/usr/bin/env bash
# The whole test suite (what CI runs): one pytest-xdist worker a core, each at one thread
# (two workers at two threads each on two cores slow each other down).
set -euo pipefail
source "$(dirname "$0")/setup_env.sh"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
python -m pytest -q -n auto --dist worksteal --durations=25 "$@"
