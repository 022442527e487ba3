"""mrsuspension: semi-active vehicle suspensions with magnetorheological dampers.

One symbolic model, three consumers: a quarter car and a damper compose into
one CasADi DAE (:mod:`mrsuspension.vehicle`), which is simulated with IDAS
(:func:`simulate`), fitted to measured force, and driven by controllers.
Every consumer integrates through one kernel (:mod:`mrsuspension.integrate`).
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

__all__ = ["DAE", "Variable", "Parameter", "Parameters", "ParameterError", "PresetError",
           "QuarterCar", "QuarterCarModel", "quarter_car", "catalogue", "damper",
           "load_damper", "load_vehicle", "list_presets", "bump", "step", "flat", "random_road",
           "iso8608", "road", "simulate", "SimulationResult", "SimulationError", "Kernel", "time_grid"]
