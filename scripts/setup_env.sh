#!/usr/bin/env bash
# Installs tkoop and its dependencies into .venv (idempotent) and points MENAGERIE_ROOT and
# TKOOP_ANYMAL_D_URDF at ../shared/robots when that folder exists and they are unset.
# Source it: `source scripts/setup_env.sh`.
set -e
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$ROOT/.venv/bin/python" ]; then
  python3 -m venv "$ROOT/.venv"
fi
# torch is pinned (==2.13.0) in pyproject.toml: pip takes the CPU wheel on disk.
if ! "$ROOT/.venv/bin/python" -c "import tkoop, torchrl, mujoco, cvxpylayers, scipy, threadpoolctl, imageio_ffmpeg, pandas, tabulate, ruff, pre_commit, xdist, ray, hydra_plugins.hydra_joblib_launcher" >/dev/null 2>&1; then
  "$ROOT/.venv/bin/pip" install -q --upgrade pip
  "$ROOT/.venv/bin/pip" install -q "torch==2.13.0"
  "$ROOT/.venv/bin/pip" install -q -c "$ROOT/scripts/constraints.txt" -e "$ROOT[test]"
fi
SHARED="$ROOT/../shared/robots"
if [ -z "${MENAGERIE_ROOT:-}" ] && [ -d "$SHARED/menagerie" ]; then
  export MENAGERIE_ROOT="$SHARED/menagerie"
fi
if [ -z "${TKOOP_ANYMAL_D_URDF:-}" ] && [ -d "$SHARED/anybotics_anymal_d" ]; then
  export TKOOP_ANYMAL_D_URDF="$SHARED/anybotics_anymal_d"
fi
export WANDB_MODE="${WANDB_MODE:-offline}"
export PATH="$ROOT/.venv/bin:$PATH"
