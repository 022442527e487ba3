"""Tests of the saturating-field variant of the shear-thinning modified
Bouc-Wen damper (``modified-bouc-wen-saturating``).

The reference is the scipy integration of Spencer's equations written in
``test_boucwen`` (independent of the library), with the variant's laws: the
shear-thinning model's quadratic laws evaluated at ``u_s tanh(u / u_s)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.dampers.boucwen import SaturatingBoucWen, ShearThinningBoucWen
from mrsuspension.simulation.hysteresis import loop
from mrsuspension.model.parameters import ParameterError
from test_boucwen import AMPLITUDE, CYCLES, FREQUENCY, PPC, THINNING, _relative_error, spencer_reference

#: The shear-thinning values of test_boucwen with the field saturating at
#: 0.75 A, the order fitted to the measured sine tests.
SATURATING = dict(THINNING, u_s=0.75)
CURRENT = CommandSpec("current", 0.0, 1.0)


def _saturating(values=None, smoothing=1e-3):
    return SaturatingBoucWen(values or SATURATING, command=CURRENT, smoothing=smoothing)


def _saturating_laws(p, uf, v):
    """The variant's laws written out: quadratic in the saturated field
    ``g = u_s tanh(u / u_s)``, c0 thinning with the velocity."""
    g = p["u_s"] * np.tanh(uf / p["u_s"])
    alpha, c0, c1 = (p[f"{k}a"] + p[f"{k}b"] * g + p[f"{k}c"] * g ** 2 for k in ("alpha_", "c0", "c1"))
    return alpha, c0 * (1 + (v / p["v_c"]) ** 2) ** ((p["m"] - 1) / 2), c1


@pytest.mark.parametrize("command", [0.0, 0.25, 1.0])
def test_saturating_loop_matches_independent_integration(command):
    d = _saturating({**SATURATING, "k1": 800.0, "x0": 0.01, "f0": 5.0})
    lp = loop(d, AMPLITUDE, FREQUENCY, command, cycles=CYCLES, points_per_cycle=PPC)
    t, force, *_ = spencer_reference(d.parameters.valuesdict(), command, laws=_saturating_laws)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    assert _relative_error(lp.force, force) < 1e-5


@pytest.mark.parametrize("command", [0.3, 1.0])
def test_the_laws_follow_the_saturated_field_not_the_current(command):
    """At a constant command ``u`` the variant is the shear-thinning model
    at the command ``g(u) = u_s tanh(u / u_s)``, loop for loop: the field,
    not the current, sets every coefficient. At 1 A and u_s = 0.75 A,
    g = 0.65 A: a real difference from the current."""
    g = SATURATING["u_s"] * math.tanh(command / SATURATING["u_s"])
    a = loop(_saturating(), AMPLITUDE, FREQUENCY, command)
    b = loop(ShearThinningBoucWen(THINNING, command=CURRENT), AMPLITUDE, FREQUENCY, g)
    c = loop(ShearThinningBoucWen(THINNING, command=CURRENT), AMPLITUDE, FREQUENCY, command)
    assert _relative_error(a.force, b.force) < 1e-6
    assert _relative_error(a.force, c.force) > (1e-2 if command == 1.0 else 1e-3)


def test_a_field_that_never_saturates_is_the_shear_thinning_model():
    """``u_s`` far above the command range: ``g(u) = u (1 - (u/u_s)**2 / 3 + ...)``, so at
    u_s = 1e4 A the laws differ from the parent's by about 1e-9 of themselves and the loops
    agree to the integrator's tolerance (3e-7 measured); at u_s = 3 A they do not."""
    b = loop(ShearThinningBoucWen(THINNING, command=CURRENT), AMPLITUDE, FREQUENCY, 0.8)
    a = loop(_saturating({**SATURATING, "u_s": 1e4}), AMPLITUDE, FREQUENCY, 0.8)
    assert _relative_error(a.force, b.force) < 1e-6
    c = loop(_saturating({**SATURATING, "u_s": 3.0}), AMPLITUDE, FREQUENCY, 0.8)
    assert _relative_error(c.force, b.force) > 1e-3


def test_the_force_grows_less_per_ampere_as_the_field_saturates():
    """With laws linear in the field (no quadratic terms), the force range's
    rise from 0.5 to 1 A, against its rise from 0 to 0.5 A, is smaller than
    the shear-thinning model's with the same laws in the current."""
    linear = {**SATURATING, "alpha_c": 0.0, "c0c": 0.0, "c1c": 0.0}
    sat = [np.ptp(loop(_saturating(linear), AMPLITUDE, FREQUENCY, u).force) for u in (0.0, 0.5, 1.0)]
    parent = ShearThinningBoucWen({k: v for k, v in linear.items() if k != "u_s"}, command=CURRENT)
    lin = [np.ptp(loop(parent, AMPLITUDE, FREQUENCY, u).force) for u in (0.0, 0.5, 1.0)]
    assert (sat[2] - sat[1]) / (sat[1] - sat[0]) < 0.8 * (lin[2] - lin[1]) / (lin[1] - lin[0])


@pytest.mark.parametrize("command", [0.0, 0.5, 1.0])
def test_saturating_variant_dissipates_and_keeps_z_bounded(command):
    d = _saturating()
    lp = loop(d, AMPLITUDE, FREQUENCY, command, cycles=4)
    assert lp.energy() > 0
    # the Bouc-Wen bound (A / (beta + gamma))**(1/2), up to the smoothing's excess
    assert np.max(np.abs(lp.states["z"])) <= 1.01 * d.z_bound()


def test_saturating_variant_holds_its_parents_parameters_and_checks_its_own():
    assert dict(SaturatingBoucWen.fit_holds) == dict(ShearThinningBoucWen.fit_holds)
    assert "u_s" not in SaturatingBoucWen.fit_holds
    assert SaturatingBoucWen.command_dynamics == ("eta",)
    assert ms.damper("modified-bouc-wen-saturating", SATURATING, command=CURRENT).model \
        == "modified-bouc-wen-saturating"
    with pytest.raises(ParameterError, match="u_s"):
        _saturating({**SATURATING, "u_s": 0.0})
    # c0 + c1 is checked on the laws in the field: 2000 - 4000 g**2 N s/m is
    # positive at g(1 A) = 0.65 A but not at 1 A, where the parent refuses it
    concave = {**SATURATING, "c0a": 1000.0, "c0b": 0.0, "c0c": -2000.0, "c1a": 1000.0, "c1b": 0.0, "c1c": -2000.0}
    _saturating(concave)
    with pytest.raises(ParameterError, match="c0 \\+ c1"):
        ShearThinningBoucWen({k: v for k, v in concave.items() if k != "u_s"}, command=CURRENT)
    with pytest.raises(ParameterError, match="c0 \\+ c1"):
        _saturating({**concave, "c0c": -3000.0, "c1c": -3000.0})
