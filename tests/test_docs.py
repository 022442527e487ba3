"""The Examples in the public docstrings run, and print what they say."""

from __future__ import annotations

import doctest
import importlib
import warnings

import pytest

MODULES = ["mrsuspension.simulation.simulator", "mrsuspension.identify.fitting", "mrsuspension.control.laws",
           "mrsuspension.roads"]


@pytest.mark.parametrize("name", MODULES)
def test_the_docstring_examples_run_as_written(name):
    module = importlib.import_module(name)  # the module, not the function the package exports by its name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0


#: The library's face (``ms.<name>``): each has an Example that runs.
FACE = ["simulate", "loops", "closed_loop", "controller", "compare", "linearize", "lqr", "mpc", "fit", "predict",
        "read", "sine_tests", "load_damper", "load_vehicle", "tune", "front", "nmpc", "held_out", "held_out_in_time",
        "bump", "step", "flat", "random_road", "iso8608", "road", "catalogue", "damper", "list_presets", "synthetic",
        "random_test", "quarter_car", "loop", "time_grid", "fronts"]


@pytest.mark.parametrize("name", FACE)
def test_each_function_of_the_face_has_an_example_that_runs(name):
    import mrsuspension as ms
    function = getattr(ms, name)
    tests = doctest.DocTestFinder(recurse=False).find(function, name, globs={"ms": ms})
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for test in tests:
            runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0, f"ms.{name} has no example that runs"
    assert result.failed == 0
