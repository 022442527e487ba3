"""Tests of mrsuspension.dampers.boucwen: simple and modified (Spencer 1997) Bouc-Wen.

The reference integrations below are written independently of the library,
in plain numpy, from the equations in the module docstring (Spencer et al.
1997 with the thesis's sign error in eq. 3.15 corrected), using the same
smooth forms the library documents (``|q| -> q tanh(q / eps)``,
``|z| -> sqrt(z**2 + eps_z**2)`` with ``eps_z = 1e-6 * z_bound``) and the
same smoothing, initial state (virgin ``z = 0``, relaxed ``y = x(0) = 0``,
filter at the command) and sample times as :func:`mrsuspension.simulation.hysteresis.loop`.
They are integrated with scipy's LSODA at tolerances two orders tighter
than the library's IDAS run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.dampers.boucwen import BoucWen, ModifiedBoucWen
from mrsuspension.simulation.hysteresis import loop
from mrsuspension.model.parameters import ParameterError
from reference import library_and_scipy_over_bump

AMPLITUDE = 0.015  # m, Spencer's 1.5 cm test stroke
FREQUENCY = 2.5    # Hz
CYCLES = 3
PPC = 400          # points per cycle, as loop() defaults

#: A simple Bouc-Wen parameter set of the same order as Spencer's (SI).
SIMPLE = dict(c0a=2100.0, k0=4690.0, x0=0.143, alpha_a=14000.0, gamma=3.63e6, beta=3.63e6,
              A=301.0, n=2.0)


def _grid(cycles=CYCLES, ppc=PPC, frequency=FREQUENCY):
    # loop() samples at k / (f * ppc), k = 1..cycles*ppc, and returns the
    # last cycle closed: indices n - ppc - 1 .. n - 1.
    n = cycles * ppc
    return np.arange(1, n + 1) / (frequency * ppc), slice(n - ppc - 1, n)


def _stroke(t, amplitude, frequency):
    w = 2 * math.pi * frequency
    return amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)


def _z_eps(p):
    return 1e-6 * (p["A"] / (p["beta"] + p["gamma"])) ** (1.0 / p["n"])


def _zdot(z, q, p, eps):
    az = math.sqrt(z * z + _z_eps(p) ** 2)
    return (-p["gamma"] * q * math.tanh(q / eps) * az ** (p["n"] - 1) * z
            - p["beta"] * q * az ** p["n"] + p["A"] * q)


def _spencer_laws(p, uf, v):
    return (p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf)


def spencer_reference(p, command, amplitude=AMPLITUDE, frequency=FREQUENCY, cycles=CYCLES,
                      ppc=PPC, eps=1e-3, laws=_spencer_laws):
    """Spencer's model integrated with scipy; returns (t, F, z, y, u) of the last cycle.
    ``laws(p, u_filtered, v) -> (alpha, c0, c1)``: Spencer's linear ones by default."""
    w = 2 * math.pi * frequency

    def rhs(t, s):
        z, y, uf = s
        x, v = amplitude * math.sin(w * t), amplitude * w * math.cos(w * t)
        alpha, c0, c1 = laws(p, uf, v)
        ydot = (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)
        return [_zdot(z, v - ydot, p, eps), ydot, -p["eta"] * (uf - command)]

    t, last = _grid(cycles, ppc, frequency)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0, float(command)], method="LSODA", t_eval=t,
                    rtol=1e-11, atol=1e-14)
    assert sol.success, sol.message
    z, y, uf = sol.y
    x, v = _stroke(t, amplitude, frequency)
    alpha, c0, c1 = laws(p, uf, v)
    ydot = (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)
    force = c1 * ydot + p["k1"] * (x - p["x0"]) + p.get("f0", 0.0)
    return t[last], force[last], z, y[last], uf[last]


def bouc_wen_reference(p, command=0.0, amplitude=AMPLITUDE, frequency=FREQUENCY, cycles=CYCLES,
                       ppc=PPC, eps=1e-3):
    """Simple Bouc-Wen (eq. 3.13-3.14) with scipy; returns (t, F, z) of the last cycle."""
    w = 2 * math.pi * frequency
    alpha = p["alpha_a"] + p.get("alpha_b", 0.0) * command
    c0 = p["c0a"] + p.get("c0b", 0.0) * command

    def rhs(t, s):
        return [_zdot(s[0], amplitude * w * math.cos(w * t), p, eps)]

    t, last = _grid(cycles, ppc, frequency)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0], method="LSODA", t_eval=t, rtol=1e-11, atol=1e-14)
    assert sol.success, sol.message
    x, v = _stroke(t, amplitude, frequency)
    force = c0 * v + p["k0"] * (x - p["x0"]) + alpha * sol.y[0] + p.get("f0", 0.0)
    return t[last], force[last], sol.y[0][last]


def _relative_error(a, ref):
    return float(np.max(np.abs(a - ref)) / (np.max(ref) - np.min(ref)))


# -- Spencer's modified Bouc-Wen ------------------------------------------------

@pytest.mark.parametrize("command", [0.0, 1.0, 2.25])
def test_spencer_loop_matches_independent_integration(spencer, command):
    lp = loop(spencer, AMPLITUDE, FREQUENCY, command, cycles=CYCLES, points_per_cycle=PPC)
    t, force, z, y, uf = spencer_reference(spencer.parameters.valuesdict(), command)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    # x, v and F come back as IDAS algebraic variables, solved to its Newton
    # tolerance (~1e-10 m), not to round-off.
    x, v = _stroke(t, AMPLITUDE, FREQUENCY)
    np.testing.assert_allclose(lp.x, x, rtol=0, atol=1e-7 * AMPLITUDE)
    np.testing.assert_allclose(lp.v, v, rtol=0, atol=1e-7 * np.max(v))
    assert _relative_error(lp.force, force) < 5e-3  # measured ~3e-8
    assert _relative_error(lp.states["y"], y) < 5e-3
    # The filter starts at the command, so it stays there.
    np.testing.assert_allclose(lp.states["u_filtered"], uf, rtol=0, atol=1e-9)
    np.testing.assert_allclose(uf, command, rtol=0, atol=1e-9)
    assert np.max(np.abs(lp.states["z"] - z[-PPC - 1:])) < 5e-3 * spencer.z_bound()


def test_the_offset_f0_adds_to_spencers_force_and_x0_is_the_same_offset(spencer):
    """``f0`` (what a fit frees in place of ``x0``) shifts the force by
    exactly itself, against the scipy reference; and ``x0`` moved by ``dx``
    is the same model as ``f0 = -k1 dx``: the pair is one offset, which is
    why a default fit holds ``x0``."""
    p = spencer.parameters.valuesdict()
    shifted = spencer.with_values(f0=123.0)
    lp = loop(shifted, AMPLITUDE, FREQUENCY, 1.0, cycles=CYCLES, points_per_cycle=PPC)
    _, force, *_ = spencer_reference({**p, "f0": 123.0}, 1.0)
    assert _relative_error(lp.force, force) < 5e-3
    base = loop(spencer, AMPLITUDE, FREQUENCY, 1.0, cycles=CYCLES, points_per_cycle=PPC)
    np.testing.assert_allclose(lp.force - base.force, 123.0, rtol=0, atol=1e-6 * np.ptp(base.force))
    moved = loop(spencer.with_values(x0=p["x0"] + 0.01, f0=p["k1"] * 0.01), AMPLITUDE, FREQUENCY, 1.0,
                 cycles=CYCLES, points_per_cycle=PPC)
    np.testing.assert_allclose(moved.force, base.force, rtol=0, atol=1e-6 * np.ptp(base.force))
    # the form a fit starts from: x0 = 0, the preload in f0, the same force
    form = spencer.offset_form()
    assert form.parameters["x0"].value == 0.0 and form.parameters["f0"].value == -p["k1"] * p["x0"]
    np.testing.assert_allclose(loop(form, AMPLITUDE, FREQUENCY, 1.0, cycles=CYCLES, points_per_cycle=PPC).force,
                               base.force, rtol=0, atol=1e-6 * np.ptp(base.force))
    assert dict(type(spencer).fit_holds).keys() == {"A", "x0"} and type(spencer).command_dynamics == ("eta",)


def test_spencer_force_range_grows_with_command(spencer):
    commands = [0.0, 0.5, 1.0, 1.5, 2.25]
    lps = [loop(spencer, AMPLITUDE, FREQUENCY, c) for c in commands]
    ranges = np.array([lp.force_max - lp.force_min for lp in lps])
    assert np.all(np.diff(ranges) > 0), ranges
    # Not only the range: the peak force in each direction grows.
    assert np.all(np.diff([lp.force_max for lp in lps]) > 0)
    assert np.all(np.diff([lp.force_min for lp in lps]) < 0)
    # The field makes a real difference (Spencer's Fig. 4: ~3x from 0 to 2.25 V).
    assert ranges[-1] > 2 * ranges[0]


@pytest.mark.parametrize("command", [0.0, 2.25])
def test_spencer_fv_loop_is_hysteretic_and_counter_clockwise(spencer, command):
    """The thesis (sect. 5.2, Fig. 5-4): hysteresis runs counter-clockwise in the F-v plane.

    Sign convention: with v on the horizontal axis and F on the vertical
    one (right-handed), the shoelace sum ``1/2 sum (v_k F_k+1 - v_k+1 F_k)``
    over the closed loop is positive for a counter-clockwise traversal. That
    is what a force lagging the velocity gives: while v increases (x < 0)
    the force is still on the lower branch, while v decreases (x > 0) it is
    on the upper one. (In Spencer's model much of the F-v opening comes from
    the stiffnesses k0, k1 acting on x, which lags v by a quarter period;
    the alpha = 0 loop has a similar area. The direction is the point here.)
    """
    lp = loop(spencer, AMPLITUDE, FREQUENCY, command)
    v, f = lp.v, lp.force
    assert v[0] == pytest.approx(v[-1], rel=1e-7)  # closed cycle
    area = 0.5 * np.sum(v[:-1] * f[1:] - v[1:] * f[:-1])
    box = (v.max() - v.min()) * (f.max() - f.min())
    assert area > 0.01 * box, (area, box)  # counter-clockwise and clearly open
    # At v = 0 the force depends on where it came from: lower when
    # accelerating (x = -a), higher when decelerating (x = +a).
    up = np.argmin(lp.x)    # v = 0, v increasing
    down = np.argmax(lp.x)  # v = 0, v decreasing
    assert abs(lp.v[up]) < 1e-2 * np.max(v) and abs(lp.v[down]) < 1e-2 * np.max(v)
    assert f[down] - f[up] > 0.02 * np.ptp(f)


def test_spencer_dissipates_energy_every_cycle(spencer):
    energies = []
    for c in (0.0, 1.0, 2.25):
        lp = loop(spencer, AMPLITUDE, FREQUENCY, c)
        e = lp.energy()
        # Loop.energy is the trapezoid of F v; check it against integral F dx
        # computed from the loop independently (periodic, so the rule is exact to
        # spectral accuracy).
        e_fx = float(np.sum(0.5 * (lp.force[1:] + lp.force[:-1]) * np.diff(lp.x)))
        assert e == pytest.approx(e_fx, rel=1e-3)
        assert e > 0
        energies.append(e)
    assert energies[0] < energies[1] < energies[2]


def test_spencer_z_stays_within_bound_near_non_smooth_limit(spencer):
    """``|z| <= (A / (beta + gamma))**(1/n)`` over a long run.

    The bound is a property of the exact operator. The smooth ``|q|`` used by
    the library (``q tanh(q / eps)``, smaller than ``|q|``) weakens the
    saturating term when ``|q|`` is of order ``eps``, so the smoothed z can
    slightly exceed it: tested separately below. Here smoothing is 1e-4 m/s,
    where the excess is below the integration tolerance.
    """
    d = spencer.with_smoothing(1e-4)
    bound = d.z_bound()
    assert bound == pytest.approx((301.0 / 7.26e6) ** 0.5, rel=1e-12)
    for amplitude, frequency, command in ((0.015, 2.5, 0.0), (0.015, 2.5, 2.25), (0.03, 4.0, 1.0)):
        lp = loop(d, amplitude, frequency, command, cycles=20, points_per_cycle=400)
        zmax = np.max(np.abs(lp.states["z"]))
        assert zmax > 0.99 * bound  # it saturates: the check is not vacuous
        assert zmax <= bound * (1 + 1e-5), (zmax / bound - 1, amplitude, frequency, command)


def test_spencer_z_bound_excess_is_a_smoothing_effect(spencer):
    excess = []
    for eps in (1e-2, 1e-3, 1e-4):
        lp = loop(spencer.with_smoothing(eps), AMPLITUDE, FREQUENCY, 2.25, cycles=10)
        excess.append(np.max(np.abs(lp.states["z"])) / spencer.z_bound() - 1)
    assert excess[0] > excess[1] > excess[2], excess
    assert excess[1] < 5e-3  # at the default smoothing: measured 1.6e-3


def test_spencer_converges_as_smoothing_shrinks(spencer):
    forces = [loop(spencer.with_smoothing(eps), AMPLITUDE, FREQUENCY, 1.0).force
              for eps in (1e-2, 1e-3, 1e-4, 1e-5)]
    span = np.ptp(forces[-1])
    diffs = [np.max(np.abs(a - b)) / span for a, b in zip(forces[:-1], forces[1:])]
    assert diffs[0] > diffs[1] > diffs[2], diffs
    assert diffs[2] < 1e-3


def test_spencer_reference_at_other_smoothing(spencer):
    # The reference must also follow the library when the smoothing is not the default.
    d = spencer.with_smoothing(1e-2)
    lp = loop(d, AMPLITUDE, FREQUENCY, 1.0)
    _, force, _, _, _ = spencer_reference(d.parameters.valuesdict(), 1.0, eps=1e-2)
    assert _relative_error(lp.force, force) < 5e-3


def test_spencer_series_dashpot_limit(spencer):
    """alpha = 0 and k0 = 0: two dashpots c0, c1 in series plus the accumulator.

    Then y' = c0 x' / (c0 + c1) and F = c0 c1 / (c0 + c1) x' + k1 (x - x0).
    """
    d = spencer.with_values(alpha_a=0.0, alpha_b=0.0, k0=0.0)
    p = d.parameters.valuesdict()
    for c in (0.0, 2.0):
        lp = loop(d, AMPLITUDE, FREQUENCY, c)
        c0, c1 = p["c0a"] + p["c0b"] * c, p["c1a"] + p["c1b"] * c
        expected = c0 * c1 / (c0 + c1) * lp.v + p["k1"] * (lp.x - p["x0"])
        np.testing.assert_allclose(lp.force, expected, rtol=0, atol=1e-6 * np.ptp(expected))


def test_spencer_rest_state():
    d = ms.load_damper("spencer1997")
    assert d.rest_state(0.01, 1.5) == {"z": 0.0, "y": 0.01, "u_filtered": 1.5}
    assert d.command.kind == "voltage" and (d.command.min, d.command.max) == (0.0, 2.25)


# -- simple Bouc-Wen --------------------------------------------------------------

@pytest.mark.parametrize("n", [2.0, 1.5])
def test_simple_bouc_wen_matches_independent_integration(n):
    p = {**SIMPLE, "n": n}
    # keep the z bound of the n = 2 set: A = (beta + gamma) * bound**n
    p["A"] = (p["beta"] + p["gamma"]) * (301.0 / 7.26e6) ** (n / 2)
    d = BoucWen(p)
    lp = loop(d, AMPLITUDE, FREQUENCY, 0.0)
    t, force, z = bouc_wen_reference(p)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    assert _relative_error(lp.force, force) < 5e-3
    assert np.max(np.abs(lp.states["z"] - z)) < 5e-3 * np.ptp(z)
    assert lp.energy() > 0


@pytest.mark.parametrize("command", [0.0, 1.5])
def test_simple_bouc_wen_command_dependence(command):
    # eq. 3.18: alpha and c0 linear in the command (here a voltage-driven variant)
    p = {**SIMPLE, "alpha_b": 50000.0, "c0b": 300.0}
    d = BoucWen(p, command=CommandSpec("voltage", 0.0, 2.0))
    assert d.parameters["alpha_b"].unit == "N/(m V)"
    lp = loop(d, AMPLITUDE, FREQUENCY, command)
    _, force, _ = bouc_wen_reference(p, command)
    assert _relative_error(lp.force, force) < 5e-3


def _linear(p, lp):
    return p["c0a"] * lp.v + p["k0"] * (lp.x - p["x0"])


def test_simple_bouc_wen_alpha_zero_is_spring_dashpot():
    p = {**SIMPLE, "alpha_a": 0.0}
    lp = loop(BoucWen(p), AMPLITUDE, FREQUENCY, 0.0)
    expected = _linear(p, lp)
    np.testing.assert_allclose(lp.force, expected, rtol=0, atol=1e-9 * np.ptp(expected))
    # energy per cycle of a dashpot: pi c0 omega a^2
    w = 2 * math.pi * FREQUENCY
    assert lp.energy() == pytest.approx(math.pi * p["c0a"] * w * AMPLITUDE ** 2, rel=1e-6)


def test_simple_bouc_wen_A_zero_is_spring_dashpot():
    # With A = 0 and z(0) = 0 the exact z' is 0 for ever: z stays virgin. The
    # smooth |z| = sqrt(z^2 + eps_z^2) leaves a spurious -beta q eps_z^n; with
    # A = 0 the library falls back to eps_z = 1e-6 m, so z drifts by about
    # beta eps_z^2 a = 5e-8 m (a force of ~1e-3 N): negligible, and bounded here.
    p = {**SIMPLE, "A": 0.0}
    lp = loop(BoucWen(p), AMPLITUDE, FREQUENCY, 0.0)
    assert np.max(np.abs(lp.states["z"])) < 2 * p["beta"] * 1e-12 * AMPLITUDE
    expected = _linear(p, lp)
    np.testing.assert_allclose(lp.force, expected, rtol=0, atol=1e-5 * np.ptp(expected))


# -- bad input ------------------------------------------------------------------------

def _spencer_values():
    return ms.load_damper("spencer1997").parameters.valuesdict()


@pytest.mark.parametrize("cls, values", [(ModifiedBoucWen, "spencer"), (BoucWen, "simple")])
def test_missing_parameter(cls, values):
    p = _spencer_values() if values == "spencer" else dict(SIMPLE)
    del p["k0"]
    with pytest.raises(ParameterError, match="k0"):
        cls(p)


@pytest.mark.parametrize("cls, values", [(ModifiedBoucWen, "spencer"), (BoucWen, "simple")])
def test_unknown_parameter(cls, values):
    p = _spencer_values() if values == "spencer" else dict(SIMPLE)
    p["k2"] = 1.0
    with pytest.raises(ParameterError, match="k2"):
        cls(p)


@pytest.mark.parametrize("cls, values", [(ModifiedBoucWen, "spencer"), (BoucWen, "simple")])
def test_negative_c0a(cls, values):
    p = _spencer_values() if values == "spencer" else dict(SIMPLE)
    p["c0a"] = -1.0
    with pytest.raises(ParameterError, match="c0a"):
        cls(p)


@pytest.mark.parametrize("cls, values", [(ModifiedBoucWen, "spencer"), (BoucWen, "simple")])
@pytest.mark.parametrize("beta, gamma", [(-3.63e6, 3.63e6), (-4e6, 1e6)])
def test_beta_plus_gamma_not_positive(cls, values, beta, gamma):
    p = _spencer_values() if values == "spencer" else dict(SIMPLE)
    p.update(beta=beta, gamma=gamma)
    with pytest.raises(ParameterError, match=r"beta \+ gamma"):
        cls(p)


def test_spencer_zero_total_damping():
    p = _spencer_values()
    p.update(c0a=0.0, c1a=0.0)
    with pytest.raises(ParameterError, match=r"c0a \+ c1a"):
        ModifiedBoucWen(p)


def test_n_below_one_rejected():
    with pytest.raises(ParameterError, match="'n'"):
        BoucWen({**SIMPLE, "n": 0.5})


def test_bad_preset_names_file_and_key(tmp_path):
    src = (ms.model.presets.models_dir() / "dampers" / "spencer1997.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace('c0a = { value = 2100.0', 'c0a = { value = -2100.0'))
    with pytest.raises(ms.PresetError, match="c0a") as info:
        ms.load_damper(str(bad))
    assert "bad.toml" in str(info.value)


# --- quarter car against scipy ---------------------------------------------------


def test_simple_bouc_wen_in_quarter_car_matches_scipy():
    # The whole composed model (car, road pieces, equilibrium, IDAS) against the
    # numpy law of bouc_wen_reference integrated by scipy, at a constant 1 V, with
    # the voltage-driven set of test_simple_bouc_wen_command_dependence.
    u = 1.0
    p = {**SIMPLE, "alpha_b": 50000.0, "c0b": 300.0}
    car = ms.load_vehicle("thesis")
    d = BoucWen(p, command=CommandSpec("voltage", 0.0, 2.0))
    eps = d.smoothing
    alpha, c0 = p["alpha_a"] + p["alpha_b"] * u, p["c0a"] + p["c0b"] * u

    def rates(x, v, s):
        return [_zdot(s[0], v, p, eps)]

    def force(x, v, s):
        return c0 * v + p["k0"] * (x - p["x0"]) + alpha * s[0]

    res, Y, F, rest, eq = library_and_scipy_over_bump(car, d, u, rates, force)
    # the accumulator term -k0 x0 (670 N) compresses the suspension: a real check
    assert np.max(np.abs(rest)) < 1e-9 and eq["z_b"] - eq["z_w"] > 0.01
    # IDAS at rtol 1e-9 against LSODA at 1e-11: measured 2e-10 m on a body travel
    # of 0.07 m, and 2.4e-8 of the force range
    assert np.max(np.abs(res["z_b"] - Y[0])) < 1e-8
    assert _relative_error(res["mr_force"], F) < 1e-6
    assert np.ptp(Y[0]) > 0.05 and np.ptp(F) > 1000.0  # the bump really drives the damper


def test_spencer_in_quarter_car_matches_scipy(spencer):
    # Spencer's model in the car at 1.5 V (the thesis's constant command),
    # against the numpy law of spencer_reference integrated by scipy.
    u = 1.5
    p = spencer.parameters.valuesdict()
    eps = spencer.smoothing

    def coeffs(uf):
        return (p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf)

    def ydot(x, v, s):
        z, y, uf = s
        alpha, c0, c1 = coeffs(uf)
        return (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)

    def rates(x, v, s):
        yd = ydot(x, v, s)
        return [_zdot(s[0], v - yd, p, eps), yd, -p["eta"] * (s[2] - u)]

    def force(x, v, s):
        return coeffs(s[2])[2] * ydot(x, v, s) + p["k1"] * (x - p["x0"])

    car = ms.load_vehicle("thesis")
    res, Y, F, rest, eq = library_and_scipy_over_bump(car, spencer, u, rates, force)
    # the accumulator shifts the equilibrium by k1 x0 / (k_b + k1) = 2.4 mm: a real check.
    # Measured: 1.2e-10 m on z_b and 1.6e-8 of the force range.
    assert np.max(np.abs(rest)) < 1e-9 and eq["z_b"] - eq["z_w"] > 2e-3
    err_z = np.max(np.abs(res["z_b"] - Y[0]))
    err_f = _relative_error(res["mr_force"], F)
    assert err_z < 1e-8, err_z
    assert err_f < 1e-6, err_f
    assert np.ptp(F) > 2000.0  # the bump drives the damper hard


# -- the shear-thinning variant ---------------------------------------------------

#: Values of the order fitted to the measured sine tests (amperes).
THINNING = dict(c0a=9384.0, c0b=103000.0, c0c=-15230.0, c1a=7409.0, c1b=0.0, c1c=258100.0, k0=1665.0, k1=0.0,
                x0=0.0, alpha_a=1796.0, alpha_b=11280.0, alpha_c=-4420.0, v_c=0.00433, m=0.304,
                gamma=35480.0, beta=30900.0, A=301.0, n=2.0, eta=190.0)


def _thinning(values=None):
    from mrsuspension.dampers.boucwen import ShearThinningBoucWen
    return ShearThinningBoucWen(values or THINNING, command=CommandSpec("current", 0.0, 1.0))


def _thinning_laws(p, uf, v):
    """The variant's quadratic laws, c0 thinning with the velocity."""
    alpha, c0, c1 = (p[f"{k}a"] + p[f"{k}b"] * uf + p[f"{k}c"] * uf ** 2 for k in ("alpha_", "c0", "c1"))
    return alpha, c0 * (1 + (v / p["v_c"]) ** 2) ** ((p["m"] - 1) / 2), c1


@pytest.mark.parametrize("command", [0.0, 0.5, 1.0])
def test_shear_thinning_loop_matches_independent_integration(command):
    d = _thinning({**THINNING, "k1": 800.0, "x0": 0.01})
    lp = loop(d, AMPLITUDE, FREQUENCY, command, cycles=CYCLES, points_per_cycle=PPC)
    t, force, *_ = spencer_reference(d.parameters.valuesdict(), command, laws=_thinning_laws)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    assert _relative_error(lp.force, force) < 1e-5  # measured 1.5e-7 to 5.3e-7
    assert lp.energy() > 0  # dissipative


def test_shear_thinning_reduces_to_spencers_model():
    """m = 1 (a Newtonian dashpot) and no quadratic terms: Spencer's modified
    Bouc-Wen model with the same linear laws, loop for loop."""
    from mrsuspension.dampers.boucwen import ModifiedBoucWen
    linear = {**THINNING, "m": 1.0, "c0c": 0.0, "c1c": 0.0, "alpha_c": 0.0, "k1": 500.0, "x0": 0.02}
    spencer_like = {k: v for k, v in linear.items() if k not in ("c0c", "c1c", "alpha_c", "v_c", "m")}
    a = loop(_thinning(linear), AMPLITUDE, FREQUENCY, 0.7)
    b = loop(ModifiedBoucWen(spencer_like, command=CommandSpec("current", 0.0, 1.0)), AMPLITUDE, FREQUENCY, 0.7)
    assert _relative_error(a.force, b.force) < 1e-6


def test_shear_thinning_dashpot_gives_less_force_at_high_velocity():
    thin, newton = _thinning(), _thinning({**THINNING, "m": 1.0})
    fast_thin = loop(thin, AMPLITUDE, FREQUENCY, 0.5)
    fast_newton = loop(newton, AMPLITUDE, FREQUENCY, 0.5)
    assert np.ptp(fast_thin.force) < 0.5 * np.ptp(fast_newton.force)


def test_shear_thinning_refuses_damping_that_vanishes_in_the_command_range():
    with pytest.raises(ParameterError, match="c0 \\+ c1"):
        _thinning({**THINNING, "c0c": -120000.0, "c1c": -270000.0})


# -- the variant with Dahl friction -----------------------------------------------

#: The shear-thinning values above plus a friction element of the order the
#: measured sine tests need at low current (amperes).
FRICTION = dict(THINNING, fd_a=90.0, fd_b=150.0, rho_d=3000.0)


def _with_friction(values=None, smoothing=1e-3):
    from mrsuspension.dampers.boucwen import DahlBoucWen
    return DahlBoucWen(values or FRICTION, command=CommandSpec("current", 0.0, 1.0), smoothing=smoothing)


def friction_reference(p, command, amplitude=AMPLITUDE, frequency=FREQUENCY, cycles=CYCLES, ppc=PPC, eps=1e-3):
    """The variant with friction integrated with scipy from its equations:
    the shear-thinning model's three states and the Dahl ``zd``; returns
    (t, F, zd) of the last cycle."""
    w = 2 * math.pi * frequency

    def ydot_of(x, v, z, y, uf):
        alpha, c0, c1 = _thinning_laws(p, uf, v)
        return (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1), c1

    def rhs(t, s):
        z, y, uf, zd = s
        x, v = amplitude * math.sin(w * t), amplitude * w * math.cos(w * t)
        ydot, _ = ydot_of(x, v, z, y, uf)
        return [_zdot(z, v - ydot, p, eps), ydot, -p["eta"] * (uf - command),
                p["rho_d"] * (v - v * math.tanh(v / eps) * zd)]

    t, last = _grid(cycles, ppc, frequency)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0, float(command), 0.0], method="LSODA", t_eval=t,
                    rtol=1e-11, atol=1e-14)
    assert sol.success, sol.message
    z, y, uf, zd = sol.y
    x, v = _stroke(t, amplitude, frequency)
    ydot, c1 = ydot_of(x, v, z, y, uf)
    force = c1 * ydot + p["k1"] * (x - p["x0"]) + p.get("f0", 0.0) + (p["fd_a"] + p["fd_b"] * uf) * zd
    return t[last], force[last], zd[last]


@pytest.mark.parametrize("command", [0.0, 0.25, 1.0])
def test_friction_variant_loop_matches_independent_integration(command):
    d = _with_friction({**FRICTION, "k1": 800.0, "x0": 0.01, "f0": 5.0})
    lp = loop(d, AMPLITUDE, FREQUENCY, command, cycles=CYCLES, points_per_cycle=PPC)
    t, force, zd = friction_reference(d.parameters.valuesdict(), command)
    np.testing.assert_allclose(lp.t, t, rtol=0, atol=1e-12)
    assert _relative_error(lp.force, force) < 1e-5
    assert np.max(np.abs(lp.states["zd"] - zd)) < 1e-5


def test_friction_variant_without_friction_is_the_shear_thinning_model():
    """fd_a = fd_b = 0: the parent model loop for loop, whatever rho_d."""
    a = loop(_with_friction({**FRICTION, "fd_a": 0.0, "fd_b": 0.0, "rho_d": 50.0}), AMPLITUDE, FREQUENCY, 0.6)
    b = loop(_thinning(), AMPLITUDE, FREQUENCY, 0.6)
    # IDAS at its default tolerances, the extra state changing its steps: measured 2e-7
    assert _relative_error(a.force, b.force) < 1e-6


@pytest.mark.parametrize("command", [0.0, 0.5, 1.0])
def test_friction_variant_dissipates_the_parents_energy_plus_the_dahl_loop(command):
    """Energy per cycle is positive and is the shear-thinning model's plus
    the Dahl element's exact loop, ``4 fd (a - tanh(rho_d a) / rho_d)``
    (the elements act in parallel on the same stroke, so the loop energies
    add); at smoothing 1e-5 m/s the smoothed loop is within 1e-4 of it."""
    p = FRICTION
    with_f = loop(_with_friction(smoothing=1e-5), AMPLITUDE, FREQUENCY, command, points_per_cycle=2000)
    parent = loop(_thinning().with_smoothing(1e-5), AMPLITUDE, FREQUENCY, command, points_per_cycle=2000)
    fd = p["fd_a"] + p["fd_b"] * command
    dahl = 4 * fd * (AMPLITUDE - math.tanh(p["rho_d"] * AMPLITUDE) / p["rho_d"])
    assert with_f.energy() > 0 and parent.energy() > 0
    assert with_f.energy() - parent.energy() == pytest.approx(dahl, rel=1e-4)


@pytest.mark.parametrize("eps", [1e-2, 1e-3])
def test_friction_state_stays_within_its_bound(eps):
    """|zd| <= 1 for the exact Dahl law; the smooth |v| lets it pass 1 by at
    most rho_d eps**2 pi**2 / (24 a w**2) at a reversal (module notes of
    :mod:`mrsuspension.dampers.dahl`), and it does saturate."""
    d = _with_friction(smoothing=eps)
    w = 2 * math.pi * FREQUENCY
    over = FRICTION["rho_d"] * eps ** 2 * math.pi ** 2 / (24 * AMPLITUDE * w ** 2)
    for command in (0.0, 1.0):
        zd = loop(d, AMPLITUDE, FREQUENCY, command, cycles=5).states["zd"]
        assert np.max(np.abs(zd)) > 0.99
        assert np.max(np.abs(zd)) <= 1 + 1.01 * over + 1e-7


def test_friction_force_does_not_scale_with_speed():
    """The point of the element: at 0 A and a stroke 25 times slower, the
    parent model's force shrinks with the speed while the friction share
    (the difference between the two models) keeps its level fd_a tanh(rho_d a)."""
    p = FRICTION
    share = []
    for f in (0.1, 2.5):
        # smoothing 1e-5 m/s: at 0.1 Hz the stroke's speed peaks at 9 mm/s
        a = loop(_with_friction(smoothing=1e-5), AMPLITUDE, f, 0.0)
        b = loop(_thinning().with_smoothing(1e-5), AMPLITUDE, f, 0.0)
        share.append(np.max(a.force - b.force))
        if f == 0.1:
            slow_parent = np.ptp(b.force)
        else:
            fast_parent = np.ptp(b.force)
    assert slow_parent < 0.5 * fast_parent
    for s in share:
        assert s == pytest.approx(p["fd_a"] * math.tanh(p["rho_d"] * AMPLITUDE), rel=1e-3)


def test_friction_variant_holds_and_rest_state():
    from mrsuspension.dampers.boucwen import DahlBoucWen, ShearThinningBoucWen
    assert dict(DahlBoucWen.fit_holds) == dict(ShearThinningBoucWen.fit_holds)
    assert DahlBoucWen.command_dynamics == ("eta",)
    assert _with_friction().rest_state(0.003, 0.4) == {"z": 0.0, "y": 0.003, "u_filtered": 0.4, "zd": 0.0}
    assert ms.damper("modified-bouc-wen-dahl", FRICTION, command=CommandSpec("current", 0.0, 1.0)).model \
        == "modified-bouc-wen-dahl"
    with pytest.raises(ParameterError, match="rho_d"):
        _with_friction({**FRICTION, "rho_d": 0.0})


def test_friction_variant_fits_a_random_excitation_test_from_its_default_start():
    """A random stroke and command (datasets.random_test: 3 s at 1 kHz, 5 N
    of noise) of the shipped fitted preset with other friction, filter and
    field values: a default fit from that preset frees eta (the command
    varies) and the three friction parameters, converges, and lands within
    four standard errors of the values that made the data."""
    from mrsuspension.identify.synthetic import random_test
    from mrsuspension.identify.fitting import fit
    start = ms.load_damper("sine-tests-modified-bouc-wen-dahl")
    p = start.parameters.valuesdict()
    true = start.with_values(eta=120.0, fd_a=1.3 * p["fd_a"] + 10.0, fd_b=0.8 * p["fd_b"] + 20.0,
                             rho_d=0.7 * p["rho_d"], alpha_b=1.2 * p["alpha_b"])
    data = random_test(true, duration=3.0, step=1e-3, noise=5.0, seed=3)
    r = fit("modified-bouc-wen-dahl", data)
    assert r.success, (r.status, r.iterations)
    assert {"eta", "fd_a", "fd_b", "rho_d"} <= set(r.free)
    want = true.offset_form().parameters.valuesdict()
    for k in ("eta", "fd_a", "fd_b", "rho_d", "alpha_b"):
        assert abs(r.values[k] - want[k]) < 4 * r.stderr[k], (k, r.values[k], want[k], r.stderr[k])
    assert r.nrmse_overall < 2.0
