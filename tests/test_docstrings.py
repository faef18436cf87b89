"""The examples in the public docstrings run and print what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["tkoop.control.mpc", "tkoop.control.condensed", "tkoop.metrics.tracking",
           "tkoop.models.koopman", "tkoop.algorithms.incremental", "tkoop.data.sampler",
           "tkoop.envs.kinematics", "tkoop.models.least_squares", "tkoop.experiment.settings"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

