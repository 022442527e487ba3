"""Ideal force devices: the references that MR control is measured against.

Neither has MR dynamics; the command is the force itself [N].

* :class:`IdealActive` delivers any commanded force, also one that puts
  energy in (an active actuator). With an LQR law it is the ideal active
  reference of a controller comparison.
* :class:`IdealSemiActive` delivers the commanded force where it dissipates
  (force and extension rate of the same sign) and no force where it would
  not, with a linear ramp over relative velocities below ``smoothing``.
  It can never do positive work: ``F v >= 0`` at every instant, exactly, not
  only at the controller's samples. That is the bound of semi-active
  control (Karnopp's "ideal semi-active damper").
"""

from __future__ import annotations

import casadi as ca

from .base import CommandSpec, Damper, DamperEquations

__all__ = ["IdealActive", "IdealSemiActive"]


class IdealActive(Damper):
    """An ideal force actuator: ``F = u`` [N], the command.

    Positive forces resist extension (the damper convention): the body feels
    ``-F`` and the wheel ``+F``.
    """

    model = "ideal-active"
    title = "Ideal active force actuator"
    reference = "reference device (no MR dynamics)"
    parameter_specs = ()
    default_command = CommandSpec("force", None, None)

    def equations(self, x, v, u, s, w, p):
        return DamperEquations(force=u, rates=[], residuals=[])


class IdealSemiActive(Damper):
    """An ideal semi-active device: the commanded force where it dissipates.

    ``F = max(u, 0) clip(v / eps, 0, 1) + min(u, 0) clip(-v / eps, 0, 1)``
    with ``u`` the commanded force [N], ``v`` the extension rate [m/s] and
    ``eps`` the damper's ``smoothing`` [m/s]. Each term is zero unless ``u``
    and ``v`` have the same sign, so ``F v >= 0`` everywhere; the ramp keeps
    the force continuous in ``v`` (the solver would otherwise have to find
    each switch). Where the command asks for a force that would put energy
    in, the device gives the least force it can: none.
    """

    model = "ideal-semi-active"
    title = "Ideal semi-active damper"
    reference = "Karnopp, Crosby and Harwood 1974 (reference device, no MR dynamics)"
    parameter_specs = ()
    default_command = CommandSpec("force", None, None)
    instantaneously_dissipative = True

    def equations(self, x, v, u, s, w, p):
        eps = self.smoothing
        ramp_up = ca.fmin(ca.fmax(v / eps, 0), 1)
        ramp_down = ca.fmin(ca.fmax(-v / eps, 0), 1)
        return DamperEquations(force=ca.fmax(u, 0) * ramp_up + ca.fmin(u, 0) * ramp_down, rates=[], residuals=[])
