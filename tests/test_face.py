"""The library's face: the jobs reachable from ``import mrsuspension as ms``."""

import subprocess
import sys

import pytest

import mrsuspension as ms

FACE = {"closed_loop": "mrsuspension.control.feedback", "controller": "mrsuspension.control.registry",
        "linearize": "mrsuspension.control.linear", "lqr": "mrsuspension.control.linear",
        "mpc": "mrsuspension.control.mpc", "predict": "mrsuspension.identify.fitting", "read": "mrsuspension.identify.data",
        "sine_tests": "mrsuspension.identify.data", "random_test": "mrsuspension.identify.synthetic",
        "held_out": "mrsuspension.identify.validation", "held_out_in_time": "mrsuspension.identify.validation",
        "tune": "mrsuspension.control.tuning", "nmpc": "mrsuspension.control.nmpc",
        "front": "mrsuspension.control.pareto", "FrontResult": "mrsuspension.control.pareto",
        "simulate": "mrsuspension.simulation.simulator", "loops": "mrsuspension.simulation.hysteresis",
        "compare": "mrsuspension.control.comparison", "fit": "mrsuspension.identify.fitting",
        "load_damper": "mrsuspension.model.presets", "load_vehicle": "mrsuspension.model.presets",
        "synthetic": "mrsuspension.identify.synthetic"}


def test_the_machinery_is_not_on_the_face():
    """The steppers and compiled blocks are the library's own business:
    ``ms.Kernel`` was on the face and is not; a submodule still is
    reachable by its path."""
    for name in ("Kernel", "fixed_step", "FixedLoop", "BLOCK_SIZES"):
        assert name not in ms.__all__
        with pytest.raises(AttributeError):
            getattr(ms, name)
    assert ms.simulation.stepper.Kernel.__name__ == "Kernel"


@pytest.mark.parametrize("name", sorted(FACE))
def test_each_job_is_on_the_face_and_is_the_modules_own(name):
    import importlib
    assert getattr(ms, name) is getattr(importlib.import_module(FACE[name]), name)
    assert name in ms.__all__ and name in dir(ms)


def test_the_face_costs_nothing_at_import_and_unknown_names_are_refused():
    code = ("import sys, mrsuspension as ms; "
            "print(any(m in sys.modules for m in ('mrsuspension.identify.fitting', 'mrsuspension.control.mpc', "
            "'mrsuspension.identify.validation')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        ms.nope  # noqa: B018


def test_a_module_import_still_gives_the_module():
    import mrsuspension.identify.fitting as fit_module
    assert hasattr(fit_module, "FitResult") and callable(ms.predict)


def test_the_command_line_starts_without_casadi_and_the_face_still_has_everything():
    """The command's signal handling is in place before the heavy imports:
    ``mrsuspension.cli`` loads no CasADi; the face's names and submodules
    are there on first use, in a fresh interpreter."""
    code = ("import sys, mrsuspension.cli; print('casadi' in sys.modules); "
            "import mrsuspension as ms; print(ms.roads.Bump.__name__, callable(ms.simulate), "
            "ms.simulate.__module__, ms.DAE.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "Bump", "True", "mrsuspension.simulation.simulator", "DAE"], out


def test_every_error_the_library_raises_on_purpose_has_one_base():
    """Each exception class defined in the package derives from
    ``ms.MRSuspensionError`` and keeps its builtin kind (refusals are
    ``ValueError``, solver failures ``RuntimeError``)."""
    import importlib
    import inspect
    import pkgutil
    found = {}
    for info in pkgutil.walk_packages(ms.__path__, "mrsuspension."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and issubclass(obj, Exception) and not issubclass(obj, Warning)
                    and obj.__module__ == info.name):
                found[f"{info.name}.{name}"] = obj
    assert len(found) >= 10, sorted(found)
    outside = sorted(k for k, c in found.items() if not issubclass(c, ms.MRSuspensionError))
    assert outside == [], outside
    for name in ("SimulationError", "FitError", "MPCError"):
        assert issubclass(getattr(ms, name), RuntimeError), name
    for name in ("BadInput", "ParameterError", "PresetError"):
        assert issubclass(getattr(ms, name), ValueError), name
