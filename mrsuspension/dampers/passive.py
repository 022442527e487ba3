"""Passive linear viscous damper, ``F = c v`` (the ``C_b`` of thesis eq. 3.1)."""

from __future__ import annotations

from ..model.parameters import ParameterSpec
from .base import CommandSpec, Damper, DamperEquations

__all__ = ["Passive"]


class Passive(Damper):
    """Linear viscous damper.

    ``F = c v`` [N] with ``c`` [N s/m]. It has no command and no states. In a
    quarter car it *is* the suspension damping: the car adds no second
    ``C_b`` in parallel (see :class:`~mrsuspension.model.vehicle.QuarterCar`).
    """

    model = "passive"
    title = "Passive linear viscous damper"
    reference = "thesis eq. 3.1 (C_b)"
    parameter_specs = (ParameterSpec("c", "N s/m", "viscous damping coefficient"),)
    default_command = CommandSpec("none")
    instantaneously_dissipative = True

    def equations(self, x, v, u, s, w, p):
        return DamperEquations(force=p["c"] * v, rates=[], residuals=[])

    def rest_state(self, x, command):
        return {}
