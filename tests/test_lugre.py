"""Tests of the LuGre damper family (mrsuspension.dampers.lugre).

No published parameter set was found for these models, so the tests use the
plausible sets in ``PARAMS``: a bristle (MR fluid) deflection of about 1 mm
before sliding, a sliding force of a few hundred newtons at zero command
rising to 1-2 kN at 1-2 V (or A) (model II: 800 N at every command, its
yield level does not depend on the command), and viscous slopes of
1-5 kN s/m, the order of a passenger-car MR damper driven at 15 mm and 2.5 Hz.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.dampers.lugre import LuGre, ModifiedLuGre1, ModifiedLuGre2, ModifiedLuGre3
from mrsuspension.simulation.hysteresis import damper_dae, loop
from mrsuspension.model.parameters import ParameterError
from reference import library_and_scipy_over_bump

A, FREQ = 0.015, 2.5           # stroke amplitude [m] and frequency [Hz] of the loop tests
W = 2 * math.pi * FREQ

PARAMS = {
    "lugre": dict(sigma0a=3e5, sigma0b=8e5, sigma1=300.0, sigma2a=1000.0, sigma2b=1500.0,
                  g_c=1e-3, g_s=1.5e-3, v_s=0.02),
    "modified-lugre-1": dict(sigma_a=3e5, sigma0=8e5, sigma1=300.0, sigma2=1000.0, sigma_b=1500.0,
                             a0=1.25e-3),
    "modified-lugre-2": dict(sigma0a=3e5, sigma0b=3e5, sigma1=300.0, sigma2a=1000.0, sigma2b=2000.0,
                             a0=1 / 800),
    "modified-lugre-3": dict(f0=50.0, alpha=1000.0, beta_a=3e5, beta_b=1e6, gamma_a=1000.0, gamma_b=2000.0,
                             delta_a=2000.0, delta_b=500.0, epsilon_a=300.0, epsilon_b=100.0),
}
MODELS = list(PARAMS)
CLASSES = {"lugre": LuGre, "modified-lugre-1": ModifiedLuGre1, "modified-lugre-2": ModifiedLuGre2,
           "modified-lugre-3": ModifiedLuGre3}


def make(model, smoothing=1e-3, **changes):
    return ms.damper(model, {**PARAMS[model], **changes}, smoothing=smoothing)


# -- independent numpy reference ------------------------------------------------
# Written from the equations in the docstrings, not from the module: the same
# smooth |v| = v tanh(v/eps), the same parameters.

def reference_law(model, p, u):
    """(k(v), force(x, v, z, zdot)) of one model at a constant command, numpy."""
    if model == "lugre":
        def k(v):
            return 1.0 / (p["g_c"] + (p["g_s"] - p["g_c"]) * np.exp(-(v / p["v_s"]) ** 2))

        def force(x, v, z, zd):
            return ((p["sigma0a"] + p["sigma0b"] * u) * z + p["sigma1"] * zd
                    + (p["sigma2a"] + p["sigma2b"] * u) * v)
    elif model == "modified-lugre-1":
        def k(v):
            return p["sigma0"] * p["a0"] + 0 * v

        def force(x, v, z, zd):
            return (p["sigma_a"] * z + p["sigma0"] * u * z + p["sigma1"] * zd + p["sigma2"] * v
                    + p["sigma_b"] * u * v)
    elif model == "modified-lugre-2":
        def k(v):
            return (p["sigma0a"] + p["sigma0b"] * u) * p["a0"] + 0 * v

        def force(x, v, z, zd):
            return ((p["sigma0a"] + p["sigma0b"] * u) * z + p["sigma1"] * zd
                    + (p["sigma2a"] + p["sigma2b"] * u) * v)
    else:
        def k(v):
            return p["alpha"] + 0 * v

        def force(x, v, z, zd):
            c = {n: p[f"{n}_a"] + p[f"{n}_b"] * u for n in ("beta", "gamma", "delta", "epsilon")}
            return p["f0"] + c["beta"] * z + c["gamma"] * v + c["delta"] * x + c["epsilon"] * zd
    return k, force


def reference_loop(model, p, u, eps, t, amplitude=A, frequency=FREQ):
    """Force at times ``t`` for ``x = a sin(2 pi f t)`` from z(0) = 0, by Radau."""
    w = 2 * math.pi * frequency
    k, force = reference_law(model, p, u)

    def stroke(tt):
        return amplitude * np.sin(w * tt), amplitude * w * np.cos(w * tt)

    def rhs(tt, y):
        _, v = stroke(tt)
        return [v - k(v) * v * np.tanh(v / eps) * y[0]]

    def jac(tt, y):
        _, v = stroke(tt)
        return [[-k(v) * v * np.tanh(v / eps)]]

    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0], method="LSODA", jac=jac, t_eval=t, rtol=1e-10, atol=1e-14)
    assert sol.success
    x, v = stroke(t)
    z = sol.y[0]
    zd = v - k(v) * v * np.tanh(v / eps) * z
    return force(x, v, z, zd)


CASES = [(m, a, f, u) for m in MODELS for (a, f, u) in ((A, FREQ, 0.0), (A, FREQ, 1.0), (A, FREQ, 2.0),
                                                        (0.004, 8.0, 1.5))]


@pytest.mark.parametrize("model, amplitude, frequency, command", CASES)
def test_loop_matches_independent_integration(model, amplitude, frequency, command):
    d = make(model)
    L = loop(d, amplitude, frequency, command, cycles=3, points_per_cycle=400)
    grid = np.arange(1, 3 * 400 + 1) / (400 * frequency)
    assert np.allclose(L.t, grid[-401:], rtol=0, atol=1e-12)
    ref = reference_loop(model, PARAMS[model], command, d.smoothing, grid, amplitude, frequency)[-401:]
    err = np.max(np.abs(L.force - ref)) / (L.force_max - L.force_min)
    assert err < 5e-3, f"{model} at {command}: max error {err:.2e} of the force range"


@pytest.mark.parametrize("model", MODELS)
def test_smoothing_converges_second_order(model):
    # The smooth |v| only matters within a few eps of a reversal, where z
    # overshoots by ~ eps^2 / |a|: differences should fall ~100x per decade.
    forces = [loop(make(model, smoothing=e), A, FREQ, 1.0).force for e in (1e-2, 1e-3, 1e-4)]
    span = forces[0].max() - forces[0].min()
    d1 = np.max(np.abs(forces[0] - forces[1])) / span
    d2 = np.max(np.abs(forces[1] - forces[2])) / span
    assert d2 < 0.03 * d1, (d1, d2)
    assert d2 < 1e-4


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("command", [0.0, 2.0])
def test_z_stays_within_its_bound(model, command):
    d = make(model)
    L = loop(d, A, FREQ, command)
    zmax = np.max(np.abs(L.states["z"]))
    bound = d.z_bound(command)
    # first-order overshoot of the smooth |v| at a reversal (module notes),
    # with a factor 2 for the sampling and solver tolerance
    overshoot = (math.pi ** 2 / 24) * d.smoothing ** 2 / (A * W ** 2)
    assert zmax <= bound + 2 * overshoot, (zmax, bound)
    # and the loop does reach saturation (otherwise the check says nothing);
    # for the LuGre the high-speed level g_c is the one reached
    reached = PARAMS[model]["g_c"] if model == "lugre" else bound
    assert zmax > 0.99 * reached


@pytest.mark.parametrize("model", MODELS)
def test_positive_energy_per_cycle_and_force_grows_with_command(model):
    d = make(model)
    ls = [loop(d, A, FREQ, u) for u in (0.0, 1.0, 2.0)]
    energies = [L.energy() for L in ls]
    assert all(e > 0 for e in energies), energies
    assert ls[0].force_max < ls[1].force_max < ls[2].force_max
    assert energies[0] < energies[1] < energies[2]


def _closed_form_energy(model, p, u):
    """Energy per cycle [J] of the non-smooth law with sigma1 = epsilon = 0.

    After a reversal z climbs from -1/k to 1/k as z = (1 - 2 exp(-k s))/k in
    the travel s, so the stiffness term K z dissipates 4 A K/k (1 - 1/(k A))
    per cycle (exp(-2 k A) dropped), the viscous term pi c A^2 w; f0 and
    delta x do no work over a cycle.
    """
    if model == "lugre":      # with g_s = g_c, k = 1/g_c
        K, k, c = p["sigma0a"] + p["sigma0b"] * u, 1 / p["g_c"], p["sigma2a"] + p["sigma2b"] * u
    elif model == "modified-lugre-1":
        K, k, c = p["sigma_a"] + p["sigma0"] * u, p["sigma0"] * p["a0"], p["sigma2"] + p["sigma_b"] * u
    elif model == "modified-lugre-2":
        K = p["sigma0a"] + p["sigma0b"] * u
        k, c = K * p["a0"], p["sigma2a"] + p["sigma2b"] * u
    else:
        K, k, c = p["beta_a"] + p["beta_b"] * u, p["alpha"], p["gamma_a"] + p["gamma_b"] * u
    return 4 * A * K / k * (1 - 1 / (k * A)) + math.pi * c * A ** 2 * W


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("command", [0.0, 1.5])
def test_energy_matches_closed_form_without_bristle_damping(model, command):
    changes = {"epsilon_a": 0.0, "epsilon_b": 0.0} if model == "modified-lugre-3" else {"sigma1": 0.0}
    if model == "lugre":
        changes["g_s"] = PARAMS["lugre"]["g_c"]
    d = make(model, **changes)
    E = loop(d, A, FREQ, command).energy()
    expected = _closed_form_energy(model, {**PARAMS[model], **changes}, command)
    assert abs(E / expected - 1) < 1e-4, (E, expected)


def _steady_sliding_force(d, v0, command, travel):
    """Force after sliding ``travel`` [m] at constant ``v0`` from rest, via IDAS."""
    dae = damper_dae(d, lambda t: (v0 * t, v0 + 0 * t))
    T = travel / v0
    F = ca.integrator("ramp", "idas", dae.casadi_dict(), 0.0, [T],
                      {"abstol": 1e-12, "reltol": 1e-10, "calc_ic": True})
    r = F(x0=[0.0], z0=[0.0, 0.0, v0], p=dae.parameter_vector(), u=command)
    return float(np.asarray(r["zf"])[0, -1]), v0 * T


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("v0", [0.02, 0.1, -0.3])
def test_steady_sliding_force(model, v0):
    # At constant velocity z settles to sign(v)/k: F is the static
    # (Stribeck) curve of each model, given by steady_force.
    d = make(model)
    for u in (0.0, 1.0):
        # 30 deflection scales of travel: exp(-30) of the transient is left
        f, x_end = _steady_sliding_force(d, v0, u, travel=30 * d.z_bound(u) * np.sign(v0))
        assert f == pytest.approx(float(d.steady_force(v0, u, x_end)), rel=1e-6)


def test_lugre_stribeck_curve():
    # At v = v_s the steady deflection is g_c + (g_s - g_c)/e (Canudas de Wit 1995).
    d = make("lugre")
    p = PARAMS["lugre"]
    f, _ = _steady_sliding_force(d, p["v_s"], 1.0, travel=0.03)
    g = p["g_c"] + (p["g_s"] - p["g_c"]) / math.e
    assert f == pytest.approx((p["sigma0a"] + p["sigma0b"]) * g + (p["sigma2a"] + p["sigma2b"]) * p["v_s"],
                              rel=1e-6)


def test_mlgm2_yield_level_does_not_depend_on_command():
    d = make("modified-lugre-2")
    p = PARAMS["modified-lugre-2"]
    v0 = 0.05
    for u in (0.0, 2.0):
        f, _ = _steady_sliding_force(d, v0, u, travel=30 * d.z_bound(u))
        assert f - (p["sigma2a"] + p["sigma2b"] * u) * v0 == pytest.approx(1 / p["a0"], rel=1e-6)


def test_mlgm2_stiff_bristles_give_coulomb_plus_viscous():
    # sigma1 = 0 and sigma0 -> large: F -> sign(v)/a0 + sigma2 v (Bingham).
    # After a reversal z = (1 - 2 exp(-k s))/k in the travel s, so at
    # mid-stroke (s >= A/2) the force is within (2/a0) exp(-k A/2) of it.
    p = PARAMS["modified-lugre-2"]
    errors = []
    for s0 in (1e5, 3e5, 1e6):
        L = loop(make("modified-lugre-2", sigma1=0.0, sigma0a=s0, sigma0b=0.0), A, FREQ, 1.0)
        bingham = np.sign(L.v) / p["a0"] + (p["sigma2a"] + p["sigma2b"]) * L.v
        mid = np.abs(L.x) < 0.5 * A
        err = np.max(np.abs(L.force - bingham)[mid])
        span = L.force_max - L.force_min
        assert err <= 2 / p["a0"] * math.exp(-s0 * p["a0"] * A / 2) + 1e-6 * span
        errors.append(err / span)
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-4


def test_mlgm3_without_offset_and_spring_is_mlgm1():
    p1 = PARAMS["modified-lugre-1"]
    m3 = ms.damper("modified-lugre-3", dict(
        f0=0.0, alpha=p1["sigma0"] * p1["a0"], beta_a=p1["sigma_a"], beta_b=p1["sigma0"],
        gamma_a=p1["sigma2"], gamma_b=p1["sigma_b"], epsilon_a=p1["sigma1"]))
    m1 = make("modified-lugre-1")
    for u in (0.0, 1.5):
        a, b = loop(m1, A, FREQ, u), loop(m3, A, FREQ, u)
        assert np.max(np.abs(a.force - b.force)) < 1e-6 * (a.force_max - a.force_min)


def test_mlgm2_at_a_fixed_command_is_lugre_with_constant_g():
    p = PARAMS["modified-lugre-2"]
    u = 1.5
    s0 = p["sigma0a"] + p["sigma0b"] * u
    g = 1 / (s0 * p["a0"])
    lg = ms.damper("lugre", dict(sigma0a=s0, sigma1=p["sigma1"], sigma2a=p["sigma2a"] + p["sigma2b"] * u,
                                 g_c=g, g_s=g, v_s=0.01))
    a, b = loop(make("modified-lugre-2"), A, FREQ, u), loop(lg, A, FREQ, 0.0)
    assert np.max(np.abs(a.force - b.force)) < 1e-6 * (a.force_max - a.force_min)


def test_mlgm3_loop_is_symmetric_about_f0():
    # x, v and the settled z change sign over half a period: F - f0 does too.
    d = make("modified-lugre-3")
    L = loop(d, A, FREQ, 1.0, cycles=4)
    half = 200
    s = L.force[:half] + L.force[half:2 * half] - 2 * PARAMS["modified-lugre-3"]["f0"]
    assert np.max(np.abs(s)) < 1e-5 * (L.force_max - L.force_min)


def test_mlgm3_static_offset_in_quarter_car():
    # At rest F = f0 + delta(u) x, so the body settles where k_b d + f0 + delta d = 0.
    car = ms.load_vehicle("thesis")
    d = make("modified-lugre-3")
    p = PARAMS["modified-lugre-3"]
    u = 1.0
    eq = ms.QuarterCarModel(car, d, ms.flat()).equilibrium(command=u)
    k_b = car.parameters["k_b"].value
    expected = -p["f0"] / (k_b + p["delta_a"] + p["delta_b"] * u)
    assert eq["signals"]["suspension_deflection"] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_quarter_car_over_bump(model):
    d = make(model)
    r = ms.simulate(ms.load_vehicle("thesis"), d, ms.bump(), duration=2.0, command=1.0)
    for name in ("z_b", "z_w", "z", "mr_force", "body_acceleration"):
        assert np.all(np.isfinite(r[name]))
    assert np.max(np.abs(r["mr_force"])) > 100.0          # the damper did work
    # the smooth |v| overshoot (module notes) is ~3e-4 of the bound over this bump
    assert np.max(np.abs(r["z"])) <= d.z_bound(1.0) * (1 + 1e-3)


def test_rest_state_and_metadata():
    x = ca.SX.sym("x")
    for model, cls in CLASSES.items():
        d = make(model)
        assert isinstance(d, cls) and d.model == model
        assert d.rest_state(x, 1.0) == {"z": 0.0}
        assert d.state_names == ["z"]
        assert not d.instantaneously_dissipative
    assert make("lugre").command.kind == "voltage"
    assert make("modified-lugre-3").command.kind == "current"
    units = {s.name: s.unit for s in make("modified-lugre-1").specs}
    assert units["a0"] == "V/N" and units["sigma0"] == "N/(m V)"
    units = {s.name: s.unit for s in make("modified-lugre-3").specs}
    assert units["beta_b"] == "N/(m A)"


@pytest.mark.parametrize("model", MODELS)
def test_missing_parameter_is_named(model):
    values = dict(PARAMS[model])
    required = [s.name for s in CLASSES[model].parameter_specs if s.default is None]
    name = required[-1]
    del values[name]
    with pytest.raises(ParameterError, match=f"missing parameter '{name}'"):
        ms.damper(model, values)


@pytest.mark.parametrize("model", MODELS)
def test_unknown_parameter_is_named(model):
    with pytest.raises(ParameterError, match="sigma3"):
        ms.damper(model, {**PARAMS[model], "sigma3": 1.0})


@pytest.mark.parametrize("model, name", [("lugre", "sigma1"), ("lugre", "g_c"), ("lugre", "v_s"),
                                         ("modified-lugre-1", "sigma_b"), ("modified-lugre-1", "a0"),
                                         ("modified-lugre-2", "sigma0b"), ("modified-lugre-2", "a0"),
                                         ("modified-lugre-3", "gamma_a"), ("modified-lugre-3", "alpha")])
def test_negative_parameter_is_named(model, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        ms.damper(model, {**PARAMS[model], name: -1.0})


@pytest.mark.parametrize("model, name", [("lugre", "g_s"), ("modified-lugre-1", "sigma0"),
                                         ("modified-lugre-2", "a0"), ("modified-lugre-2", "sigma0a"),
                                         ("modified-lugre-3", "alpha")])
def test_zero_deflection_scale_is_rejected(model, name):
    # these set 1/k: zero would leave z unbounded or divide by zero
    with pytest.raises(ParameterError, match=f"'{name}'"):
        ms.damper(model, {**PARAMS[model], name: 0.0})


def test_negative_offset_is_allowed():
    d = ms.damper("modified-lugre-3", {**PARAMS["modified-lugre-3"], "f0": -80.0})
    assert d.parameters["f0"].value == -80.0


# --- quarter car against scipy ---------------------------------------------------


@pytest.mark.parametrize("model", MODELS)
def test_quarter_car_over_bump_matches_scipy(model):
    # The whole composed model (car, road pieces, equilibrium, IDAS) against
    # reference_law of this file integrated by scipy, at a constant 1 V (1 A for
    # model III). The command range 0-2 is the one the PARAMS sets were chosen for.
    u = 1.0
    car = ms.load_vehicle("thesis")
    d = ms.damper(model, PARAMS[model], command=CommandSpec(CLASSES[model].default_command.kind, 0.0, 2.0))
    eps = d.smoothing
    k, law = reference_law(model, PARAMS[model], u)

    def rates(x, v, s):
        return [v - k(v) * v * np.tanh(v / eps) * s[0]]

    def force(x, v, s):
        return law(x, v, s[0], rates(x, v, s)[0])

    res, Y, F, rest, eq = library_and_scipy_over_bump(car, d, u, rates, force)
    assert np.max(np.abs(rest)) < 1e-9  # the library's equilibrium is one of the numpy model too
    # IDAS at rtol 1e-9 against LSODA at 1e-11: measured 4e-11 to 1.2e-10 m on a body
    # travel of 0.07 m, and 7e-9 to 1.2e-8 of the force range
    assert np.max(np.abs(res["z_b"] - Y[0])) < 1e-8
    assert np.max(np.abs(res["mr_force"] - F)) / (np.max(F) - np.min(F)) < 1e-6
    assert np.ptp(Y[0]) > 0.05 and np.ptp(F) > 1000.0  # the bump really drives the damper
