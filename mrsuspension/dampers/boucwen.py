"""Bouc-Wen dampers: simple (thesis eq. 3.13-3.14) and Spencer's modified model
(eq. 3.15-3.19, Spencer, Dyke, Sain and Carlson 1997).

The evolutionary variable follows the standard form (the thesis's eq. 3.13
has a stray ``|z|``)::

    z' = -gamma |q'| |z|**(n-1) z - beta q' |z|**n + A q'

with ``q'`` the velocity across the hysteretic element. For ``beta + gamma >
0`` and ``gamma >= |beta|``, ``|z|`` never exceeds
``(A / (beta + gamma))**(1/n)`` once inside that bound.
"""

from __future__ import annotations

import math

import casadi as ca

from ..model.dae import Variable
from ..model.parameters import ParameterError, ParameterSpec
from .base import CommandSpec, Damper, DamperEquations, positive_abs, smooth_abs
from .dahl import dahl_rate

__all__ = ["BoucWen", "ModifiedBoucWen", "ShearThinningBoucWen", "SaturatingBoucWen", "DahlBoucWen", "bouc_wen_rate", "z_bound"]

INF = math.inf


def z_bound(A: float, beta: float, gamma: float, n: float) -> float:
    """Bound on the Bouc-Wen variable, ``(A / (beta + gamma))**(1/n)`` (units of z)."""
    if beta + gamma <= 0:
        return INF
    return (A / (beta + gamma)) ** (1.0 / n)


def bouc_wen_rate(z, qdot, A, beta, gamma, n, v_eps, z_eps):
    """``dz/dt`` of the Bouc-Wen operator with smooth ``|q'|`` and ``|z|``.

    ``|z|`` enters through :func:`positive_abs` so that ``|z|**(n-1)`` keeps a
    finite derivative at ``z = 0`` for non-integer ``n``.
    """
    az = positive_abs(z, z_eps)
    return -gamma * smooth_abs(qdot, v_eps) * az ** (n - 1) * z - beta * qdot * az ** n + A * qdot


def _z_eps(A, beta, gamma, n):
    # A tiny fraction of the z bound: invisible in the force, keeps |z| smooth.
    bound = z_bound(A, beta, gamma, n)
    return 1e-6 * (bound if math.isfinite(bound) and bound > 0 else 1.0)


#: Why a default fit holds ``A``: ``z`` enters the force only as ``alpha z``
#: and its bound is ``(A / (beta + gamma))**(1/n)``, so scaling ``z`` by any
#: factor ``s`` (``A -> s A``... with ``alpha -> alpha / s``, ``gamma, beta ->
#: s**-n``) leaves the force unchanged: one of the four is redundant.
_SCALE_HOLD = ("the Bouc-Wen scale: A, alpha, gamma and beta have one redundant direction (z can be "
               "rescaled without changing the force)")

#: Why a default fit holds ``x0``: ``k (x - x0)`` is a stiffness ``k`` and an
#: offset force ``-k x0``; fitted as they are, ``x0`` is unconstrained once
#: ``k`` reaches 0 and trades against ``k`` otherwise. The fit starts from
#: the same force with the preload moved into the offset ``f0``
#: (:meth:`~Damper.offset_form`: ``x0 = 0``, ``f0 - k x0``), holds ``x0 = 0``
#: and frees ``f0``: at ``x0 = 0.143 m`` (Spencer's) against a 10 mm stroke,
#: ``k1``'s column would be 0.9999 parallel to ``f0``'s. Presets keep ``x0``.
_OFFSET_HOLD = ("the accumulator offset: k1 (x - x0) is a stiffness and an offset force; the fit holds x0 = 0 "
                "and frees f0 (the start's preload k1 x0 moved into f0)")

_SHAPE = (
    ParameterSpec("gamma", "m^-n", "Bouc-Wen shape parameter gamma (m^-2 for n = 2)", min=-INF),
    ParameterSpec("beta", "m^-n", "Bouc-Wen shape parameter beta (m^-2 for n = 2)", min=-INF),
    ParameterSpec("A", "", "Bouc-Wen shape parameter A"),
    ParameterSpec("n", "", "Bouc-Wen smoothness exponent n", min=1.0),
)


class BoucWen(Damper):
    """Simple Bouc-Wen damper (thesis eq. 3.13-3.14).

    ``F = c0 v + k0 (x - x0) + alpha z + f0`` with the Bouc-Wen ``z`` driven by
    ``v``. ``alpha`` and ``c0`` may depend linearly on the command as in eq.
    3.18 (``alpha = alpha_a + alpha_b u``, ``c0 = c0a + c0b u``); the ``b``
    terms default to zero (a constant-field model). ``f0`` (default 0) is
    the offset a fit frees in place of ``x0``.

    A default fit frees every parameter but ``A`` (the Bouc-Wen scale:
    ``z`` can be rescaled with ``alpha``, ``gamma`` and ``beta`` without
    changing the force), ``x0`` (``k0 (x - x0)`` is a stiffness and an
    offset: the fit frees ``k0`` and ``f0``) and ``n`` (it trades against
    ``gamma`` and ``beta``; freed, the fits of the shipped tests took ten
    times as many iterations or did not converge).

    States: ``z`` [m] (hysteretic variable; its unit is the one ``alpha``
    and ``gamma``, ``beta`` are expressed against).
    """

    model = "bouc-wen"
    title = "Simple Bouc-Wen"
    reference = "thesis eq. 3.13-3.14; Spencer et al. 1997"
    parameter_specs = (
        ParameterSpec("c0a", "N s/m", "viscous damping at zero command"),
        ParameterSpec("c0b", "N s/(m {u})", "viscous damping per unit command", default=0.0),
        ParameterSpec("k0", "N/m", "linear stiffness"),
        ParameterSpec("x0", "m", "initial displacement of the accumulator spring", min=-INF),
        ParameterSpec("f0", "N", "force offset (fitted in place of x0)", min=-INF, default=0.0),
        ParameterSpec("alpha_a", "N/m", "hysteretic force scale at zero command"),
        ParameterSpec("alpha_b", "N/(m {u})", "hysteretic force scale per unit command", default=0.0),
        *_SHAPE,
    )
    states = (Variable("z", "m", "Bouc-Wen evolutionary variable"),)
    default_command = CommandSpec("none")
    #: ``n`` held too: freed, the comparison's fits of this model took 150 and
    #: 62 iterations (17 and 12 held) and a fit of the ramp and first cycle of
    #: the ten shipped tests ran past 200
    fit_holds = {"A": _SCALE_HOLD, "x0": _OFFSET_HOLD.replace("k1", "k0"),
                 "n": "the Bouc-Wen exponent: n trades against gamma and beta, and freed the fits of the shipped "
                      "tests took about ten times as many iterations or did not converge; free it with free="}

    def validate(self):
        p = self.parameters.valuesdict()
        if p["beta"] + p["gamma"] <= 0:
            raise ParameterError(f"damper {self.name}: beta + gamma must be positive for a bounded z")

    def equations(self, x, v, u, s, w, p):
        alpha = p["alpha_a"] + p["alpha_b"] * u
        c0 = p["c0a"] + p["c0b"] * u
        vals = self.parameters.valuesdict()
        zdot = bouc_wen_rate(s["z"], v, p["A"], p["beta"], p["gamma"], p["n"], self.smoothing,
                             _z_eps(vals["A"], vals["beta"], vals["gamma"], vals["n"]))
        force = c0 * v + p["k0"] * (x - p["x0"]) + alpha * s["z"] + p["f0"]
        return DamperEquations(force=force, rates=[zdot], residuals=[])

    def rest_state(self, x, command):
        return {"z": 0.0}

    def offset_form(self):
        p = self.parameters.valuesdict()
        return self.with_values(x0=0.0, f0=p["f0"] - p["k0"] * p["x0"])


class ModifiedBoucWen(Damper):
    """Spencer's modified Bouc-Wen damper (thesis eq. 3.15-3.19, corrected).

    With the filtered command ``u`` (``u' = -eta (u - v_cmd)``) setting
    ``alpha = alpha_a + alpha_b u``, ``c0 = c0a + c0b u``, ``c1 = c1a + c1b u``::

        y' = (alpha z + c0 x' + k0 (x - y)) / (c0 + c1)
        z' = Bouc-Wen(z, x' - y')
        F  = c1 y' + k1 (x - x0) + f0
           = alpha z + c0 (x' - y') + k0 (x - y) + k1 (x - x0) + f0

    The thesis's eq. 3.15 writes ``c0 (x' + y')``; Spencer's model has
    ``c0 (x' - y')`` (the two force forms above agree only with the minus).
    ``f0`` (default 0, not in Spencer's model) is the force offset a fit
    frees in place of ``x0``.

    A default fit frees every parameter but:

    * ``A``: the Bouc-Wen scale (``z`` rescaled with ``alpha``, ``gamma``
      and ``beta`` gives the same force);
    * ``x0``: ``k1 (x - x0)`` is a stiffness and an offset force, and
      fitted as such ``x0`` runs free once ``k1`` reaches its bound 0 (seen
      on the ten measured sine tests); the fit frees ``k1`` and ``f0``;
    * ``eta``, when no test's command changes within the test: the filtered
      command starts at the command and stays there, so ``eta`` leaves no
      trace in the force. A test with a varying command (a random-excitation
      test) frees it.

    ``n`` is free: it trades against ``gamma`` and ``beta`` (correlations
    +0.97 and -0.97 on the ten measured sine tests), but held at 2 the fit of
    all ten tests from ``spencer1997`` crept along a valley of ``alpha`` and
    ``gamma`` to its 200-iteration limit, where freed it converges in 75.

    States: ``z`` [m], ``y`` [m] (internal displacement), ``u_filtered``
    [command unit].
    """

    model = "modified-bouc-wen"
    title = "Modified Bouc-Wen (Spencer et al. 1997)"
    reference = "thesis eq. 3.15-3.19; Spencer, Dyke, Sain and Carlson, J. Eng. Mech. 123(3) 1997"
    parameter_specs = (
        ParameterSpec("c0a", "N s/m", "high-velocity viscous damping at zero command"),
        ParameterSpec("c0b", "N s/(m {u})", "high-velocity viscous damping per unit command"),
        ParameterSpec("c1a", "N s/m", "low-velocity viscous damping at zero command"),
        ParameterSpec("c1b", "N s/(m {u})", "low-velocity viscous damping per unit command"),
        ParameterSpec("k0", "N/m", "stiffness controlling high-velocity behaviour"),
        ParameterSpec("k1", "N/m", "accumulator stiffness"),
        ParameterSpec("x0", "m", "initial displacement of the accumulator spring", min=-INF),
        ParameterSpec("f0", "N", "force offset (fitted in place of x0)", min=-INF, default=0.0),
        ParameterSpec("alpha_a", "N/m", "hysteretic force scale at zero command"),
        ParameterSpec("alpha_b", "N/(m {u})", "hysteretic force scale per unit command"),
        *_SHAPE,
        ParameterSpec("eta", "1/s", "bandwidth of the first-order command filter", min=1e-12),
    )
    states = (
        Variable("z", "m", "Bouc-Wen evolutionary variable"),
        Variable("y", "m", "internal displacement of the damper"),
        Variable("u_filtered", "{u}", "command after the first-order filter (eq. 3.19)"),
    )
    default_command = CommandSpec("voltage", 0.0, 2.25)
    fit_holds = {"A": _SCALE_HOLD, "x0": _OFFSET_HOLD}
    command_dynamics = ("eta",)

    def validate(self):
        p = self.parameters.valuesdict()
        if p["beta"] + p["gamma"] <= 0:
            raise ParameterError(f"damper {self.name}: beta + gamma must be positive for a bounded z")
        if p["c0a"] + p["c1a"] <= 0:
            raise ParameterError(f"damper {self.name}: c0a + c1a must be positive (y' divides by c0 + c1)")

    def _coefficients(self, p, uf, v):
        """``alpha``, ``c0`` and ``c1`` at the filtered command ``uf`` and the
        stroke velocity ``v``: Spencer's linear laws (eq. 3.18)."""
        return (p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf)

    def equations(self, x, v, u, s, w, p):
        uf = s["u_filtered"]
        alpha, c0, c1 = self._coefficients(p, uf, v)
        z, y = s["z"], s["y"]
        ydot = (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)
        vals = self.parameters.valuesdict()
        zdot = bouc_wen_rate(z, v - ydot, p["A"], p["beta"], p["gamma"], p["n"], self.smoothing,
                             _z_eps(vals["A"], vals["beta"], vals["gamma"], vals["n"]))
        force = c1 * ydot + p["k1"] * (x - p["x0"]) + p["f0"]
        return DamperEquations(force=force, rates=[zdot, ydot, -p["eta"] * (uf - u)], residuals=[])

    def rest_state(self, x, command):
        # At rest z' = 0 for any z: take the virgin state z = 0, then y' = 0 gives y = x.
        return {"z": 0.0, "y": x, "u_filtered": command}

    def offset_form(self):
        p = self.parameters.valuesdict()
        return self.with_values(x0=0.0, f0=p["f0"] - p["k1"] * p["x0"])

    def z_bound(self) -> float:
        """Bound on ``|z|`` [m]."""
        p = self.parameters.valuesdict()
        return z_bound(p["A"], p["beta"], p["gamma"], p["n"])


def _quadratic_specs(name: str, per: str, what: str) -> tuple:
    """``name_a + name_b u + name_c u**2`` (units ``N s/m``, ``N s/(m {u})``,
    ... for ``per = "N s"``): a and b non-negative, c of either sign (the MR
    effect saturates: the curvature is what the data say)."""
    return (ParameterSpec(f"{name}a", f"{per}/m", f"{what} at zero command"),
            ParameterSpec(f"{name}b", f"{per}/(m {{u}})", f"{what} per unit command"),
            ParameterSpec(f"{name}c", f"{per}/(m {{u}}^2)", f"{what} per unit command squared", min=-INF))


class ShearThinningBoucWen(ModifiedBoucWen):
    """Spencer's modified Bouc-Wen damper with quadratic command laws and a
    shear-thinning high-velocity dashpot: the catalogue's variant chosen by
    held-out error on measured tests.

    With the filtered command ``u`` (``u' = -eta (u - v_cmd)``, as Spencer's)::

        alpha, c0, c1 = X_a + X_b u + X_c u**2
        c0e = c0 (1 + (x' / v_c)**2) ** ((m - 1) / 2)
        y'  = (alpha z + c0e x' + k0 (x - y)) / (c0e + c1)
        z'  = Bouc-Wen(z, x' - y')
        F   = c1 y' + k1 (x - x0) + f0

    A default fit holds ``A``, ``x0`` and (on constant-command tests)
    ``eta``, as for Spencer's model and for the same reasons, and ``n`` (at
    its start, Spencer's 2): with the thinning dashpot it trades against
    ``gamma``, ``beta`` and ``m``, and freed, the fit of the 5 mm / 3 Hz
    tests did not converge in 400 iterations.

    Why these two changes to Spencer's model, and not others: fitted to one
    group of the measured sine tests (``identification/``: 10 mm / 1 Hz and
    5 mm / 3 Hz, 0 to 1 A) and scored on the other, Spencer's linear command
    laws predict the held-out group with a median NRMSE of 21.6 % and 12.4 %;
    quadratic laws (the MR effect saturates with current, as Yang, Spencer
    et al. 2002 model with polynomials in the current) bring 10.6 % and 12.0 %;
    the shear-thinning dashpot (the concave post-yield force-velocity curve
    of a Herschel-Bulkley fluid: the 5 mm tests reach 88 mm/s against 63 mm/s
    at 10 mm, and a linear ``c0`` overshoots them) brings 7.4 % and 9.0 %.
    Freeing ``n`` did not help. ``m = 1`` is Spencer's Newtonian dashpot;
    ``alpha_c = c0c = c1c = 0`` his linear laws.

    Beware: a quadratic law fitted over 0-1 A may turn over above its range
    (a preset records the range; simulate warns outside it).

    States: ``z`` [m], ``y`` [m], ``u_filtered`` [command unit].
    """

    model = "modified-bouc-wen-shear-thinning"
    title = "Modified Bouc-Wen, quadratic command laws, shear-thinning dashpot"
    reference = ("Spencer, Dyke, Sain and Carlson, J. Eng. Mech. 123(3) 1997 (the model); quadratic laws after "
                 "Yang, Spencer, Jung and Carlson, J. Eng. Mech. 130(9) 2004; shear thinning as in "
                 "Herschel-Bulkley models of MR fluids (Wang and Gordaninejad 1999)")
    parameter_specs = (
        *_quadratic_specs("c0", "N s", "high-velocity viscous damping"),
        *_quadratic_specs("c1", "N s", "low-velocity viscous damping"),
        ParameterSpec("k0", "N/m", "stiffness controlling high-velocity behaviour"),
        ParameterSpec("k1", "N/m", "accumulator stiffness (non-negative: a negative one fits and extrapolates badly)"),
        ParameterSpec("x0", "m", "initial displacement of the accumulator spring", min=-INF),
        ParameterSpec("f0", "N", "force offset (fitted in place of x0)", min=-INF, default=0.0),
        *_quadratic_specs("alpha_", "N", "hysteretic force scale"),
        ParameterSpec("v_c", "m/s", "velocity at which the high-velocity dashpot starts to thin", min=1e-4),
        ParameterSpec("m", "", "flow index of the high-velocity dashpot (1: Newtonian)", max=1.0),
        *_SHAPE,
        ParameterSpec("eta", "1/s", "bandwidth of the first-order command filter", min=1e-12),
    )
    default_command = CommandSpec("current", 0.0, 1.0)
    #: ``n`` held too, unlike Spencer's model: with the thinning dashpot it
    #: trades against ``gamma``, ``beta`` and ``m``; freed, the fit of the
    #: 5 mm / 3 Hz tests did not converge in 400 iterations (the comparison
    #: recipe) and it did not lower the held-out error.
    fit_holds = {"A": _SCALE_HOLD, "x0": _OFFSET_HOLD,
                 "n": "the Bouc-Wen exponent: with the thinning dashpot n trades against gamma, beta and m, and "
                      "freeing it neither converged on the 5 mm tests nor lowered the held-out error; free it with "
                      "free="}

    def validate(self):
        p = self.parameters.valuesdict()
        if p["beta"] + p["gamma"] <= 0:
            raise ParameterError(f"damper {self.name}: beta + gamma must be positive for a bounded z")
        c = self.command
        lo, hi = (c.min, c.max) if c.identified else (0.0, 0.0)
        for u in sorted({lo, hi, 0.5 * (lo + hi)}):
            if self._law(p, "c0", u) + self._law(p, "c1", u) <= 0:
                raise ParameterError(f"damper {self.name}: c0 + c1 must be positive over the command range "
                                     f"(y' divides by it); at {u:g} {c.unit} it is not")

    @staticmethod
    def _law(p, name, u):
        return p[f"{name}a"] + p[f"{name}b"] * u + p[f"{name}c"] * u * u

    def _coefficients(self, p, uf, v):
        # Spencer's equations with these laws; only c0 depends on the velocity
        c0 = self._law(p, "c0", uf) * (1 + (v / p["v_c"]) ** 2) ** ((p["m"] - 1) / 2)
        return self._law(p, "alpha_", uf), c0, self._law(p, "c1", uf)


class SaturatingBoucWen(ShearThinningBoucWen):
    """The shear-thinning modified Bouc-Wen damper with its command laws in
    the coil's saturating field rather than in the current.

    With the filtered command ``u`` and ``c0e, y', z', F`` as in
    :class:`ShearThinningBoucWen`::

        g(u)          = u_s tanh(u / u_s)              [command unit]
        alpha, c0, c1 = X_a + X_b g(u) + X_c g(u)**2

    Why: the MR effect follows the field in the fluid gap, and the field
    follows the coil current only until the magnetic circuit's steel
    saturates; ``g`` is the current that would make the same field in a
    circuit that does not saturate (``g ~ u`` for ``u << u_s``, tending to
    ``u_s`` as ``u`` grows), and the laws are quadratic in it as the
    shear-thinning model's are in ``u``. ``u_s -> inf`` is :class:`ShearThinningBoucWen`;
    the parameters keep its names and units. ``u_s`` [command unit, at
    least 0.05] is the current at which the field falls a quarter below the
    unsaturated line (``tanh(1) = 0.76``). No state is added, so ``z`` keeps
    its bound and the model dissipates as its parent.

    A default fit holds what the shear-thinning model's holds, for its
    reasons, and frees ``u_s``: the force's level at the tests' currents
    resolves it. Fitted to the measured 10 mm / 1 Hz tests, the
    shear-thinning model's quadratic in the current leaves the post-yield
    force off by +26 N at 0.25 A and -50 N at 0.75 A (its best optimum,
    speeds above half the peak), and at 0.25 A that error grows to +71 N on
    the faster 5 mm / 3 Hz tests, its worst held-out test.

    Measured on the shipped sine tests (``identification/results/``: fitted
    to one group, predicting the other, each fit on these defaults from the
    comparison recipe's start): training median NRMSE 3.9 %, held out
    median 7.7 % and worst 12.3 % (``5mm3Hz0A`` from the 10 mm fit), against
    the shear-thinning model's 5.0, 7.9 and 16.7 %; the 10 mm fit puts
    ``u_s`` at 0.75 A, so the field is 35 % below the unsaturated line at
    the tests' 1 A.

    States: ``z`` [m], ``y`` [m], ``u_filtered`` [command unit].
    """

    model = "modified-bouc-wen-saturating"
    title = "Modified Bouc-Wen, quadratic laws in a saturating field, shear-thinning dashpot"
    reference = ShearThinningBoucWen.reference + "; the field's saturation with the coil current as a tanh law"
    parameter_specs = (
        *ShearThinningBoucWen.parameter_specs,
        ParameterSpec("u_s", "{u}", "command at which the field saturates (laws in u_s tanh(u / u_s))",
                      min=0.05, default=10.0),
    )

    @staticmethod
    def _field(p, u):
        us = p["u_s"]
        if isinstance(u, (int, float)) and isinstance(us, (int, float)):
            return us * math.tanh(u / us)
        return us * ca.tanh(u / us)

    @classmethod
    def _law(cls, p, name, u):
        g = cls._field(p, u)
        return p[f"{name}a"] + p[f"{name}b"] * g + p[f"{name}c"] * g * g


class DahlBoucWen(ShearThinningBoucWen):
    """The shear-thinning modified Bouc-Wen damper with a Dahl friction
    element in parallel whose Coulomb force depends on the command.

    With the filtered command ``u`` and ``alpha, c0, c1, c0e, y', z'`` as in
    :class:`ShearThinningBoucWen`::

        fd(u) = fd_a + fd_b u
        zd'   = rho_d (x' - |x'| zd)               (Dahl, |zd| <= 1)
        F     = c1 y' + k1 (x - x0) + f0 + fd(u) zd

    The friction element acts across the whole damper (seals, and the MR
    fluid's pre-yield plug at low field), so its force does not depend on
    the piston speed: ``fd`` is reached over a stroke of about ``1 / rho_d``
    after each reversal and stays there. In Spencer's model every path from
    rod to body runs through a dashpot (``c1``, or ``c0`` beside the Bouc-Wen
    element), so at low speed its force scales with the speed; the
    low-current loops of the measured tests are nearly rectangular at every
    speed, which only a rate-independent element gives.
    ``fd_a = fd_b = 0`` is :class:`ShearThinningBoucWen`.

    A default fit holds ``A``, ``x0``, ``n`` and (on constant-command tests)
    ``eta`` for the same reasons as the shear-thinning model, and frees the
    three friction parameters: ``rho_d`` is resolved by the rounding of the
    force after each reversal, ``fd_a`` and ``fd_b`` by the force's level
    across the currents.

    Measured on the shipped sine tests (``identification/results/``: fitted
    to the 10 mm / 1 Hz group and predicting the 5 mm / 3 Hz one, and the
    reverse, each fit on these defaults): the friction element does not
    lower the held-out error (median 8.8 %, worst 18.5 %, against the
    shear-thinning model's 7.9 % and 16.7 %). The fits give it 29 N + 145 N/A
    built up over 26 um (10 mm) and 22 N + 248 N/A over 140 um (5 mm): a
    second, faster copy of the Bouc-Wen element's rate-independent force.

    Why a fit can run away, and how the comparison avoids it: freeing the
    friction's current law together with its build-up stroke and the
    dashpot's thinning, from a start where the friction is independent of
    the current, the 10 mm fit ran down a valley where the Bouc-Wen element
    turns rigid-plastic (``gamma`` 8.2e6 m^-2, 800 times the converged fits',
    a pre-yield stroke of 20 um) while the friction takes over the rounding
    after each reversal. There ``z`` sits at its bound, so holding ``A`` no
    longer fixes the Bouc-Wen scale: ``alpha``, ``gamma`` and ``beta`` move
    together along a direction of relative singular value 1.8e-5, just above
    what the fit holds as flat, and the fit crept along it to its iteration
    limit. Fitted first with ``fd_b`` held, then from that fit with
    everything the defaults free, it converges (117 iterations in all on
    the 10 mm tests; the last stage alone, from the ``fd_b``-held optimum,
    took 16). The preset ``sine-tests-modified-bouc-wen-dahl``, the model's
    default start, is the 10 mm fit made so.

    A slow element was tried too, fitted and scored the same way, so that a
    test's force would depend on its stroke: ``rho_d`` held at 200 1/m (a
    5 mm build-up) left the friction 0-14 N (held out: median 7.9 %, worst
    18.4 %); ``rho_d`` free below 1000 1/m went to that bound (8.0 %,
    16.7 %). Neither is clearly better than the shear-thinning model beside
    it (the worst test moves by two points between optima of one model: the
    shear-thinning model's was 16.7 % at the optimum an earlier fit found):
    at constant amplitude a slow element acts as a spring, and these tests
    want none (``k1`` ends at its bound 0).

    States: ``z`` [m], ``y`` [m], ``u_filtered`` [command unit], ``zd`` [-].
    """

    model = "modified-bouc-wen-dahl"
    title = "Modified Bouc-Wen, quadratic command laws, shear-thinning dashpot, Dahl friction"
    reference = (ShearThinningBoucWen.reference + "; Dahl friction after Dahl, AIAA J. 14(12) 1976, with a "
                 "current-dependent Coulomb force as in Zhou and Qu's modified Dahl model")
    parameter_specs = (
        *ShearThinningBoucWen.parameter_specs,
        ParameterSpec("fd_a", "N", "Coulomb force of the friction element at zero command", default=0.0),
        ParameterSpec("fd_b", "N/{u}", "Coulomb force of the friction element per unit command", default=0.0),
        ParameterSpec("rho_d", "1/m", "inverse build-up stroke of the friction force", min=1.0, default=4000.0),
    )
    states = (*ShearThinningBoucWen.states,
              Variable("zd", "", "normalised Dahl friction variable, |zd| <= 1"))

    def equations(self, x, v, u, s, w, p):
        eq = super().equations(x, v, u, s, w, p)
        uf, zd = s["u_filtered"], s["zd"]
        fd = p["fd_a"] + p["fd_b"] * uf
        return DamperEquations(force=eq.force + fd * zd,
                               rates=[*eq.rates, dahl_rate(zd, v, p["rho_d"], self.smoothing)],
                               residuals=eq.residuals)

    def rest_state(self, x, command):
        # the virgin friction state, as the Bouc-Wen z
        return {**super().rest_state(x, command), "zd": 0.0}
