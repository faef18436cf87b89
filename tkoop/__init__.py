"""tkoop: Koopman world models with linear MPC for legged robots, as TorchRL components."""

from tkoop.errors import (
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
