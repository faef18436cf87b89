"""Test set-up of the lab's tests (not collected by a plain ``pytest``: run
``pytest lab/tests``): point the model sources at ../shared/robots when the caller has not."""

from __future__ import annotations

import os
import pathlib

_SHARED = pathlib.Path(__file__).resolve().parents[3] / "shared" / "robots"
if "MENAGERIE_ROOT" not in os.environ and (_SHARED / "menagerie").is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_SHARED / "menagerie")
if "TKOOP_ANYMAL_D_URDF" not in os.environ and (_SHARED / "anybotics_anymal_d").is_dir():
    os.environ["TKOOP_ANYMAL_D_URDF"] = str(_SHARED / "anybotics_anymal_d")
os.environ.setdefault("WANDB_MODE", "offline")
