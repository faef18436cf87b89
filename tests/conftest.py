"""Test set-up: point the model sources at ../shared/robots when the caller has not."""

from __future__ import annotations

import os
import pathlib

import pytest

_SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "robots"
if "MENAGERIE_ROOT" not in os.environ and (_SHARED / "menagerie").is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_SHARED / "menagerie")
if "TKOOP_ANYMAL_D_URDF" not in os.environ and (_SHARED / "anybotics_anymal_d").is_dir():
    os.environ["TKOOP_ANYMAL_D_URDF"] = str(_SHARED / "anybotics_anymal_d")
os.environ.setdefault("WANDB_MODE", "offline")
# TorchRL's MultiSyncCollector waits for its workers without a bound by default; read at
# import: a worker that never reports fails its test after 10 min instead of stalling CI
os.environ.setdefault("MAX_IDLE_COUNT", "600")
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless clips; read when mujoco is imported

ALL_ROBOTS = ("go2", "a1", "anymal_d", "h1", "g1")


@pytest.fixture(scope="session")
def anymal_urdf() -> pathlib.Path:
    path = pathlib.Path(os.environ["TKOOP_ANYMAL_D_URDF"]) / "anymal.urdf"
    assert path.is_file(), f"ANYmal D URDF not found at {path}"
    return path
