"""A recipe script imported as a module by its path (its functions tested without running
it), without editing ``sys.path``."""

from __future__ import annotations

import importlib.util
import pathlib
from types import ModuleType

RECIPES = pathlib.Path(__file__).resolve().parents[1] / "recipes"


def recipe_module(path: str) -> ModuleType:
    """``recipes/<path>`` (e.g. ``ppo/evaluate.py``) loaded as a module of its own name."""
    file = RECIPES / path
    spec = importlib.util.spec_from_file_location(f"recipe_{file.parent.name}_{file.stem}", file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
