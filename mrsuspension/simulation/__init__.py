"""Simulation: the steppers (:mod:`~mrsuspension.simulation.stepper`: IDAS or
CVODES with error control, and a compiled fixed-step SDIRK), the fixed
step's compiled blocks (:mod:`~mrsuspension.simulation.blocks`), their native
compilation (:mod:`~mrsuspension.simulation.native`), the quarter car over
a road (:mod:`~mrsuspension.simulation.simulator`, ``ms.simulate``), the
damper's force-displacement loops (:mod:`~mrsuspension.simulation.hysteresis`,
``ms.loops``) and the ride metrics (:mod:`~mrsuspension.simulation.metrics`)."""

from .._lazy import submodules

__getattr__ = submodules(__name__)
