"""LuGre dampers: the LuGre friction operator (thesis eq. 3.28-3.31) and three
MR-damper adaptations (modified LuGre I, II, III; eq. 3.32-3.37).

Every model here is built on one first-order bristle (or "MR fluid
deflection") state ``z`` [m] driven by the relative velocity ``v``::

    z' = v - k |v| z                               (Dahl/LuGre form)

with a deflection scale ``1/k`` [m] that is a constant, a function of ``v``
(the LuGre ``g(v)``) or of the command. ``F`` is then linear in ``z``,
``z'``, ``v`` (and ``x`` for model III) with coefficients that may depend
on the command ``u``. The thesis writes no command filter for these models,
so none has one: a command given here acts on the force at once.

Sources, and what was taken from where
--------------------------------------
*LuGre* (:class:`LuGre`): C. Canudas de Wit, H. Olsson, K. J. Astrom,
P. Lischinsky, "A new model for control of systems with friction", IEEE
Trans. Automatic Control 40(3):419-425, 1995, with ``sigma0(u)``,
``sigma2(u)`` of thesis eq. 3.31. The thesis's eq. 3.30 for ``g`` is garbled
(``g = 1 / (a0 sigma0b eta0(v))``); this module uses Canudas de Wit's
Stribeck form ``sigma0 g(v) = F_c + (F_s - F_c) exp(-(v/v_s)**2)`` written
with deflections ``g_c = F_c/sigma0``, ``g_s = F_s/sigma0`` [m] so that the
sliding force ``sigma0(u) g(v)`` scales with the command (``g_s = g_c`` gives
a constant ``g``). The other reading of eq. 3.30, ``1/g = a0 sigma0(u)
eta0(v)``, makes the sliding force ``1/(a0 eta0)`` independent of the
command; with ``eta0 = 1`` it is :class:`ModifiedLuGre2`.

*Modified LuGre I* (:class:`ModifiedLuGre1`), R. Jimenez and L.
Alvarez-Icaza (Proc. 41st IEEE CDC 2002, 1017-1022; Struct. Control Health
Monit. 12:91-116, 2005), in the form reviews of MR-damper models give for
it (secondary sources; the papers themselves were not available to check)::

    F  = sigma_a z + sigma0 u z + sigma1 z' + sigma2 v + sigma_b u v
    z' = v - sigma0 a0 |v| z

The thesis's eq. 3.32-3.33 merge two lines into one
(``F = sigma0b alpha a0 |x'| z (1 + a1 v)``); its parameter list
``[sigma0b, sigma1, sigma2a, alpha, a0, a1]`` and "let sigma0a = 0" read as
the same model with ``alpha = sigma_a``, ``sigma0b = sigma0``,
``sigma2a = sigma2`` and ``sigma_b = sigma2a a1``: with ``sigma0(u) =
sigma0a + sigma0b u`` and ``sigma0a = 0`` the command-dependent stiffness is
``sigma0b u``, ``alpha`` the stiffness at zero command, and ``sigma2(u) =
sigma2a (1 + a1 u)``.

*Modified LuGre II* (:class:`ModifiedLuGre2`), C. Sakai, H. Ohmori, A. Sano,
"Modeling of MR damper with hysteresis for adaptive vibration control",
Proc. 42nd IEEE CDC 2003, 3840-3845, exactly as thesis eq. 3.34-3.35 with
eq. 3.31 (not checked against the paper)::

    F  = sigma0(u) z + sigma1 z' + sigma2(u) v
    z' = v - sigma0(u) a0 |v| z

Its steady sliding force is ``sign(v)/a0 + sigma2(u) v``: the command sets the
pre-yield stiffness and the viscous slope, not the yield level.

*Modified LuGre III* (:class:`ModifiedLuGre3`), thesis eq. 3.36-3.37 (cited
to Jimenez and Alvarez-Icaza 2005), with the lost dot of eq. 3.37
restored::

    F  = f0 + beta(u) z + gamma(u) v + delta(u) x + epsilon(u) z'
    z' = v - alpha |v| z

The thesis says ``beta, gamma, delta, epsilon`` change with the current but
gives no law; they are linear here (``beta = beta_a + beta_b u`` ...).
With ``f0 = delta = 0`` it is modified LuGre I re-parameterised
(``beta = sigma_a + sigma0 u``, ``gamma = sigma2 + sigma_b u``,
``epsilon = sigma1``, ``alpha = sigma0 a0``). The thesis gives ``x`` and
``z`` in mm; everything here is SI.

No published parameter values were found for any of the four models; the
thesis gives none either. The classes therefore declare no identified command
range (``CommandSpec(kind, None, None)``); pass ``command=CommandSpec(kind,
min, max)`` with a parameter set, as a preset does.

Smoothing and bounds
--------------------
``|v|`` is ``v tanh(v/eps)`` (:func:`~mrsuspension.dampers.base.smooth_abs`).
For the non-smooth law ``|z| <= 1/k`` holds once ``z`` is inside (for the
LuGre, ``|z| <= max(g_c, g_s)``). The smooth ``|v|`` is smaller than ``|v|``,
so near a velocity reversal with stroke acceleration ``a`` the state can
overshoot the bound by at most about ``(pi**2/24) eps**2 / |a|`` (1e-7 m for
``eps`` = 1 mm/s and ``a`` = 4 m/s^2).

Dissipation
-----------
With ``sigma1 = 0`` (``epsilon = 0``) and a constant command each model
dissipates per cycle. Writing ``K`` for the coefficient of ``z``, ``k`` for
the inverse deflection scale and ``c`` for the viscous coefficient,
``v z = z z' + k |v| z**2`` gives ``oint F dx = oint K k |v| z**2 dt +
oint c v**2 dt >= 0`` (the ``delta x`` spring and ``f0`` do no net work).
A large ``sigma1`` can break this; no model promises ``F v >= 0`` at each
instant.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..model.dae import Variable
from ..model.parameters import ParameterSpec
from .base import CommandSpec, Damper, DamperEquations, smooth_abs

__all__ = ["LuGre", "ModifiedLuGre1", "ModifiedLuGre2", "ModifiedLuGre3", "bristle_rate"]

INF = math.inf
#: Lower bound of parameters that must be strictly positive (a zero would
#: make the deflection scale 1/k infinite or divide by zero).
_POSITIVE = 1e-12

#: No parameter set of these models has been identified here, so there is
#: no valid command range: a preset or the caller sets one.
_NO_RANGE_VOLTAGE = CommandSpec("voltage", None, None)
_NO_RANGE_CURRENT = CommandSpec("current", None, None)

_Z = (Variable("z", "m", "bristle (MR fluid) deflection"),)


def bristle_rate(z, v, k, eps):
    """``z' = v - k |v| z`` with the smooth ``|v| = v tanh(v/eps)``.

    Parameters
    ----------
    z : casadi.SX
        Deflection [m].
    v : casadi.SX
        Relative velocity [m/s].
    k : casadi.SX
        Inverse deflection scale [1/m] (``1/g(v)``, ``sigma0 a0`` or ``alpha``).
    eps : float
        Velocity scale of the smooth ``|v|`` [m/s].
    """
    return v - k * smooth_abs(v, eps) * z


def _sign(v):
    return np.sign(np.asarray(v, dtype=float))


class LuGre(Damper):
    """LuGre damper with command-dependent stiffness and viscosity (thesis eq. 3.28-3.31).

    ::

        F     = sigma0(u) z + sigma1 z' + sigma2(u) v
        z'    = v - |v| z / g(v)
        g(v)  = g_c + (g_s - g_c) exp(-(v / v_s)**2)
        sigma0(u) = sigma0a + sigma0b u,   sigma2(u) = sigma2a + sigma2b u

    ``g`` is Canudas de Wit's (1995) Stribeck function divided by the bristle
    stiffness, so ``g_c`` and ``g_s`` are the steady bristle deflections at
    high and at vanishing sliding speed; ``g_s > g_c`` gives a static force
    above the Coulomb force, ``g_s = g_c`` a constant ``g``. Steady sliding
    at ``v`` gives ``F = sigma0(u) g(v) sign(v) + sigma2(u) v``.

    Parameters (SI): ``sigma0a`` [N/m], ``sigma0b`` [N/(m V)], ``sigma1``
    [N s/m], ``sigma2a`` [N s/m], ``sigma2b`` [N s/(m V)], ``g_c`` [m],
    ``g_s`` [m], ``v_s`` [m/s]. State: ``z`` [m], ``|z| <= max(g_c, g_s)``.
    Command: voltage (eq. 3.31), no identified range.

    A default fit frees every parameter; a direction the data leave flat is held at its start value by the
    fit, which says so.
    """

    model = "lugre"
    title = "LuGre friction model with command-dependent sigma0, sigma2"
    reference = ("thesis eq. 3.28-3.31; Canudas de Wit, Olsson, Astrom, Lischinsky, "
                 "IEEE Trans. Autom. Control 40(3) 1995 (g(v), Stribeck form)")
    parameter_specs = (
        ParameterSpec("sigma0a", "N/m", "bristle stiffness at zero command"),
        ParameterSpec("sigma0b", "N/(m {u})", "bristle stiffness per unit command", default=0.0),
        ParameterSpec("sigma1", "N s/m", "bristle (micro-)damping"),
        ParameterSpec("sigma2a", "N s/m", "viscous damping at zero command"),
        ParameterSpec("sigma2b", "N s/(m {u})", "viscous damping per unit command", default=0.0),
        ParameterSpec("g_c", "m", "steady bristle deflection at high sliding speed (Coulomb level / sigma0)",
                      min=_POSITIVE),
        ParameterSpec("g_s", "m", "steady bristle deflection as the sliding speed vanishes "
                      "(static level / sigma0)",
                      min=_POSITIVE),
        ParameterSpec("v_s", "m/s", "Stribeck velocity", min=_POSITIVE),
    )
    states = _Z
    default_command = _NO_RANGE_VOLTAGE

    def g(self, v, p=None):
        """Steady deflection ``g(v)`` [m]; ``p`` are symbols (default: the values, numpy)."""
        if p is None:
            p = self.parameters.valuesdict()
            return p["g_c"] + (p["g_s"] - p["g_c"]) * np.exp(-(np.asarray(v, dtype=float) / p["v_s"]) ** 2)
        return p["g_c"] + (p["g_s"] - p["g_c"]) * ca.exp(-(v / p["v_s"]) ** 2)

    def equations(self, x, v, u, s, w, p):
        sigma0 = p["sigma0a"] + p["sigma0b"] * u
        sigma2 = p["sigma2a"] + p["sigma2b"] * u
        zdot = bristle_rate(s["z"], v, 1.0 / self.g(v, p), self.smoothing)
        force = sigma0 * s["z"] + p["sigma1"] * zdot + sigma2 * v
        return DamperEquations(force=force, rates=[zdot], residuals=[])

    def rest_state(self, x, command):
        # At rest z' = 0 for any z: the virgin state.
        return {"z": 0.0}

    def z_bound(self, command: float = 0.0) -> float:
        """Bound on ``|z|`` [m] of the non-smooth law, ``max(g_c, g_s)``."""
        p = self.parameters.valuesdict()
        return max(p["g_c"], p["g_s"])

    def steady_force(self, velocity, command: float, displacement=0.0):
        """Force [N] of the non-smooth model in steady sliding at ``velocity`` [m/s]."""
        p = self.parameters.valuesdict()
        v = np.asarray(velocity, dtype=float)
        return ((p["sigma0a"] + p["sigma0b"] * command) * self.g(v) * _sign(v)
                + (p["sigma2a"] + p["sigma2b"] * command) * v)


class ModifiedLuGre1(Damper):
    """Modified LuGre model I (Jimenez and Alvarez-Icaza; thesis eq. 3.32-3.33, garbled there).

    ::

        F  = sigma_a z + sigma0 u z + sigma1 z' + sigma2 v + sigma_b u v
        z' = v - sigma0 a0 |v| z

    ``z`` saturates at ``1/(sigma0 a0)`` for any command, so the steady
    sliding force ``(sigma_a + sigma0 u) / (sigma0 a0) sign(v) + (sigma2 +
    sigma_b u) v`` grows linearly with the command. Thesis symbols:
    ``alpha = sigma_a``, ``sigma0b = sigma0``, ``sigma2a = sigma2``,
    ``a1 = sigma_b / sigma2`` (see the module notes).

    Parameters (SI): ``sigma_a`` [N/m], ``sigma0`` [N/(m V)], ``sigma1``
    [N s/m], ``sigma2`` [N s/m], ``sigma_b`` [N s/(m V)], ``a0`` [V/N].
    State: ``z`` [m]. Command: voltage, no identified range.

    A default fit frees every parameter; a direction the data leave flat is held at its start value by the
    fit, which says so.
    """

    model = "modified-lugre-1"
    title = "Modified LuGre model I (Jimenez and Alvarez-Icaza)"
    reference = ("thesis eq. 3.32-3.33 (garbled); Jimenez and Alvarez, Proc. 41st IEEE CDC 2002; "
                 "Jimenez and Alvarez-Icaza, Struct. Control Health Monit. 12:91-116, 2005")
    parameter_specs = (
        ParameterSpec("sigma_a", "N/m", "deflection stiffness at zero command"),
        ParameterSpec("sigma0", "N/(m {u})",
                      "deflection stiffness per unit command (also sets the deflection scale 1/(sigma0 a0))",
                      min=_POSITIVE),
        ParameterSpec("sigma1", "N s/m", "damping of the deflection rate"),
        ParameterSpec("sigma2", "N s/m", "viscous damping at zero command"),
        ParameterSpec("sigma_b", "N s/(m {u})", "viscous damping per unit command"),
        ParameterSpec("a0", "{u}/N", "sigma0 a0 is the inverse deflection scale [1/m]", min=_POSITIVE),
    )
    states = _Z
    default_command = _NO_RANGE_VOLTAGE

    def equations(self, x, v, u, s, w, p):
        z = s["z"]
        zdot = bristle_rate(z, v, p["sigma0"] * p["a0"], self.smoothing)
        force = ((p["sigma_a"] + p["sigma0"] * u) * z + p["sigma1"] * zdot
                 + (p["sigma2"] + p["sigma_b"] * u) * v)
        return DamperEquations(force=force, rates=[zdot], residuals=[])

    def rest_state(self, x, command):
        return {"z": 0.0}

    def z_bound(self, command: float = 0.0) -> float:
        """Bound on ``|z|`` [m] of the non-smooth law, ``1/(sigma0 a0)``."""
        p = self.parameters.valuesdict()
        return 1.0 / (p["sigma0"] * p["a0"])

    def steady_force(self, velocity, command: float, displacement=0.0):
        """Force [N] of the non-smooth model in steady sliding at ``velocity`` [m/s]."""
        p = self.parameters.valuesdict()
        v = np.asarray(velocity, dtype=float)
        return ((p["sigma_a"] + p["sigma0"] * command) * self.z_bound() * _sign(v)
                + (p["sigma2"] + p["sigma_b"] * command) * v)


class ModifiedLuGre2(Damper):
    """Modified LuGre model II (Sakai, Ohmori and Sano 2003; thesis eq. 3.34-3.35 with 3.31).

    ::

        F  = sigma0(u) z + sigma1 z' + sigma2(u) v
        z' = v - sigma0(u) a0 |v| z
        sigma0(u) = sigma0a + sigma0b u,   sigma2(u) = sigma2a + sigma2b u

    ``z`` saturates at ``1/(sigma0(u) a0)``, so the steady sliding force is
    ``sign(v)/a0 + sigma2(u) v``: the yield level ``1/a0`` does not depend on
    the command. This is the LuGre law with ``g = 1/(a0 sigma0(u))``.

    So with ``sigma2b = 0`` (its default) the large-stroke force does not
    follow the command at all; a fit must free ``sigma2b``. Measured on the
    sine tests of ``identification/`` (fitted to the 5 mm / 3 Hz group,
    predicting the 10 mm / 1 Hz group): held-out median NRMSE 31 % with
    ``sigma2b`` free, 74 % with it held at 0.

    Parameters (SI): ``sigma0a`` [N/m], ``sigma0b`` [N/(m V)], ``sigma1``
    [N s/m], ``sigma2a`` [N s/m], ``sigma2b`` [N s/(m V)], ``a0`` [1/N].
    State: ``z`` [m]. Command: voltage (eq. 3.31; the thesis text also
    speaks of a current), no identified range.

    A default fit frees every parameter the preset does not mark fixed; a direction the data leave flat is
    held at its start value by the fit, which says so.
    """

    model = "modified-lugre-2"
    title = "Modified LuGre model II (Sakai, Ohmori and Sano)"
    reference = ("thesis eq. 3.34-3.35 and 3.31; Sakai, Ohmori, Sano, Proc. 42nd IEEE CDC 2003, "
                 "3840-3845")
    parameter_specs = (
        ParameterSpec("sigma0a", "N/m", "bristle stiffness at zero command", min=_POSITIVE),
        ParameterSpec("sigma0b", "N/(m {u})", "bristle stiffness per unit command"),
        ParameterSpec("sigma1", "N s/m", "bristle damping"),
        ParameterSpec("sigma2a", "N s/m", "viscous damping at zero command"),
        ParameterSpec("sigma2b", "N s/(m {u})", "viscous damping per unit command", default=0.0),
        ParameterSpec("a0", "1/N", "inverse of the sliding (yield) force", min=_POSITIVE),
    )
    states = _Z
    default_command = _NO_RANGE_VOLTAGE

    def equations(self, x, v, u, s, w, p):
        sigma0 = p["sigma0a"] + p["sigma0b"] * u
        sigma2 = p["sigma2a"] + p["sigma2b"] * u
        zdot = bristle_rate(s["z"], v, sigma0 * p["a0"], self.smoothing)
        force = sigma0 * s["z"] + p["sigma1"] * zdot + sigma2 * v
        return DamperEquations(force=force, rates=[zdot], residuals=[])

    def rest_state(self, x, command):
        return {"z": 0.0}

    def z_bound(self, command: float = 0.0) -> float:
        """Bound on ``|z|`` [m] of the non-smooth law at a constant command, ``1/(sigma0(u) a0)``."""
        p = self.parameters.valuesdict()
        return 1.0 / ((p["sigma0a"] + p["sigma0b"] * command) * p["a0"])

    def steady_force(self, velocity, command: float, displacement=0.0):
        """Force [N] of the non-smooth model in steady sliding at ``velocity`` [m/s]."""
        p = self.parameters.valuesdict()
        v = np.asarray(velocity, dtype=float)
        return _sign(v) / p["a0"] + (p["sigma2a"] + p["sigma2b"] * command) * v


class ModifiedLuGre3(Damper):
    """Modified LuGre model III (thesis eq. 3.36-3.37, dot of eq. 3.37 restored).

    ::

        F  = f0 + beta(u) z + gamma(u) v + delta(u) x + epsilon(u) z'
        z' = v - alpha |v| z
        beta = beta_a + beta_b u,  gamma = gamma_a + gamma_b u,
        delta = delta_a + delta_b u,  epsilon = epsilon_a + epsilon_b u

    The linear command laws are this module's choice (the thesis only says
    the four coefficients change with the current). Chapter 3 of the thesis
    lets ``beta``, ``gamma``, ``delta`` and ``epsilon`` follow the current;
    chapter 5 names ``alpha``, ``beta``, ``gamma`` and ``epsilon`` instead.
    This class takes chapter 3's reading: fitted to the measured sine tests
    of ``identification/`` (5 mm / 3 Hz group, predicting the 10 mm / 1 Hz
    group) the two give held-out medians of 17.5 % and 16.9 %, a difference
    the data cannot call, and a constant ``alpha`` keeps the deflection
    bound ``1/alpha`` independent of the command. ``z`` saturates at
    ``1/alpha``; steady sliding gives ``F = f0 + beta(u)/alpha sign(v) +
    gamma(u) v + delta(u) x``.

    Parameters (SI): ``f0`` [N], ``alpha`` [1/m], ``beta_a`` [N/m],
    ``beta_b`` [N/(m A)], ``gamma_a`` [N s/m], ``gamma_b`` [N s/(m A)],
    ``delta_a`` [N/m], ``delta_b`` [N/(m A)], ``epsilon_a`` [N s/m],
    ``epsilon_b`` [N s/(m A)]. State: ``z`` [m]. Command: current (the
    thesis says the coefficients follow the applied current), no identified
    range.

    A default fit frees every parameter; a direction the data leave flat is held at its start value by the
    fit, which says so.
    """

    model = "modified-lugre-3"
    title = "Modified LuGre model III (Jimenez and Alvarez-Icaza)"
    reference = ("thesis eq. 3.36-3.37 (eq. 3.37 with its dot restored); "
                 "Jimenez and Alvarez-Icaza, Struct. Control Health Monit. 12:91-116, 2005")
    parameter_specs = (
        ParameterSpec("f0", "N", "force offset", min=-INF),
        ParameterSpec("alpha", "1/m", "inverse deflection scale", min=_POSITIVE),
        ParameterSpec("beta_a", "N/m", "deflection stiffness at zero command"),
        ParameterSpec("beta_b", "N/(m {u})", "deflection stiffness per unit command", default=0.0),
        ParameterSpec("gamma_a", "N s/m", "viscous damping at zero command"),
        ParameterSpec("gamma_b", "N s/(m {u})", "viscous damping per unit command", default=0.0),
        ParameterSpec("delta_a", "N/m", "stiffness at zero command", default=0.0),
        ParameterSpec("delta_b", "N/(m {u})", "stiffness per unit command", default=0.0),
        ParameterSpec("epsilon_a", "N s/m", "damping of the deflection rate at zero command", default=0.0),
        ParameterSpec("epsilon_b", "N s/(m {u})", "damping of the deflection rate per unit command",
                      default=0.0),
    )
    states = _Z
    default_command = _NO_RANGE_CURRENT

    @staticmethod
    def _laws(p, u):
        return tuple(p[f"{n}_a"] + p[f"{n}_b"] * u for n in ("beta", "gamma", "delta", "epsilon"))

    def equations(self, x, v, u, s, w, p):
        beta, gamma, delta, epsilon = self._laws(p, u)
        z = s["z"]
        zdot = bristle_rate(z, v, p["alpha"], self.smoothing)
        force = p["f0"] + beta * z + gamma * v + delta * x + epsilon * zdot
        return DamperEquations(force=force, rates=[zdot], residuals=[])

    def rest_state(self, x, command):
        return {"z": 0.0}

    def z_bound(self, command: float = 0.0) -> float:
        """Bound on ``|z|`` [m] of the non-smooth law, ``1/alpha``."""
        return 1.0 / self.parameters["alpha"].value

    def steady_force(self, velocity, command: float, displacement=0.0):
        """Steady-sliding force [N] of the non-smooth model at ``velocity`` [m/s] and ``displacement`` [m]."""
        p = self.parameters.valuesdict()
        beta, gamma, delta, _ = self._laws(p, command)
        v = np.asarray(velocity, dtype=float)
        x = np.asarray(displacement, dtype=float)
        return p["f0"] + beta / p["alpha"] * _sign(v) + gamma * v + delta * x
