"""The examples in the public docstrings run and print what they say."""

from __future__ import annotations

import doctest
import importlib
import pathlib
import sys

import pytest

MODULES = ["tkoop.control.mpc", "tkoop.control.condensed", "tkoop.metrics.tracking",
           "tkoop.models.koopman", "tkoop.incremental", "tkoop.data.sampler",
           "tkoop.envs.kinematics", "tkoop.models.least_squares"]
RECIPE_MODULES = [("reproduce", "reproduce_settings"), ("reproduce", "reproduce_ranks")]
ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize(("recipe", "name"), RECIPE_MODULES)
def test_recipe_docstring_examples(recipe: str, name: str, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "recipes" / recipe))
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
    sys.modules.pop(name, None)
