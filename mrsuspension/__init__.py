"""mrsuspension: semi-active vehicle suspensions with magnetorheological dampers.

One symbolic model, three consumers: a quarter car and a damper compose into
one CasADi DAE (:mod:`mrsuspension.model.vehicle`), which is simulated with IDAS
(:func:`simulate`), fitted to measured force, and driven by controllers.
Two integrators serve them (:mod:`mrsuspension.simulation.stepper`): the adaptive
kernel (IDAS/CVODES) for simulations and loops, and a compiled fixed-step
SDIRK for the closed loop and the fit, whose Jacobians need a step that
does not change with the parameters.
"""

__version__ = "0.1.0"

#: The library's face, each name imported from its module when first used
#: (``ms.simulate``, ``ms.closed_loop``...): ``import mrsuspension`` loads
#: neither CasADi nor numpy, so the command line installs its Ctrl-C and
#: SIGTERM handling within milliseconds of starting, before the heavy
#: imports (a signal during them ends the command as any other), and a
#: notebook pays only for what it uses. The modules are nouns
#: (``identify.fitting``, ``control.comparison``, ``simulation.hysteresis``),
#: so ``ms.fit``, ``ms.compare`` and ``ms.loops`` are the functions.
from ._lazy import submodules as _submodules  # noqa: E402  (imports nothing heavy)

_submodule = _submodules(__name__)

_LAZY = {
    # errors, all under MRSuspensionError
    "MRSuspensionError": ".checks", "BadInput": ".checks", "SimulationError": ".simulation.stepper",
    "ParameterError": ".model.parameters", "PresetError": ".model.presets", "FitError": ".identify.fitting",
    "DatasetError": ".identify.data", "MPCError": ".control.mpc",
    # the model
    "DAE": ".model.dae", "Variable": ".model.dae", "Parameter": ".model.parameters",
    "Parameters": ".model.parameters", "QuarterCar": ".model.vehicle", "QuarterCarModel": ".model.vehicle",
    "catalogue": ".dampers", "damper": ".dampers",
    "list_presets": ".model.presets", "load_damper": ".model.presets", "load_vehicle": ".model.presets",
    "quarter_car": ".model.presets",
    "bump": ".roads", "flat": ".roads", "iso8608": ".roads", "random_road": ".roads", "road": ".roads",
    "step": ".roads",
    # simulation
    "simulate": ".simulation.simulator", "SimulationResult": ".simulation.simulator",
    "time_grid": ".simulation.simulator", "loops": ".simulation.hysteresis", "loop": ".simulation.hysteresis",
    # identification
    "read": ".identify.data", "sine_tests": ".identify.data", "random_test": ".identify.synthetic",
    "synthetic": ".identify.synthetic", "fit": ".identify.fitting", "predict": ".identify.fitting",
    "FitResult": ".identify.fitting", "held_out": ".identify.validation",
    "held_out_in_time": ".identify.validation",
    # control
    "controller": ".control.registry", "linearize": ".control.linear", "lqr": ".control.linear",
    "mpc": ".control.mpc", "nmpc": ".control.nmpc", "closed_loop": ".control.feedback",
    "ClosedLoopResult": ".control.feedback", "compare": ".control.comparison",
    "Comparison": ".control.comparison", "tune": ".control.tuning", "TuneResult": ".control.tuning",
    "front": ".control.pareto", "fronts": ".control.pareto", "FrontResult": ".control.pareto",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    # a subpackage or module by its name (ms.roads.bump, ms.model.presets)
    return _submodule(name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

__all__ = [*_LAZY]
