"""Runs the reproduction as a recipe of its own: ``reproduce.py`` as ``__main__`` with
default overrides for the keys the command line leaves unset (recipes/incremental,
recipes/mpc_learning)."""

from __future__ import annotations

import pathlib
import runpy
import sys


def run_reproduction(defaults: dict[str, str]) -> None:
    """``defaults``: config key -> hydra override (``key=value``), used unless given."""
    given = {arg.split("=", 1)[0] for arg in sys.argv[1:] if "=" in arg}
    extra = [override for key, override in defaults.items() if key not in given]
    sys.argv = [sys.argv[0], *extra, *sys.argv[1:]]
    script = pathlib.Path(__file__).resolve().parent / "reproduce.py"
    sys.path.insert(0, str(script.parent))  # its sibling modules, as when run directly
    runpy.run_path(str(script), run_name="__main__")
