"""mrsuspension: semi-active vehicle suspensions with magnetorheological dampers.

One symbolic model, three consumers: a quarter car and a damper compose into
one CasADi DAE (:mod:`mrsuspension.vehicle`), which is simulated with IDAS
(:func:`simulate`), fitted to measured force, and driven by controllers.
Two integrators serve them (:mod:`mrsuspension.integrate`): the adaptive
kernel (IDAS/CVODES) for simulations and loops, and a compiled fixed-step
SDIRK for the closed loop and the fit, whose Jacobians need a step that
does not change with the parameters.
"""

from .dae import DAE, Variable
from .dampers import catalogue, damper
from .integrate import Kernel, SimulationError
from .parameters import Parameter, ParameterError, Parameters
from .presets import PresetError, list_presets, load_damper, load_vehicle, quarter_car
from .roads import bump, flat, iso8608, random_road, road, step
from .simulate import SimulationResult, simulate, time_grid
from .vehicle import QuarterCar, QuarterCarModel

__version__ = "0.1.0"

#: More of the library's face, imported when first used (``ms.closed_loop``,
#: ``ms.predict``...): ``import mrsuspension`` stays as cheap as the CLI's
#: start-up needs. ``fit``, ``compare`` and ``loops`` are not here yet: their
#: modules have their names, and a package attribute cannot be both (``import
#: mrsuspension.fit as F`` would then give the function).
_LAZY = {
    "closed_loop": ".control.closed_loop", "controller": ".control.laws", "linearize": ".control.linear",
    "lqr": ".control.linear", "mpc": ".control.mpc", "predict": ".fit", "read": ".datasets",
    "sine_tests": ".datasets", "random_test": ".datasets", "held_out": ".validation",
    "held_out_in_time": ".validation", "tune": ".control.tuning", "nmpc": ".control.nmpc",
    "front": ".control.front", "FrontResult": ".control.front",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mrsuspension' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

__all__ = ["DAE", "Variable", "Parameter", "Parameters", "ParameterError", "PresetError",
           "QuarterCar", "QuarterCarModel", "quarter_car", "catalogue", "damper",
           "load_damper", "load_vehicle", "list_presets", "bump", "step", "flat", "random_road",
           "iso8608", "road", "simulate", "SimulationResult", "SimulationError", "Kernel", "time_grid",
           *_LAZY]
