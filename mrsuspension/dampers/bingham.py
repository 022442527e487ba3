"""Bingham dampers: the simple Bingham model (thesis eq. 3.7, Stanway et al.)
and the extended Bingham model of Gamota and Filisko (eq. 3.10-3.11, as used
by Spencer, Dyke, Sain and Carlson 1997).

Simple Bingham
--------------
A Coulomb friction element in parallel with a viscous dashpot, plus an
offset::

    F = fc(u) sign(v) + c0 v + f0,      fc(u) = fc + fc_b u

The thesis varies ``fc`` by hand; the optional slope ``fc_b`` lets a
controller drive it through the command.

Extended Bingham (Gamota and Filisko)
-------------------------------------
Three elements in series between the damper ends (``x`` is the rod end,
``x1`` and ``x2`` internal nodes, the body end fixed)::

    body --[ Bingham: c0 || fc ]-- x1 --[ Kelvin-Voigt: k1 || c1 ]-- x2 --[ k2 ]-- x

One force is transmitted through the chain::

    F - f0 = k2 (x - x2) = k1 (x2 - x1) + c1 (x2' - x1') = c0 x1' + fc sign(x1')

and while ``|F - f0| <= fc`` the Bingham element sticks (``x1' = 0``). The
thesis's eq. 3.10-3.11 lost the stick/slip split and mix ``F0`` and ``f0``;
the form above is the mechanical arrangement Spencer et al. (1997) describe.

Smoothing the stick/slip switch
-------------------------------
Solved for its velocity, the Bingham element is a dead zone: ``x1' = 0``
while ``|F - f0| <= fc`` and ``x1' = (F - f0 - fc sign(F - f0)) / c0``
beyond. The model uses that explicit form with rounded corners
(:func:`bingham_velocity`, hyperbolas through :func:`~.base.positive_abs`
with force scale ``c0 eps``, ``eps`` = :attr:`~.base.Damper.smoothing`), so
the velocity is within ``eps / 2`` of the exact one and the model is an
ODE. The alternative, an internal algebraic velocity ``w`` solving ``c0 w +
fc tanh(w / eps) = F - f0``, has the same limit, but IDAS's Newton iteration
on that sigmoid residual fails at stick/slip transitions (a quarter car over
the standard bump stopped with IDA_CONV_FAIL at the default tolerances),
whereas the explicit form integrates even with ``eps = 1e-5`` m/s. In
"stick" the element creeps at about ``c0 eps**2 / fc``, which vanishes with
the smoothing.

The states are stretches, not node positions, so nothing drifts and the rest
state does not depend on ``x``: ``s1 = x - x2`` (series spring) and
``s2 = x2 - x1`` (Kelvin-Voigt element).
"""

from __future__ import annotations

import math

from ..model.dae import Variable
from ..model.parameters import ParameterError, ParameterSpec
from .base import CommandSpec, Damper, DamperEquations, positive_abs, smooth_sign

__all__ = ["Bingham", "ExtendedBingham", "bingham_velocity"]

INF = math.inf


def _ramp(y, eps):
    # Smooth max(y, 0): (y + sqrt(y**2 + eps**2)) / 2, slope strictly in (0, 1).
    return 0.5 * (y + positive_abs(y, eps))


def bingham_velocity(force, c0, fc, force_eps):
    """Velocity [m/s] of a Bingham element (dashpot ``c0`` parallel to Coulomb ``fc``)
    carrying ``force`` [N]: the smooth inverse of ``F = c0 w + fc sign(w)``.

    Exactly, ``w = 0`` for ``|F| <= fc`` and ``w = (F - fc sign F) / c0``
    beyond: a dead zone. Its corners are rounded with hyperbolas of force
    scale ``force_eps`` [N]::

        w = (ramp(F - fc) - ramp(-F - fc)) / c0,  ramp(y) = (y + sqrt(y**2 + e**2)) / 2

    which is strictly increasing in ``F``, odd, and within ``force_eps / (2 c0)``
    of the exact velocity everywhere.
    """
    return (_ramp(force - fc, force_eps) - _ramp(-force - fc, force_eps)) / c0


class Bingham(Damper):
    """Simple Bingham damper (thesis eq. 3.7).

    ``F = (fc + fc_b u) tanh(v / eps) + c0 v + f0`` [N], the smooth form of
    ``fc(u) sign(v) + c0 v + f0``; ``eps`` is :attr:`smoothing` [m/s].

    Model parameters (SI):

    * ``c0`` [N s/m]: viscous damping of the dashpot;
    * ``fc`` [N]: Coulomb (yield) force at zero command;
    * ``fc_b`` [N/V, N/A or N/1]: Coulomb force per unit command (default 0:
      the command has no effect);
    * ``f0`` [N]: force offset (accumulator, measurement bias); may be
      negative (default 0).

    No internal states. The law is memoryless, and ``(F - f0) v >= 0`` holds
    at every instant whenever ``fc + fc_b u >= 0``. The full force ``F``
    opposes the motion at every instant only when ``f0 = 0``: the instance
    attribute :attr:`instantaneously_dissipative` says which (the class
    attribute is ``False`` because no promise holds for every parameter set).

    A default fit frees every parameter: each enters the force linearly, and the tests at two commands or more
    separate the command's terms.
    """

    model = "bingham"
    title = "Simple Bingham (Coulomb friction parallel to a dashpot)"
    reference = "thesis eq. 3.7; Stanway, Sproston and Stevens, J. Electrostatics 20(2) 1987"
    parameter_specs = (
        ParameterSpec("c0", "N s/m", "viscous damping of the dashpot"),
        ParameterSpec("fc", "N", "Coulomb (yield) force at zero command"),
        ParameterSpec("fc_b", "N/{u}", "Coulomb force per unit command", default=0.0),
        ParameterSpec("f0", "N", "force offset (accumulator, bias)", min=-INF, default=0.0),
    )
    states = ()
    default_command = CommandSpec("none")
    instantaneously_dissipative = False

    def __init__(self, parameters=None, **kwargs):
        super().__init__(parameters, **kwargs)
        # Memoryless and odd in v apart from f0: F v >= 0 at every instant
        # exactly when there is no offset (and fc(u) >= 0, a condition on the
        # command, documented above).
        self.instantaneously_dissipative = self.parameters["f0"].value == 0.0

    def coulomb_force(self, command: float) -> float:
        """``fc + fc_b u`` [N] at a constant command."""
        p = self.parameters.valuesdict()
        return p["fc"] + p["fc_b"] * command

    def equations(self, x, v, u, s, w, p):
        fc = p["fc"] + p["fc_b"] * u
        force = fc * smooth_sign(v, self.smoothing) + p["c0"] * v + p["f0"]
        return DamperEquations(force=force, rates=[], residuals=[])

    def rest_state(self, x, command):
        return {}


class ExtendedBingham(Damper):
    """Extended Bingham damper of Gamota and Filisko (thesis eq. 3.10-3.11).

    A Bingham element (dashpot ``c0`` parallel to Coulomb ``fc(u) = fc +
    fc_b u``) in series with a Kelvin-Voigt element (``k1`` parallel to
    ``c1``) in series with a spring ``k2``; see the module notes. With
    ``eps`` = :attr:`smoothing`::

        w   = bingham_velocity(k2 s1, c0, fc(u), c0 eps)  (Bingham element, x1')
        d   = (k2 s1 - k1 s2) / c1                         (Kelvin-Voigt stretch rate)
        s1' = v - w - d
        s2' = d
        F   = k2 s1 + f0

    Model parameters (SI):

    * ``c0`` [N s/m]: dashpot of the Bingham element (post-yield damping),
      must be > 0;
    * ``c1`` [N s/m]: dashpot of the Kelvin-Voigt element, must be > 0;
    * ``k1`` [N/m]: spring of the Kelvin-Voigt element;
    * ``k2`` [N/m]: series spring (pre-yield stiffness), must be > 0;
    * ``fc`` [N]: Coulomb (yield) force at zero command;
    * ``fc_b`` [N per command unit]: Coulomb force per unit command (default 0);
    * ``f0`` [N]: force offset, may be negative (default 0).

    States: ``s1`` [m] = ``x - x2``, ``s2`` [m] = ``x2 - x1``; no internal
    algebraic variables.

    Limits: with ``k2 -> inf`` and the Kelvin-Voigt element rigid (``c1 ->
    inf`` or ``k1 -> inf``) it is the simple :class:`Bingham` with the same
    ``c0, fc, fc_b, f0``; when ``fc`` exceeds every force reached it never
    yields and is ``k2`` in series with the Kelvin-Voigt solid.

    A default fit frees every parameter; a direction the data leave flat (a stiff spring that no test
    excites) is held at its start value by the fit, which says so.
    """

    model = "bingham-extended"
    title = "Extended Bingham (Gamota and Filisko)"
    reference = ("thesis eq. 3.10-3.11; Gamota and Filisko, J. Rheol. 35(3) 1991; "
                 "Spencer, Dyke, Sain and Carlson, J. Eng. Mech. 123(3) 1997")
    parameter_specs = (
        ParameterSpec("c0", "N s/m", "dashpot of the Bingham element (post-yield damping)"),
        ParameterSpec("c1", "N s/m", "dashpot of the Kelvin-Voigt element"),
        ParameterSpec("k1", "N/m", "spring of the Kelvin-Voigt element"),
        # at most 1e9 N/m: a kN deflects it by a micrometre, below any rig's
        # resolution, so stiffer is the rigid limit; a fit left free ran k2 off
        # towards infinity (4e6 -> 1.6e11 N/m in 60 iterations, the force no
        # longer depending on it) instead of stopping there
        ParameterSpec("k2", "N/m", "series spring (pre-yield stiffness)", max=1e9),
        ParameterSpec("fc", "N", "Coulomb (yield) force at zero command"),
        ParameterSpec("fc_b", "N/{u}", "Coulomb force per unit command", default=0.0),
        ParameterSpec("f0", "N", "force offset (accumulator, bias)", min=-INF, default=0.0),
    )
    states = (
        Variable("s1", "m", "stretch of the series spring k2, x - x2"),
        Variable("s2", "m", "stretch of the Kelvin-Voigt element, x2 - x1"),
    )
    default_command = CommandSpec("none")
    # The springs store and return energy: F v < 0 happens within a cycle.
    instantaneously_dissipative = False

    def validate(self):
        p = self.parameters.valuesdict()
        where = f"damper {self.name}"
        if p["c1"] <= 0:
            raise ParameterError(f"{where}: parameter 'c1' must be positive (N s/m): the Kelvin-Voigt "
                                 f"stretch rate is (k2 s1 - k1 s2) / c1")
        if p["k2"] <= 0:
            raise ParameterError(f"{where}: parameter 'k2' must be positive (N/m): the force is "
                                 f"transmitted by the series spring, F = k2 s1 + f0")
        if p["c0"] <= 0:
            raise ParameterError(f"{where}: parameter 'c0' must be positive (N s/m): the Bingham "
                                 f"element's velocity beyond yield is (F - f0 - fc) / c0")

    def coulomb_force(self, command: float) -> float:
        """``fc + fc_b u`` [N] at a constant command."""
        p = self.parameters.valuesdict()
        return p["fc"] + p["fc_b"] * command

    def equations(self, x, v, u, s, w, p):
        fc = p["fc"] + p["fc_b"] * u
        s1, s2 = s["s1"], s["s2"]
        spring = p["k2"] * s1  # F - f0, carried by every element of the chain
        kv_rate = (spring - p["k1"] * s2) / p["c1"]
        wb = bingham_velocity(spring, p["c0"], fc, p["c0"] * self.smoothing)
        return DamperEquations(force=spring + p["f0"], rates=[v - wb - kv_rate, kv_rate], residuals=[])

    def rest_state(self, x, command):
        # Both springs relaxed: the chain carries no force and nothing moves.
        return {"s1": 0.0, "s2": 0.0}
