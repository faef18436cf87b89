"""tkoop: Koopman world models with linear MPC for legged robots, as TorchRL components."""

import os as _os

# Headless offscreen rendering (clips) through EGL unless the user chose a backend or has a
# display; MuJoCo reads MUJOCO_GL once, when it is first imported.
if "MUJOCO_GL" not in _os.environ and not (_os.environ.get("DISPLAY")
                                           or _os.environ.get("WAYLAND_DISPLAY")):
    _os.environ["MUJOCO_GL"] = "egl"

from tkoop.errors import (  # noqa: E402
    TkoopConfigError,
    TkoopDataError,
    TkoopError,
    TkoopModelError,
    TkoopSimulationError,
    TkoopSolverError,
)

__version__ = "0.1.0"

__all__ = [
    "TkoopConfigError", "TkoopDataError", "TkoopError", "TkoopModelError",
    "TkoopSimulationError", "TkoopSolverError", "__version__",
]
