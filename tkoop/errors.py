"""The library's error hierarchy.

Every error raised on purpose by tkoop derives from :class:`TkoopError`, so a
caller can catch the library's own failures apart from bugs. Each message
names the problem and what to do about it.
"""

from __future__ import annotations


class TkoopError(Exception):
    """Base class of every error tkoop raises on purpose."""


class TkoopConfigError(TkoopError, ValueError):
    """A configuration or argument is invalid (unknown robot, bad shape, bad range)."""


class TkoopDataError(TkoopError, ValueError):
    """A dataset or tensor input is unusable (NaN states, corrupt or truncated file)."""


class TkoopModelError(TkoopError, RuntimeError):
    """A robot model or learned model cannot be built or loaded (missing file, bad asset)."""


class TkoopSolverError(TkoopError, RuntimeError):
    """A solver failed or was given a degenerate problem."""


class TkoopSimulationError(TkoopError, RuntimeError):
    """The physics simulation cannot go on (e.g. every robot diverged at once)."""


__all__ = [
    "TkoopConfigError",
    "TkoopDataError",
    "TkoopError",
    "TkoopModelError",
    "TkoopSimulationError",
    "TkoopSolverError",
]
