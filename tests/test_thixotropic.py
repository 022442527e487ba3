"""Tests of the thixotropic variant of the shear-thinning modified Bouc-Wen
damper (``modified-bouc-wen-thixotropic``): its loops against an independent
scipy integration of its equations, its limit (no thixotropy: the parent
model), the bound of its structural state and where that state settles, its
dissipation, and its holds.

The convergence of a default fit on the ten shipped tests and on a
random-excitation test is in ``test_fit.py`` (every catalogue model).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.loops import loop
from mrsuspension.parameters import ParameterError
from test_boucwen import AMPLITUDE, CYCLES, FREQUENCY, PPC, THINNING, _grid, _relative_error, _stroke, \
    _thinning_laws, _zdot

#: The shear-thinning values of test_boucwen (fitted to the measured tests,
#: amperes) with a structure that breaks down at speeds of the order of the
#: tests' and rebuilds over a fifth of a second (short, so that three cycles
#: show it change).
THIXO = dict(THINNING, tau=0.2, v_s=0.05)
CURRENT = CommandSpec("current", 0.0, 1.0)


def _thixotropic(values=None, smoothing=1e-3):
    from mrsuspension.dampers.boucwen import ThixotropicBoucWen
    return ThixotropicBoucWen(values or THIXO, command=CURRENT, smoothing=smoothing)


def _shear_thinning(values=None):
    from mrsuspension.dampers.boucwen import ShearThinningBoucWen
    return ShearThinningBoucWen(values or THINNING, command=CURRENT, smoothing=1e-3)


def thixotropic_reference(p, command, amplitude=AMPLITUDE, frequency=FREQUENCY, cycles=CYCLES, ppc=PPC, eps=1e-3):
    """The model integrated with scipy from its equations (written here, not
    the library's): the shear-thinning model's states and the structure
    ``lam``; returns (t, F, lam) of the last cycle."""

    def ydot_of(x, v, z, y, uf, lam):
        alpha, c0, c1 = _thinning_laws(p, uf, v)
        c0 = lam * c0
        return (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1), c1

    w = 2 * math.pi * frequency

    def rhs(t, s):
        z, y, uf, lam = s
        x, v = amplitude * math.sin(w * t), amplitude * w * math.cos(w * t)
        ydot, _ = ydot_of(x, v, z, y, uf, lam)
        return [_zdot(z, v - ydot, p, eps), ydot, -p["eta"] * (uf - command),
                ((1 - lam) - lam * v * math.tanh(v / eps) / p["v_s"]) / p["tau"]]

    t, last = _grid(cycles, ppc, frequency)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0, float(command), 1.0], method="LSODA", t_eval=t,
                    rtol=1e-11, atol=1e-14)
    assert sol.success, sol.message
    z, y, uf, lam = sol.y
    x, v = _stroke(t, amplitude, frequency)
    ydot, c1 = ydot_of(x, v, z, y, uf, lam)
    force = c1 * ydot + p["k1"] * (x - p["x0"]) + p.get("f0", 0.0)
    return t[last], force[last], lam[last]


@pytest.mark.parametrize("command", [0.0, 0.5, 1.0])
def test_loop_matches_independent_integration(command):
    d = _thixotropic({**THIXO, "k1": 800.0, "x0": 0.01, "f0": 5.0})
    lp = loop(d, AMPLITUDE, FREQUENCY, command, cycles=CYCLES, points_per_cycle=PPC)
    t, force, lam = thixotropic_reference(d.parameters.valuesdict(), command)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    assert _relative_error(lp.force, force) < 1e-5
    assert np.max(np.abs(lp.states["lam"] - lam)) < 1e-5
    # the structure did break down: the test is not the parent model's
    assert np.max(lam) < 0.9


def test_without_thixotropy_it_is_the_shear_thinning_model():
    """v_s far above any speed: the structure stays whole (lam = 1 - O(|v| / v_s))
    and the loops are the parent model's."""
    a = loop(_thixotropic({**THIXO, "v_s": 1e6}), AMPLITUDE, FREQUENCY, 0.6)
    b = loop(_shear_thinning(), AMPLITUDE, FREQUENCY, 0.6)
    assert np.min(a.states["lam"]) > 1 - 1e-6
    assert _relative_error(a.force, b.force) < 1e-5


@pytest.mark.parametrize("eps", [1e-2, 1e-3])
def test_structure_stays_in_its_bounds(eps):
    """0 < lam <= 1 from the rest state, whatever the command and smoothing
    (its rate is <= 0 at 1 and > 0 at 0); it starts whole at rest."""
    d = _thixotropic(smoothing=eps)
    assert d.rest_state(0.002, 0.3)["lam"] == 1.0
    for command in (0.0, 1.0):
        lam = loop(d, AMPLITUDE, FREQUENCY, command, cycles=5).states["lam"]
        assert np.all(lam > 0) and np.all(lam <= 1 + 1e-9)
        assert np.min(lam) < 0.5  # it does break down at these speeds


def test_structure_settles_at_the_level_the_mean_speed_sets():
    """With a slow structure (tau 20 cycles) lam hardly moves within a cycle
    and settles where its mean rate vanishes: lam = 1 / (1 + mean|v| / v_s),
    mean|v| = 2 a w / pi on a sine; a test twice as fast thins the dashpot
    more."""
    settled = []
    for f in (FREQUENCY, 2 * FREQUENCY):
        tau = 20 / f
        d = _thixotropic({**THIXO, "tau": tau})
        lam = loop(d, AMPLITUDE, f, 0.0, cycles=int(8 * tau * f)).states["lam"]
        mean_speed = 2 * AMPLITUDE * 2 * math.pi * f / math.pi
        want = 1 / (1 + mean_speed / THIXO["v_s"])
        assert np.ptp(lam) < 0.05 * want
        assert np.mean(lam) == pytest.approx(want, rel=0.01)
        settled.append(np.mean(lam))
    assert settled[1] < settled[0]


@pytest.mark.parametrize("command", [0.0, 0.5, 1.0])
def test_dissipates_energy_every_cycle_and_no_more_than_the_whole_fluid(command):
    """The energy a cycle takes is positive; breaking the structure down
    thins the dashpot (0 < lam <= 1), so the loop takes less than the
    parent model's with the structure whole, and more than with no
    high-velocity dashpot at all."""
    e = loop(_thixotropic(), AMPLITUDE, FREQUENCY, command).energy()
    whole = loop(_shear_thinning(), AMPLITUDE, FREQUENCY, command).energy()
    none = loop(_shear_thinning({**THINNING, "c0a": 1e-9, "c0b": 0.0, "c0c": 0.0}), AMPLITUDE, FREQUENCY,
                command).energy()
    assert 0 < none < e < whole


def test_holds_and_bad_values():
    from mrsuspension.dampers.boucwen import ShearThinningBoucWen, ThixotropicBoucWen
    assert set(ThixotropicBoucWen.fit_holds) == set(ShearThinningBoucWen.fit_holds) | {"tau"}
    assert ThixotropicBoucWen.command_dynamics == ("eta",)
    d = ms.damper("modified-bouc-wen-thixotropic", THIXO, command=CURRENT)
    assert d.model == "modified-bouc-wen-thixotropic" and d.state_names[-1] == "lam"
    for name in ("tau", "v_s"):
        with pytest.raises(ParameterError, match=name):
            _thixotropic({**THIXO, name: 0.0})
