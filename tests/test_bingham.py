"""Tests of the Bingham family: simple (thesis eq. 3.7) and extended (Gamota
and Filisko, eq. 3.10-3.11).

References are written here from the equations with numpy and integrated
with scipy, independently of the CasADi expressions under test, with the
same smoothing and the same initial state.

The thesis gives numbers only for the simple Bingham model (Table 4-1, the
``thesis-bingham`` preset). For the extended model no published parameter
set was found, so the tests use the plausible set ``EXTENDED`` below:
``c0``, ``fc`` of the simple model, a series spring ``k2`` stiff enough that
the pre-yield stretch at the yield force is under a millimetre, and a
Kelvin-Voigt element whose relaxation time ``c1 / k1`` (10 s) is long
against a 2.5 Hz cycle.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import mrsuspension as ms
from mrsuspension.dampers import damper
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.dampers.bingham import Bingham, ExtendedBingham
from mrsuspension.simulation.hysteresis import loop
from mrsuspension.model.parameters import ParameterError
from mrsuspension.model.vehicle import QuarterCarModel
from reference import library_and_scipy_over_bump

VOLTAGE = CommandSpec("voltage", 0.0, 2.25)
AMPLITUDE, FREQUENCY = 0.015, 2.5  # m, Hz: the stroke of the loop tests
OMEGA = 2 * math.pi * FREQUENCY
#: A commandable simple Bingham damper: Table 4-1 values with a field slope and an offset.
SIMPLE = dict(c0=5000.0, fc=670.0, fc_b=300.0, f0=40.0)
#: Extended Bingham test set (not published; see module docstring).
EXTENDED = dict(c0=5000.0, c1=5.0e4, k1=5.0e3, k2=1.0e6, fc=670.0, fc_b=500.0, f0=40.0)


def force_range(f):
    return float(np.max(f) - np.min(f))


def force_function(dmp):
    """``F(x, v, u)`` of a damper without states, from its CasADi equations."""
    assert not dmp.states
    x, v, u = ca.SX.sym("x"), ca.SX.sym("v"), ca.SX.sym("u")
    P = {name: float(val) for name, val in dmp.parameters.valuesdict().items()}
    eq = dmp.equations(x, v, u, {}, {}, P)
    f = ca.Function("F", [x, v, u], [eq.force])
    return lambda xs, vs, us: np.asarray(f(np.atleast_1d(xs), np.atleast_1d(vs),
                                           np.broadcast_to(us, np.shape(np.atleast_1d(vs))))).ravel()


def loop_grid(cycles=3, points=400):
    return np.arange(1, cycles * points + 1) / (FREQUENCY * points)


# --- numpy references --------------------------------------------------------

def bingham_force_np(v, p, u, eps):
    return (p["fc"] + p.get("fc_b", 0.0) * u) * np.tanh(v / eps) + p["c0"] * v + p.get("f0", 0.0)


def dead_zone_velocity_np(F, c0, fc, eps_force):
    # Smooth inverse of F = c0 w + fc sign(w): rounded dead zone (same rounding as the model).
    ramp = lambda y: 0.5 * (y + np.sqrt(y * y + eps_force ** 2))  # noqa: E731
    return (ramp(F - fc) - ramp(-F - fc)) / c0


def extended_reference(p, u, eps, grid):
    """Force of the extended Bingham chain on ``grid``, integrated with scipy."""
    fc = p["fc"] + p["fc_b"] * u

    def rhs(t, y):
        s1, s2 = y
        v = AMPLITUDE * OMEGA * math.cos(OMEGA * t)
        spring = p["k2"] * s1
        w = dead_zone_velocity_np(spring, p["c0"], fc, p["c0"] * eps)
        kv = (spring - p["k1"] * s2) / p["c1"]
        return [v - w - kv, kv]

    sol = solve_ivp(rhs, (0.0, grid[-1]), [0.0, 0.0], method="Radau", t_eval=grid,
                    rtol=1e-10, atol=1e-14)
    assert sol.success, sol.message
    return p["k2"] * sol.y[0] + p["f0"]


# --- simple Bingham ------------------------------------------------------------

def test_thesis_preset_loads_in_si():
    d = ms.load_damper("thesis-bingham")
    assert isinstance(d, Bingham)
    vals = d.parameters.valuesdict()
    assert vals == {"c0": 5000.0, "fc": 670.0, "fc_b": 0.0, "f0": 0.0}  # 50 N s/cm = 5000 N s/m
    assert d.parameters["fc_b"].unit == "N/1" and d.command.kind == "none"
    assert d.instantaneously_dissipative  # f0 = 0


def test_bingham_force_is_the_numpy_law_at_two_commands():
    d = Bingham(SIMPLE, command=VOLTAGE)
    F = force_function(d)
    t = loop_grid(cycles=1)
    x, v = AMPLITUDE * np.sin(OMEGA * t), AMPLITUDE * OMEGA * np.cos(OMEGA * t)
    for u in (0.0, 2.0):
        got, ref = F(x, v, u), bingham_force_np(v, SIMPLE, u, d.smoothing)
        assert np.max(np.abs(got - ref)) / force_range(ref) < 1e-12


def _quarter_car_reference(car, p, u, eps, t_end, grid):
    """Quarter car (eq. 3.1-3.2, c_b in parallel) with a simple Bingham damper over
    the thesis bump (0.05 m half sine lasting 0.5 s), integrated with scipy."""
    mb, mw, kb, kw, cb, cw = (car.parameters[n].value for n in ("m_b", "m_w", "k_b", "k_w", "c_b", "c_w"))
    h, T = 0.05, 0.5

    def road(t):
        if 0.0 <= t <= T:
            return h * math.sin(math.pi * t / T), h * math.pi / T * math.cos(math.pi * t / T)
        return 0.0, 0.0

    def rhs(t, y):
        zb, vb, zw, vw = y
        zr, vr = road(t)
        d, dv = zb - zw, vb - vw
        f_mr = float(bingham_force_np(dv, p, u, eps)) + cb * dv
        return [vb, (-kb * d - f_mr) / mb, vw, (kb * d + f_mr + kw * (zr - zw) + cw * (vr - vw)) / mw]

    # Static equilibrium: the offset f0 compresses the suspension spring, the tyre carries nothing extra.
    y0 = [-p["f0"] / kb, 0.0, 0.0, 0.0]
    opts = dict(method="Radau", rtol=1e-10, atol=1e-13)
    # integrate each smooth piece of the road on its own: the bump, then flat road
    first = grid[grid < T]
    sol1 = solve_ivp(rhs, (0.0, T), y0, t_eval=np.r_[first, T], **opts)
    sol2 = solve_ivp(rhs, (T, t_end), sol1.y[:, -1], t_eval=grid[grid >= T], **opts)
    assert sol1.success and sol2.success
    Y = np.hstack([sol1.y[:, :-1], sol2.y])
    return Y, bingham_force_np(Y[1] - Y[3], p, u, eps)


@pytest.mark.parametrize("u", [0.0, 2.0])
def test_bingham_in_quarter_car_matches_scipy(u):
    # A stateless damper cannot be run on the loop rig (IDAS needs a state), so
    # the independent check of the integrated model is the quarter car itself.
    car = ms.quarter_car()
    d = Bingham(SIMPLE, command=VOLTAGE)
    t_end = 1.5
    res = ms.simulate(QuarterCarModel(car, d, ms.bump()), duration=t_end, dt=1e-3, command=u,
                      rtol=1e-9, atol=1e-12)
    Y, f_ref = _quarter_car_reference(car, SIMPLE, u, d.smoothing, t_end, res.t)
    assert Y.shape[1] == res.t.size
    f = res["mr_force"]
    assert np.max(np.abs(f - f_ref)) / force_range(f_ref) < 5e-3
    zb = res["z_b"]
    assert np.max(np.abs(zb - Y[0])) / np.ptp(Y[0]) < 5e-3


def test_bingham_dissipative_exactly_when_no_offset():
    # velocities across the stroke and, finely, through the smoothed region around v = 0
    v = np.unique(np.r_[np.linspace(-1.0, 1.0, 20001), np.linspace(-1e-4, 1e-4, 2001)])
    no_offset = Bingham({**SIMPLE, "f0": 0.0}, command=VOLTAGE)
    with_offset = Bingham(SIMPLE, command=VOLTAGE)
    assert no_offset.instantaneously_dissipative and not with_offset.instantaneously_dissipative
    assert not Bingham.instantaneously_dissipative  # no promise for every parameter set
    for u in (VOLTAGE.min, VOLTAGE.max):
        assert np.all(force_function(no_offset)(0 * v, v, u) * v >= 0)
        F = force_function(with_offset)(0 * v, v, u)
        assert np.all((F - SIMPLE["f0"]) * v >= 0)  # the part without the offset always opposes v
        assert np.any(F * v < 0)  # ... but at small negative velocities the offset aids the motion


def _cycle_energy(F, u):
    # integral of F v over one period, with the sharp tanh regions resolved by quad
    def integrand(t):
        v = AMPLITUDE * OMEGA * math.cos(OMEGA * t)
        return float(F(AMPLITUDE * math.sin(OMEGA * t), v, u)[0]) * v
    period = 1 / FREQUENCY
    breaks = [period / 4, 3 * period / 4]  # velocity reversals
    return quad(integrand, 0.0, period, points=breaks, limit=500, epsabs=1e-10, epsrel=1e-12)[0]


def test_bingham_energy_per_cycle_converges_as_smoothing_shrinks():
    # Exact Bingham: integral of (fc sign v + c0 v + f0) v dt = 4 a fc + pi c0 a^2 w (f0 does no net work).
    u = 1.0
    fc = SIMPLE["fc"] + SIMPLE["fc_b"] * u
    exact = 4 * AMPLITUDE * fc + math.pi * SIMPLE["c0"] * AMPLITUDE ** 2 * OMEGA
    errors = []
    for eps in (1e-2, 1e-3, 1e-4):
        d = Bingham(SIMPLE, command=VOLTAGE, smoothing=eps)
        errors.append(abs(_cycle_energy(force_function(d), u) - exact) / exact)
    # tanh loses fc |v| (1 - tanh|v|/eps) near reversals: an error of order eps^2
    assert errors[1] < errors[0] / 10 and errors[2] < errors[1] / 10
    assert errors[2] < 1e-6


def test_bingham_force_range_grows_with_command_and_preset_ignores_it():
    t = loop_grid(cycles=1)
    x, v = AMPLITUDE * np.sin(OMEGA * t), AMPLITUDE * OMEGA * np.cos(OMEGA * t)
    F = force_function(Bingham(SIMPLE, command=VOLTAGE))
    ranges = [force_range(F(x, v, u)) for u in (0.0, 1.0, 2.0)]
    # the peak grows by 2 fc_b per volt (tanh is saturated at the velocity peak)
    assert np.allclose(np.diff(ranges), 2 * SIMPLE["fc_b"], rtol=1e-6)
    preset = force_function(ms.load_damper("thesis-bingham"))
    assert np.array_equal(preset(x, v, 0.0), preset(x, v, 2.0))


@pytest.mark.parametrize("values, name", [
    ({"fc": 670.0}, "c0"),                                  # missing
    ({**SIMPLE, "fcb": 1.0}, "fcb"),                        # unknown
    ({**SIMPLE, "fc": -1.0}, "fc"),                         # negative
    ({**SIMPLE, "c0": -5.0}, "c0"),
    ({**SIMPLE, "fc_b": -1.0}, "fc_b"),
])
def test_bingham_bad_parameters_name_the_parameter(values, name):
    with pytest.raises(ParameterError, match=name):
        Bingham(values)


def test_bingham_negative_offset_is_allowed():
    d = Bingham({**SIMPLE, "f0": -95.0})
    assert d.parameters["f0"].value == -95.0 and not d.instantaneously_dissipative


# --- extended Bingham ---------------------------------------------------------

def test_catalogue_names():
    assert type(damper("bingham", SIMPLE)) is Bingham
    assert type(damper("bingham-extended", EXTENDED)) is ExtendedBingham


@pytest.mark.parametrize("u", [0.0, 1.5])
def test_extended_loop_matches_scipy(u):
    d = ExtendedBingham(EXTENDED, command=VOLTAGE)
    L = loop(d, AMPLITUDE, FREQUENCY, u)
    ref = extended_reference(EXTENDED, u, d.smoothing, loop_grid())[-401:]
    assert np.allclose(L.t, loop_grid()[-401:])
    assert np.max(np.abs(L.force - ref)) / force_range(ref) < 5e-3
    # hysteretic: the loop dissipates energy but the force is not memoryless
    assert L.energy() > 0


def test_extended_force_range_and_energy_grow_with_command():
    d = ExtendedBingham(EXTENDED, command=VOLTAGE)
    lo, hi = loop(d, AMPLITUDE, FREQUENCY, 0.0), loop(d, AMPLITUDE, FREQUENCY, 2.0)
    assert force_range(hi.force) > force_range(lo.force) + 2 * EXTENDED["fc_b"] * 2.0 * 0.5
    assert hi.energy() > lo.energy() > 0
    # springs in the chain return energy: instantaneous F v is negative somewhere
    assert np.any(lo.force * lo.v < 0) and not d.instantaneously_dissipative


def test_extended_converges_as_smoothing_shrinks():
    forces = [loop(ExtendedBingham(EXTENDED, command=VOLTAGE, smoothing=eps), AMPLITUDE, FREQUENCY, 1.0).force
              for eps in (1e-2, 1e-3, 1e-4)]
    d1 = np.max(np.abs(forces[0] - forces[1]))
    d2 = np.max(np.abs(forces[1] - forces[2]))
    assert d2 < d1 / 5
    assert d2 / force_range(forces[2]) < 1e-3


def test_extended_reduces_to_simple_bingham_when_series_elements_are_rigid():
    # k2 -> inf and c1 -> inf make the spring and the Kelvin-Voigt element rigid,
    # so x1' = v and F = c0 v + fc sign(v) + f0. (k1 -> 0 is not this limit: it
    # leaves the dashpot c1 in series, a Maxwell chain.)
    #
    # The limit is not uniform: after each reversal the force swings from +F to
    # -F through the spring, which takes a stroke 2 F / k2 and so lasts until
    # |v| ~ sqrt(4 a w^2 F / k2). Outside that shrinking layer the loops
    # converge pointwise; the energy per cycle and the mean error converge overall.
    u, eps = 1.0, 1e-4
    t = loop_grid()[-401:]
    v = AMPLITUDE * OMEGA * np.cos(OMEGA * t)
    simple = bingham_force_np(v, EXTENDED, u, eps)
    span = force_range(simple)
    energy_simple = np.trapezoid(simple * v, t)
    energy_err, mean_err, outside_err = [], [], []
    for scale in (10.0, 100.0, 1000.0):
        k2 = EXTENDED["k2"] * scale
        d = ExtendedBingham({**EXTENDED, "k2": k2, "c1": EXTENDED["c1"] * scale},
                            command=VOLTAGE, smoothing=eps)
        L = loop(d, AMPLITUDE, FREQUENCY, u)
        err = np.abs(L.force - simple)
        layer = 2 * math.sqrt(4 * AMPLITUDE * OMEGA ** 2 * np.max(np.abs(simple)) / k2)
        energy_err.append(abs(L.energy() - energy_simple) / energy_simple)
        mean_err.append(np.mean(err[:-1]) / span)  # the closed cycle repeats its first point
        outside_err.append(np.max(err[np.abs(v) > layer]) / span)
    for e in (energy_err, mean_err, outside_err):
        assert e[1] < e[0] / 2.5 and e[2] < e[1] / 2.5
    assert energy_err[-1] < 1e-3 and mean_err[-1] < 5e-3 and outside_err[-1] < 1e-3


def test_extended_below_yield_is_a_kelvin_voigt_solid():
    # A yield force no stroke reaches: the Bingham element sticks and, with a
    # stiff k2, the damper is the Kelvin-Voigt element: F = k1 x + c1 v + f0.
    p = {**EXTENDED, "fc": 1e7, "fc_b": 0.0, "k2": 1e9}
    L = loop(ExtendedBingham(p), AMPLITUDE, FREQUENCY, 0.0)
    kv = p["k1"] * L.x + p["c1"] * L.v + p["f0"]
    assert np.max(np.abs(L.force - kv)) / force_range(kv) < 5e-3


def test_extended_rest_state_carries_only_the_offset():
    d = ExtendedBingham(EXTENDED, command=VOLTAGE)
    rest = d.rest_state(ca.SX.sym("x"), 1.0)
    assert set(rest) == set(d.state_names) and rest == {"s1": 0.0, "s2": 0.0}
    eq = QuarterCarModel(ms.quarter_car(), d, ms.flat()).equilibrium(1.0)
    assert eq["signals"]["mr_force"] == pytest.approx(EXTENDED["f0"], abs=1e-9)


@pytest.mark.parametrize("over, name", [
    ({"c1": 0.0}, "c1"),
    ({"k2": 0.0}, "k2"),
    ({"c0": 0.0}, "c0"),
    ({"k1": -1.0}, "k1"),
    ({"fc": -1.0}, "fc"),
])
def test_extended_bad_parameters_name_the_parameter(over, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        ExtendedBingham({**EXTENDED, **over})


def test_extended_missing_parameter_is_named():
    values = dict(EXTENDED)
    del values["k1"]
    with pytest.raises(ParameterError, match="'k1'"):
        ExtendedBingham(values)


@pytest.mark.parametrize("model", ["bingham", "bingham-extended"])
def test_quarter_car_over_bump_runs(model):
    d = damper(model, SIMPLE if model == "bingham" else EXTENDED, command=VOLTAGE)
    res = ms.simulate(QuarterCarModel(ms.quarter_car(), d, ms.bump()), duration=2.0, command=1.0)
    assert np.all(np.isfinite(res["body_acceleration"]))
    # the car comes back near its static equilibrium after the bump
    # (within the band Coulomb friction can hold the body in: fc(u) / k_b)
    zb_static = res.equilibrium["states"]["z_b"]
    assert abs(res["z_b"][-1] - zb_static) < d.coulomb_force(1.0) / ms.quarter_car().k_b


# --- quarter car against scipy ---------------------------------------------------


def test_extended_in_quarter_car_matches_scipy():
    # The whole composed model (car, road pieces, equilibrium, IDAS) against the
    # numpy chain of extended_reference integrated by scipy, at a constant 1 V.
    u = 1.0
    p = EXTENDED
    car = ms.load_vehicle("thesis")
    d = ExtendedBingham(p, command=VOLTAGE)
    eps, fc = d.smoothing, p["fc"] + p["fc_b"] * u

    def rates(x, v, s):  # s1, s2: as in extended_reference, driven by the suspension velocity
        spring = p["k2"] * s[0]
        w = dead_zone_velocity_np(spring, p["c0"], fc, p["c0"] * eps)
        kv = (spring - p["k1"] * s[1]) / p["c1"]
        return [v - w - kv, kv]

    def force(x, v, s):
        return p["k2"] * s[0] + p["f0"]

    res, Y, F, rest, eq = library_and_scipy_over_bump(car, d, u, rates, force)
    assert np.max(np.abs(rest)) < 1e-9  # the library's equilibrium is one of the numpy model too
    # IDAS at rtol 1e-9 against LSODA at 1e-11: measured 1.1e-10 m on a body travel
    # of 0.07 m, and 1.7e-8 of the force range
    assert np.max(np.abs(res["z_b"] - Y[0])) < 1e-8
    assert np.max(np.abs(res["mr_force"] - F)) / force_range(F) < 1e-6
    assert np.ptp(Y[0]) > 0.05 and force_range(F) > 1000.0  # the bump really drives the damper
