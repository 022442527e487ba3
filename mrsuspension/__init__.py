"""mrsuspension: semi-active vehicle suspensions with magnetorheological dampers.

One symbolic model, three consumers: a quarter car and a damper compose into
one CasADi DAE (:mod:`mrsuspension.vehicle`), which is simulated with IDAS
(:func:`simulate`), fitted to measured force, and driven by controllers.
Two integrators serve them (:mod:`mrsuspension.integrate`): the adaptive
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
#: notebook pays only for what it uses. ``fit``, ``compare`` and ``loops``
#: are not here yet: their modules have their names, and a package
#: attribute cannot be both (``import mrsuspension.fit as F`` would then
#: give the function).
_LAZY = {
    "MRSuspensionError": ".checks", "BadInput": ".checks",
    "DAE": ".dae", "Variable": ".dae", "catalogue": ".dampers", "damper": ".dampers",
    "Kernel": ".integrate", "SimulationError": ".integrate",
    "Parameter": ".parameters", "ParameterError": ".parameters", "Parameters": ".parameters",
    "PresetError": ".presets", "FitError": ".fit", "MPCError": ".control.mpc", "list_presets": ".presets", "load_damper": ".presets",
    "load_vehicle": ".presets", "quarter_car": ".presets",
    "bump": ".roads", "flat": ".roads", "iso8608": ".roads", "random_road": ".roads", "road": ".roads",
    "step": ".roads",
    "SimulationResult": ".simulation", "simulate": ".simulation", "time_grid": ".simulation",
    "QuarterCar": ".vehicle", "QuarterCarModel": ".vehicle",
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
    if name.isidentifier() and not name.startswith("_"):
        # a submodule by its name (ms.roads.Bump), as when the face imported them all
        import importlib
        import importlib.util
        if importlib.util.find_spec(f"{__name__}.{name}") is not None:
            return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'mrsuspension' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

__all__ = [*_LAZY]
