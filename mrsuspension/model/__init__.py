"""The model: symbolic DAEs with named, unit-carrying variables
(:mod:`~mrsuspension.model.dae`), parameters with bounds and a fixed flag
(:mod:`~mrsuspension.model.parameters`), the quarter car that composes a
damper (:mod:`~mrsuspension.model.vehicle`), and the presets that load both
from ``models/`` (:mod:`~mrsuspension.model.presets`). The damper models
themselves are in :mod:`mrsuspension.dampers`, the roads in
:mod:`mrsuspension.roads`."""

from .._lazy import submodules

__getattr__ = submodules(__name__)
