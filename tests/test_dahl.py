"""Tests of the Dahl family: Dahl (thesis eq. 3.24-3.25) and the modified Dahl
model of Zhou and Qu (eq. 3.26-3.27 with 3.18a, 3.18c and the filter 3.19).

References are written here from the equations with numpy and integrated
with scipy, independently of the CasADi expressions under test, with the
same smoothing and the same initial state.

No published parameter set for either model was found (the thesis's Table
4-3 is missing), so the tests use the plausible sets below: a friction force
that builds up over about 1 mm of stroke (``rho = 1000 1/m``), a Coulomb
force of a few hundred newtons rising with the command, viscous damping of
the order of Spencer's ``c0`` and his filter bandwidth ``eta = 190 1/s``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.dampers import damper
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.dampers.dahl import Dahl, ModifiedDahl
from mrsuspension.simulation.hysteresis import loop
from mrsuspension.model.parameters import ParameterError
from mrsuspension.model.vehicle import QuarterCarModel
from reference import library_and_scipy_over_bump

VOLTAGE = CommandSpec("voltage", 0.0, 2.25)
AMPLITUDE, FREQUENCY = 0.015, 2.5  # m, Hz
OMEGA = 2 * math.pi * FREQUENCY
DAHL = dict(rho=1000.0, fc_a=400.0, fc_b=600.0)
MODIFIED = dict(c0a=1500.0, c0b=2000.0, fc_a=300.0, fc_b=600.0, k0=1000.0, sigma=800.0, f0=20.0, eta=190.0)
LAST = slice(-401, None)  # the last (closed) cycle of a 3-cycle, 400-point loop


def force_range(f):
    return float(np.max(f) - np.min(f))


def loop_grid(cycles=3, points=400):
    return np.arange(1, cycles * points + 1) / (FREQUENCY * points)


def dahl_rate_np(z, v, rho, eps):
    return rho * (v - v * np.tanh(v / eps) * z)


def integrate(rhs, y0, grid):
    sol = solve_ivp(rhs, (0.0, grid[-1]), y0, method="Radau", t_eval=grid, rtol=1e-10, atol=1e-14)
    assert sol.success, sol.message
    return sol.y


def dahl_reference(p, u, eps, grid):
    """(force, z) of the Dahl damper on ``grid``."""
    def rhs(t, y):
        return [dahl_rate_np(y[0], AMPLITUDE * OMEGA * math.cos(OMEGA * t), p["rho"], eps)]
    z = integrate(rhs, [0.0], grid)[0]
    return (p["fc_a"] + p["fc_b"] * u) * z, z


def modified_reference(p, u, eps, grid):
    """Force of the modified Dahl damper on ``grid``; filter starts at the command."""
    def rhs(t, y):
        v = AMPLITUDE * OMEGA * math.cos(OMEGA * t)
        return [dahl_rate_np(y[0], v, p["sigma"], eps), -p["eta"] * (y[1] - u)]
    z, uf = integrate(rhs, [0.0, u], grid)
    x, v = AMPLITUDE * np.sin(OMEGA * grid), AMPLITUDE * OMEGA * np.cos(OMEGA * grid)
    return (p["k0"] * x + (p["c0a"] + p["c0b"] * uf) * v + (p["fc_a"] + p["fc_b"] * uf) * z - p["f0"])


def dahl_energy_exact(fc, rho, a):
    """Energy per steady cycle of the exact Dahl element ``fc z`` [J].

    On the rising branch ``dz/dx = rho (1 - z)``; the steady peak is
    ``z_m = tanh(rho a)`` and ``integral z dx`` around the loop is
    ``4 (a - tanh(rho a) / rho)``.
    """
    return fc * 4 * (a - math.tanh(rho * a) / rho)


def smoothed_overshoot_bound(rho, eps, a, w):
    """How far the smoothed Dahl variable can pass 1 on ``a sin(w t)`` (module notes of dahl.py):
    ``rho eps^2 / (a w^2) * integral_0^inf s (1 - tanh s) ds`` with the integral ``pi^2 / 24``."""
    return rho * eps ** 2 * math.pi ** 2 / (24 * a * w ** 2)


# --- Dahl --------------------------------------------------------------------

def test_catalogue_names():
    assert type(damper("dahl", DAHL)) is Dahl
    assert type(damper("modified-dahl", MODIFIED)) is ModifiedDahl


@pytest.mark.parametrize("u", [0.0, 1.5])
def test_dahl_loop_matches_scipy(u):
    d = Dahl(DAHL, command=VOLTAGE)
    L = loop(d, AMPLITUDE, FREQUENCY, u)
    ref, _ = dahl_reference(DAHL, u, d.smoothing, loop_grid())
    assert np.allclose(L.t, loop_grid()[LAST])
    assert np.max(np.abs(L.force - ref[LAST])) / force_range(ref[LAST]) < 5e-3


@pytest.mark.parametrize("eps", [1e-2, 1e-3])
def test_dahl_variable_stays_bounded(eps):
    d = Dahl(DAHL, smoothing=eps)
    L = loop(d, AMPLITUDE, FREQUENCY, 0.0)
    zmax = np.max(np.abs(L.states["z"]))
    bound = smoothed_overshoot_bound(DAHL["rho"], eps, AMPLITUDE, OMEGA)
    assert zmax > 0.99  # rho a = 15: the loop saturates, so the bound is really tested
    assert zmax <= 1 + 1.01 * bound + 1e-7  # 1e-7: IDAS tolerance on z
    # the reference obeys the same bound
    _, z_ref = dahl_reference(DAHL, 0.0, eps, loop_grid())
    assert np.max(np.abs(z_ref)) <= 1 + 1.01 * bound


def test_dahl_overshoot_vanishes_with_smoothing():
    over = [np.max(np.abs(loop(Dahl(DAHL, smoothing=eps), AMPLITUDE, FREQUENCY, 0.0).states["z"])) - 1
            for eps in (1e-2, 1e-3)]
    assert over[0] > 0 and over[1] < over[0] / 50  # eps^2 scaling: a factor 100 expected


def test_dahl_energy_converges_to_the_exact_loop():
    exact = dahl_energy_exact(DAHL["fc_a"] + DAHL["fc_b"] * 1.0, DAHL["rho"], AMPLITUDE)
    errors = []
    for eps in (1e-2, 1e-3, 1e-4):
        L = loop(Dahl(DAHL, command=VOLTAGE, smoothing=eps), AMPLITUDE, FREQUENCY, 1.0, points_per_cycle=2000)
        errors.append(abs(L.energy() - exact) / exact)
    assert errors[1] < errors[0] / 5 and errors[2] < errors[1] / 5
    assert errors[2] < 1e-5


def test_dahl_converges_as_smoothing_shrinks():
    forces = [loop(Dahl(DAHL, command=VOLTAGE, smoothing=eps), AMPLITUDE, FREQUENCY, 1.0).force
              for eps in (1e-2, 1e-3, 1e-4)]
    d1, d2 = np.max(np.abs(forces[0] - forces[1])), np.max(np.abs(forces[1] - forces[2]))
    assert d2 < d1 / 10 and d2 / force_range(forces[2]) < 1e-3


def test_dahl_large_rho_is_coulomb_friction():
    # rho -> inf: z = sign(v) immediately after each reversal, F = fc sign(v),
    # energy 4 a fc per cycle; the exact loop falls short by 4 fc tanh(rho a) / rho.
    for rho in (1e3, 1e4):
        L = loop(Dahl({**DAHL, "rho": rho, "fc_b": 0.0}, smoothing=1e-4), AMPLITUDE, FREQUENCY, 0.0,
                 points_per_cycle=2000)
        coulomb = 4 * AMPLITUDE * DAHL["fc_a"]
        assert 0 < 1 - L.energy() / coulomb < 1.05 / (rho * AMPLITUDE)


def test_dahl_force_and_energy_grow_with_command():
    d = Dahl(DAHL, command=VOLTAGE)
    loops = [loop(d, AMPLITUDE, FREQUENCY, u) for u in (0.0, 1.0, 2.0)]
    ranges = [force_range(L.force) for L in loops]
    energies = [L.energy() for L in loops]
    assert ranges[0] < ranges[1] < ranges[2] and 0 < energies[0] < energies[1] < energies[2]
    # F = fc(u) z with z independent of u: ranges scale with fc(u)
    assert ranges[2] / ranges[0] == pytest.approx((400 + 1200) / 400, rel=1e-6)


def test_dahl_rest_state():
    assert Dahl(DAHL).rest_state(0.3, 1.0) == {"z": 0.0}


@pytest.mark.parametrize("values, name", [
    ({"fc_a": 400.0}, "rho"),                   # missing
    ({**DAHL, "sigma": 1.0}, "sigma"),          # unknown
    ({**DAHL, "rho": -1.0}, "rho"),             # negative
    ({**DAHL, "fc_a": -1.0}, "fc_a"),
])
def test_dahl_bad_parameters_name_the_parameter(values, name):
    with pytest.raises(ParameterError, match=f"'?{name}'?"):
        Dahl(values)


# --- modified Dahl --------------------------------------------------------------

@pytest.mark.parametrize("u", [0.0, 1.5])
def test_modified_dahl_loop_matches_scipy(u):
    d = ModifiedDahl(MODIFIED, command=VOLTAGE)
    L = loop(d, AMPLITUDE, FREQUENCY, u)
    ref = modified_reference(MODIFIED, u, d.smoothing, loop_grid())[LAST]
    assert np.max(np.abs(L.force - ref)) / force_range(ref) < 5e-3


def test_modified_dahl_energy_per_cycle_is_viscous_plus_dahl():
    # k0 x and f0 do no net work per cycle; the dashpot gives pi c0 a^2 w.
    for u in (0.0, 1.5):
        L = loop(ModifiedDahl(MODIFIED, command=VOLTAGE, smoothing=1e-4), AMPLITUDE, FREQUENCY, u,
                 points_per_cycle=2000)
        c0 = MODIFIED["c0a"] + MODIFIED["c0b"] * u
        fc = MODIFIED["fc_a"] + MODIFIED["fc_b"] * u
        exact = math.pi * c0 * AMPLITUDE ** 2 * OMEGA + dahl_energy_exact(fc, MODIFIED["sigma"], AMPLITUDE)
        assert L.energy() == pytest.approx(exact, rel=1e-4)


def test_modified_dahl_force_range_grows_with_command():
    d = ModifiedDahl(MODIFIED, command=VOLTAGE)
    ranges = [force_range(loop(d, AMPLITUDE, FREQUENCY, u).force) for u in (0.0, 1.0, 2.0)]
    assert ranges[0] < ranges[1] < ranges[2]


def test_modified_dahl_without_viscous_spring_and_field_terms_is_dahl():
    p = dict(MODIFIED, c0a=0.0, c0b=0.0, fc_b=0.0, k0=0.0, f0=0.0)
    a = loop(ModifiedDahl(p, command=VOLTAGE), AMPLITUDE, FREQUENCY, 1.0)
    b = loop(Dahl(dict(rho=p["sigma"], fc_a=p["fc_a"])), AMPLITUDE, FREQUENCY, 0.0)
    assert np.max(np.abs(a.force - b.force)) / force_range(b.force) < 1e-6


def test_modified_dahl_offset_is_subtracted_and_spring_is_linear():
    # eq. 3.26 writes "- f0"; with the filter at rest and z = 0 the static force is k0 x - f0
    d = ModifiedDahl(MODIFIED, command=VOLTAGE)
    eq = QuarterCarModel(ms.quarter_car(), d, ms.flat()).equilibrium(1.0)
    x = eq["signals"]["suspension_deflection"]
    assert eq["signals"]["mr_force"] == pytest.approx(MODIFIED["k0"] * x - MODIFIED["f0"], abs=1e-9)
    assert eq["states"]["u_filtered"] == 1.0 and eq["states"]["z"] == 0.0


def test_modified_dahl_command_filter_is_first_order():
    # A command step at t_s: the filtered command is u (1 - exp(-eta (t - t_s))).
    # (On a flat road, where the car rests until the step, ms.simulate at these
    # tolerances fails with IDA_ERR_FAIL; the bump keeps the solver's steps short.)
    d = ModifiedDahl(MODIFIED, command=VOLTAGE)
    model = QuarterCarModel(ms.quarter_car(), d, ms.bump())
    t_s, u = 0.1005, 1.5  # between output times: the step is held from the next one, 0.101 s
    res = ms.simulate(model, duration=0.2, dt=1e-3, command=lambda t: u if t >= t_s else 0.0,
                      rtol=1e-9, atol=1e-12)
    t = res.t
    expected = np.where(t > 0.101, u * (1 - np.exp(-MODIFIED["eta"] * (t - 0.101))), 0.0)
    assert np.max(np.abs(res["u_filtered"] - expected)) < 1e-6 * u
    # c0 and Fc follow the filtered command, not the raw one (eq. 3.18 with 3.19)
    p = MODIFIED
    d_, v_, z = res["suspension_deflection"], res["suspension_velocity"], res["z"]
    law = (p["k0"] * d_ + (p["c0a"] + p["c0b"] * expected) * v_
           + (p["fc_a"] + p["fc_b"] * expected) * z - p["f0"])
    assert np.max(np.abs(res["mr_force"] - law)) < 1e-3 * force_range(law)


@pytest.mark.parametrize("over, name", [
    ({"eta": 0.0}, "eta"),
    ({"sigma": -1.0}, "sigma"),
    ({"k0": -1.0}, "k0"),
    ({"c0b": -1.0}, "c0b"),
])
def test_modified_dahl_bad_parameters_name_the_parameter(over, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        ModifiedDahl({**MODIFIED, **over})


def test_modified_dahl_missing_and_unknown_parameters_are_named():
    values = dict(MODIFIED)
    del values["sigma"]
    with pytest.raises(ParameterError, match="'sigma'"):
        ModifiedDahl(values)
    # the thesis's name for the Coulomb force is not a parameter here: the error lists fc_a
    with pytest.raises(ParameterError, match="alpha_a.*fc_a"):
        ModifiedDahl({**MODIFIED, "alpha_a": 300.0})


def test_modified_dahl_negative_offset_allowed():
    assert ModifiedDahl({**MODIFIED, "f0": -20.0}).parameters["f0"].value == -20.0


@pytest.mark.parametrize("model", ["dahl", "modified-dahl"])
def test_quarter_car_over_bump_runs(model):
    d = damper(model, DAHL if model == "dahl" else MODIFIED, command=VOLTAGE)
    res = ms.simulate(QuarterCarModel(ms.quarter_car(), d, ms.bump()), duration=2.0, command=1.0)
    assert np.all(np.isfinite(res["body_acceleration"]))
    # The smoothed z passes 1 by ~ rho eps^2 / (relative acceleration at reversal): 1e-4 to 1e-3 here.
    assert np.max(np.abs(res["z"])) < 1.001


# --- quarter car against scipy ---------------------------------------------------


@pytest.mark.parametrize("model", ["dahl", "modified-dahl"])
def test_quarter_car_over_bump_matches_scipy(model):
    # The whole composed model (car, road pieces, equilibrium, IDAS) against the
    # numpy laws of this file integrated by scipy, at a constant 1 V.
    u = 1.0
    car = ms.load_vehicle("thesis")
    d = damper(model, DAHL if model == "dahl" else MODIFIED, command=VOLTAGE)
    eps = d.smoothing
    if model == "dahl":
        p = DAHL

        def rates(x, v, s):
            return [dahl_rate_np(s[0], v, p["rho"], eps)]

        def force(x, v, s):
            return (p["fc_a"] + p["fc_b"] * u) * s[0]
    else:
        p = MODIFIED

        def rates(x, v, s):  # z, u_filtered
            return [dahl_rate_np(s[0], v, p["sigma"], eps), -p["eta"] * (s[1] - u)]

        def force(x, v, s):
            return (p["k0"] * x + (p["c0a"] + p["c0b"] * s[1]) * v + (p["fc_a"] + p["fc_b"] * s[1]) * s[0]
                    - p["f0"])

    res, Y, F, rest, eq = library_and_scipy_over_bump(car, d, u, rates, force)
    assert np.max(np.abs(rest)) < 1e-9  # the library's equilibrium is one of the numpy model too
    # IDAS at rtol 1e-9 against LSODA at 1e-11: measured 1.1e-10 m (dahl), 7e-11 m (modified)
    # on a body travel of 0.07 m, and 1.6e-8, 4e-9 of the force range
    assert np.max(np.abs(res["z_b"] - Y[0])) < 1e-8
    assert np.max(np.abs(res["mr_force"] - F)) / force_range(F) < 1e-6
    assert np.ptp(Y[0]) > 0.05 and force_range(F) > 1000.0  # the bump really drives the damper
