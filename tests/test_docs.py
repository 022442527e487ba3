"""The Examples in the public docstrings run, and print what they say."""

from __future__ import annotations

import doctest
import importlib
import warnings

import pytest

MODULES = ["mrsuspension.simulation.simulator", "mrsuspension.identify.fitting", "mrsuspension.control.laws"]


@pytest.mark.parametrize("name", MODULES)
def test_the_docstring_examples_run_as_written(name):
    module = importlib.import_module(name)  # the module, not the function the package exports by its name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
