"""Dahl dampers: the Dahl friction model (thesis eq. 3.24-3.25) and the
modified Dahl model of Zhou and Qu (eq. 3.26-3.27 with 3.18a, 3.18c).

Dahl's friction law with exponent 1 (eq. 3.20), normalised as in eq. 3.23,
drives a dimensionless hysteretic variable ``z`` with the stroke::

    z' = rho (v - |v| z)

Written against displacement, ``dz/dx = rho (1 - z sign(v))``: ``z`` relaxes
toward ``sign(v)`` over a stroke of about ``1/rho``, and ``|z| <= 1`` holds
for all time once it holds at the start. The thesis writes the same rate
as ``sigma x' (1 - z sgn(x'))`` in eq. 3.27.

Smoothing and the bound on ``z``
--------------------------------
``|v|`` becomes ``v tanh(v / eps)`` (:func:`~.base.smooth_abs`), which is
slightly below ``|v|`` near a velocity reversal, and there ``z`` may pass 1
by a little. At a reversal with relative acceleration ``A`` the overshoot
is at most about ``rho eps**2 pi**2 / (24 A)``: integrate
``dz/dx <= rho (1 - tanh(v/eps))`` over the last stretch of stroke before
the reversal, where ``|dx| = v dv / A``, and use
``integral_0^inf s (1 - tanh s) ds = pi**2 / 24``. On the sine rig
``a sin(w t)``, ``A = a w**2``. The overshoot vanishes as ``eps**2``.
"""

from __future__ import annotations

import math

from ..model.dae import Variable
from ..model.parameters import ParameterSpec
from .base import CommandSpec, Damper, DamperEquations, smooth_abs

__all__ = ["Dahl", "ModifiedDahl", "dahl_rate"]

INF = math.inf


def dahl_rate(z, qdot, rho, v_eps):
    """``dz/dt = rho (q' - |q'| z)`` with the smooth ``|q'|`` of scale ``v_eps`` [m/s]."""
    return rho * (qdot - smooth_abs(qdot, v_eps) * z)


class Dahl(Damper):
    """Dahl friction damper (thesis eq. 3.24-3.25).

    ``F = fc(u) z`` [N] with ``fc(u) = fc_a + fc_b u`` and
    ``z' = rho (v - |v| z)``.

    Model parameters (SI):

    * ``rho`` [1/m]: inverse of the stroke over which the friction force
      builds up (``rho = sigma / fc`` of eq. 3.23, ``sigma`` the rest
      stiffness [N/m]);
    * ``fc_a`` [N]: Coulomb force at zero command (``fc`` of eq. 3.25);
    * ``fc_b`` [N per command unit]: Coulomb force per unit command
      (default 0). The thesis has no command dependence for this model;
      the linear law mirrors eq. 3.18a so that a controller can drive it.

    State: ``z`` [dimensionless], the normalised friction force, zero at rest
    (virgin state), ``|z| <= 1`` (see the module notes for the smoothed
    model). The model has no viscous term; it dissipates ``fc`` times the
    area of the ``z``-``x`` loop per cycle.

    A default fit frees every parameter.
    """

    model = "dahl"
    title = "Dahl friction model"
    reference = ("thesis eq. 3.20-3.25; Dahl, 'Solid friction damping of mechanical vibrations', "
                 "AIAA J. 14(12) 1976")
    parameter_specs = (
        ParameterSpec("rho", "1/m", "inverse build-up stroke of the friction force (sigma / fc)"),
        ParameterSpec("fc_a", "N", "Coulomb force at zero command"),
        ParameterSpec("fc_b", "N/{u}", "Coulomb force per unit command", default=0.0),
    )
    states = (Variable("z", "", "normalised Dahl friction variable, |z| <= 1"),)
    default_command = CommandSpec("none")

    def equations(self, x, v, u, s, w, p):
        fc = p["fc_a"] + p["fc_b"] * u
        z = s["z"]
        return DamperEquations(force=fc * z, rates=[dahl_rate(z, v, p["rho"], self.smoothing)],
                               residuals=[])

    def rest_state(self, x, command):
        return {"z": 0.0}


class ModifiedDahl(Damper):
    """Modified Dahl damper of Zhou and Qu (thesis eq. 3.26-3.27, 3.18a, 3.18c).

    With the filtered command ``u`` (``u' = -eta (u - v_cmd)``, the filter of
    eq. 3.19 that the thesis's parameter set includes through ``eta``)::

        c0(u) = c0a + c0b u                       (eq. 3.18c)
        Fc(u) = fc_a + fc_b u                     (eq. 3.18a, alpha -> Fc)
        F     = k0 x + c0(u) v + Fc(u) z - f0     (eq. 3.26)
        z'    = sigma (v - |v| z)                 (eq. 3.27)

    Model parameters (SI), with the thesis's names
    ``[C0a, C0b, alpha_a, alpha_b, k0, sigma, f0, eta]``:

    * ``c0a`` [N s/m] (``C0a``): viscous damping at zero command;
    * ``c0b`` [N s/(m V)] (``C0b``): viscous damping per unit command;
    * ``fc_a`` [N] (``alpha_a``): Coulomb force at zero command;
    * ``fc_b`` [N/V] (``alpha_b``): Coulomb force per unit command;
    * ``k0`` [N/m]: linear stiffness;
    * ``sigma`` [1/m]: shape of the hysteresis loop (inverse build-up stroke);
    * ``f0`` [N]: force from seals and measurement bias, *subtracted* as in
      eq. 3.26; may be negative;
    * ``eta`` [1/s]: bandwidth of the command filter.

    (The command unit is V for the default command; a current-driven
    parameter set uses A.) The thesis writes ``alpha`` for the Coulomb force;
    here it is ``fc`` so as not to suggest the N/m of Bouc-Wen's ``alpha``.

    States: ``z`` [dimensionless], ``u_filtered`` [command unit].

    The class default command is a voltage with no identified range
    (``CommandSpec("voltage", None, None)``): the thesis's Table 4-3 is missing, so the range belongs
    to whatever parameter set is used; give it with ``command=`` or in the
    preset's ``[command]`` table.

    A default fit frees every parameter but ``eta`` when no test's command changes within the test (the
    filtered command then starts at the command and stays there: ``eta`` leaves no trace in the force).
    ``f0`` is the offset, so no spring preload is fitted beside it.
    """

    model = "modified-dahl"
    title = "Modified Dahl (Zhou and Qu)"
    reference = ("thesis eq. 3.26-3.27 with 3.18a, 3.18c, 3.19; Zhou, Nielsen and Qu, J. Sound Vib. "
                 "296(1-2) 2006 (thesis ref. 83)")
    parameter_specs = (
        ParameterSpec("c0a", "N s/m", "viscous damping at zero command (C0a)"),
        ParameterSpec("c0b", "N s/(m {u})", "viscous damping per unit command (C0b)"),
        ParameterSpec("fc_a", "N", "Coulomb force at zero command (alpha_a)"),
        ParameterSpec("fc_b", "N/{u}", "Coulomb force per unit command (alpha_b)"),
        ParameterSpec("k0", "N/m", "linear stiffness"),
        ParameterSpec("sigma", "1/m", "Dahl loop shape: inverse build-up stroke of the Coulomb force"),
        ParameterSpec("f0", "N", "seal force and measurement bias (subtracted)", min=-INF),
        ParameterSpec("eta", "1/s", "bandwidth of the first-order command filter", min=1e-12),
    )
    states = (
        Variable("z", "", "normalised Dahl friction variable, |z| <= 1"),
        Variable("u_filtered", "{u}", "command after the first-order filter (eq. 3.19)"),
    )
    default_command = CommandSpec("voltage", None, None)
    command_dynamics = ("eta",)

    def equations(self, x, v, u, s, w, p):
        uf, z = s["u_filtered"], s["z"]
        c0 = p["c0a"] + p["c0b"] * uf
        fc = p["fc_a"] + p["fc_b"] * uf
        force = p["k0"] * x + c0 * v + fc * z - p["f0"]
        return DamperEquations(force=force,
                               rates=[dahl_rate(z, v, p["sigma"], self.smoothing), -p["eta"] * (uf - u)],
                               residuals=[])

    def rest_state(self, x, command):
        # At rest z' = 0 for any z: take the virgin state; the filter sits at the command.
        return {"z": 0.0, "u_filtered": command}
