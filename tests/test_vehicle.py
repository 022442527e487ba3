"""Tests of mrsuspension.model.vehicle: the quarter car (thesis eq. 3.1, 3.2) and its DAE.

The passive car is linear, so its exact response is known: the references
below are python-control state-space models built here from eq. 3.1
(not from the library), driven by the road displacement and velocity.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control
import numpy as np
import pytest

from scipy.integrate import solve_ivp

import mrsuspension as ms
import mrsuspension.model.presets  # noqa: F401  (ms.model.presets.models_dir)
from mrsuspension.model.vehicle import GRAVITY, QuarterCarModel

STATES = ["z_b", "v_b", "z_w", "v_w"]


def linear_car(car, c, accelerations=True):
    """Eq. 3.1 as a state-space model.

    States ``[z_b, z_b', z_w, z_w']``, inputs ``[z_r, z_r']``, outputs the
    states and (if ``accelerations``) ``[z_b'', z_w'']``. ``c`` is the total
    suspension damping [N s/m].
    """
    p = car.parameters.valuesdict()
    mb, mw, kb, kw, cw = p["m_b"], p["m_w"], p["k_b"], p["k_w"], p["c_w"]
    A = np.array([[0, 1, 0, 0],
                  [-kb / mb, -c / mb, kb / mb, c / mb],
                  [0, 0, 0, 1],
                  [kb / mw, c / mw, -(kb + kw) / mw, -(c + cw) / mw]])
    B = np.array([[0, 0], [0, 0], [0, 0], [kw / mw, cw / mw]])
    if not accelerations:
        return control.ss(A, B, np.eye(4), np.zeros((4, 2)))
    C = np.vstack([np.eye(4), A[1], A[3]])
    D = np.vstack([np.zeros((4, 2)), B[1], B[3]])
    return control.ss(A, B, C, D)


# A relation between an IDAS algebraic signal and an output computed from the
# states holds to the accuracy IDAS gives algebraic variables: its Newton
# iteration stops once the weighted correction is below 0.33 of the
# tolerance, so algebraic values carry errors of the order of rtol (1e-6 by
# default; 1.2e-6 of the force range measured here), not round-off.
ALGEBRAIC_ACCURACY = 3e-6


def _close(actual, desired, rel=1e-7):
    # Algebraic signals satisfy their defining equations to the Newton
    # tolerance at IDAS's steps; at output times they are interpolated, so a
    # relation between an algebraic signal and an output computed from the
    # states holds to the solver's rtol (pass rel=ALGEBRAIC_ACCURACY for those).
    scale = max(np.max(np.abs(desired)), 1e-300)
    np.testing.assert_allclose(actual, desired, rtol=0, atol=rel * scale)


def _bump_reference(sys, t, height=0.05, duration=0.5):
    """Exact-for-piecewise-linear-input response to the half-sine bump from rest at t = 0.

    Integrated in two pieces so the jump of z_r' at the bump's end is not
    smeared over a grid interval; the road is written here from its formula.
    """
    w = math.pi / duration
    on = t <= duration + 1e-12
    u1 = np.vstack([height * np.sin(w * t[on]), height * w * np.cos(w * t[on])])
    r1 = control.forced_response(sys, t[on], u1)
    t2 = np.r_[duration, t[~on]]
    r2 = control.forced_response(sys, t2 - duration, np.zeros((2, t2.size)), X0=r1.states[:, -1])
    return np.hstack([r1.outputs, r2.outputs[:, 1:]])


def _max_errors(res, y, names=STATES + ["body_acceleration", "wheel_acceleration"]):
    return {n: float(np.max(np.abs(res[n] - y[i]))) for i, n in enumerate(names)}


def test_passive_bump_matches_python_control(car, passive):
    """Tolerance: forced_response is exact for piecewise-linear inputs, so its only
    error is the linear interpolation of the sine, at most h w^2 dt^2 / 8 = 1e-8 m
    on z_r and h w^3 dt^2 / 8 = 6e-8 m/s on z_r' at dt = 2e-4 s; the car's gain
    from road to states is of order one. 1e-7 m and 1e-6 m/s leave a margin of
    ~10 (measured: 9e-9 m on z_b, 7e-9 m on z_w); IDAS runs at rtol 1e-10.
    """
    sys = linear_car(car, c=passive.parameters["c"].value)
    errs = {}
    for dt in (1e-3, 2e-4):
        res = ms.simulate(car, passive, ms.bump(), duration=3.0, dt=dt, rtol=1e-10, atol=1e-12)
        ref = _bump_reference(sys, res.t)
        # t = 0 is the bump's start, a breakpoint: the library reports the left
        # limit there (the car at rest, z_r' = 0), the reference the right one.
        assert res["wheel_acceleration"][0] == 0.0 and res["road_velocity"][0] == 0.0
        ref[-1, 0] = 0.0  # the wheel-acceleration row: at rest before the bump
        assert abs(ref[-2, 0]) < 1e-12  # the body feels nothing at that instant either way
        errs[dt] = _max_errors(res, ref)
    e = errs[2e-4]
    assert e["z_b"] < 1e-7 and e["z_w"] < 1e-7, e
    assert e["v_b"] < 1e-6 and e["v_w"] < 1e-6, e
    assert e["body_acceleration"] < 1e-5 and e["wheel_acceleration"] < 1e-4, e
    # The remaining difference is the reference's interpolation error: it falls
    # as dt^2 (a factor 25 from dt = 1e-3 to 2e-4 s).
    assert errs[1e-3]["z_b"] / e["z_b"] > 10


def test_passive_random_road_matches_python_control(car):
    """A passive damper with c != C_b: the car must use c alone (no C_b in parallel).

    Same error budget as the bump; the road's top harmonic (10 Hz) makes the
    reference's interpolation error on z_r' about 1e-6 m/s at dt = 2e-4 s,
    which the light wheel feels most (measured 2.3e-6 m/s on v_w).
    """
    d = ms.damper("passive", {"c": 800.0})
    road = ms.random_road(seed=3)
    res = ms.simulate(car, d, road, duration=4.0, dt=2e-4, rtol=1e-10, atol=1e-12)
    assert res.model.parallel_damping is False
    zr, zv = road(res.t)
    # the run starts at rest on the road height z_r(0)
    x0 = [zr[0], 0.0, zr[0], 0.0]
    e = _max_errors(res, control.forced_response(linear_car(car, c=800.0), res.t, np.vstack([zr, zv]),
                                                 X0=x0).outputs)
    assert e["z_b"] < 1e-7 and e["z_w"] < 2e-7, e
    assert e["v_b"] < 2e-6 and e["v_w"] < 1e-5, e
    # and it is not the car with 800 + 1500 N s/m
    wrong = _max_errors(res, control.forced_response(linear_car(car, c=2300.0), res.t,
                                                     np.vstack([zr, zv]), X0=x0).outputs)
    assert wrong["z_b"] > 1e3 * e["z_b"]


def _energy_terms(res, car, c):
    p = car.parameters.valuesdict()
    zb, vb, zw, vw = (res[n] for n in STATES)
    zr, zv = res["road_displacement"], res["road_velocity"]
    tyre = p["k_w"] * (zr - zw) + p["c_w"] * (zv - vw)  # force of the road on the wheel
    energy = (0.5 * p["m_b"] * vb ** 2 + 0.5 * p["m_w"] * vw ** 2
              + 0.5 * p["k_b"] * (zb - zw) ** 2 + 0.5 * p["k_w"] * (zw - zr) ** 2)
    return energy, tyre * zv, c * (vb - vw) ** 2 + p["c_w"] * (zv - vw) ** 2


def test_energy_balance_random_road(car, passive):
    """dE = road work through the tyre - dissipation in c_b and c_w.

    E = kinetic + suspension-spring + tyre-spring energy (gravity is out:
    displacements are from static equilibrium). The road's point moves at
    z_r' and pushes the tyre with K_w (z_r - z_w) + C_w (z_r' - z_w'); its
    power is that force times z_r'.
    """
    c = passive.parameters["c"].value
    res = ms.simulate(car, passive, ms.random_road(seed=1), duration=3.0, dt=1e-4, rtol=1e-10,
                      atol=1e-12)
    energy, power_in, power_lost = _energy_terms(res, car, c)
    work = np.trapezoid(power_in, res.t)
    lost = np.trapezoid(power_lost, res.t)
    residual = (energy[-1] - energy[0]) - (work - lost)
    assert lost > 1.0  # J: a real run, not a trivial one
    assert abs(residual) < 1e-5 * lost, (residual, lost)  # measured ~1e-8 relative


def test_energy_balance_bump(car, passive):
    """Same balance over the bump; the power jumps at the bump's end (z_r' -> 0),
    so each smooth piece is integrated separately, with the right limit at
    t = 0.5 s written out (states are continuous there)."""
    c = passive.parameters["c"].value
    p = car.parameters.valuesdict()
    res = ms.simulate(car, passive, ms.bump(), duration=2.0, dt=1e-4, rtol=1e-10, atol=1e-12)
    energy, power_in, power_lost = _energy_terms(res, car, c)
    k = int(np.argmin(np.abs(res.t - 0.5)))
    assert res.t[k] == pytest.approx(0.5, abs=1e-12)
    vb, vw = res["v_b"][k], res["v_w"][k]
    # right limit at the bump's end: z_r = 0 and z_r' = 0
    in_right = 0.0
    lost_right = c * (vb - vw) ** 2 + p["c_w"] * vw ** 2
    t1, t2 = res.t[:k + 1], res.t[k:]
    work = np.trapezoid(power_in[:k + 1], t1) + np.trapezoid(np.r_[in_right, power_in[k + 1:]], t2)
    lost = np.trapezoid(power_lost[:k + 1], t1) + np.trapezoid(np.r_[lost_right, power_lost[k + 1:]], t2)
    residual = (energy[-1] - energy[0]) - (work - lost)
    assert lost > 10.0
    assert abs(residual) < 1e-5 * lost, (residual, lost)


@pytest.mark.parametrize("command", [0.0, 2.0])
def test_spencer_static_equilibrium(car, spencer, command):
    """At rest y = x, z = 0, so F = k1 (x - x0) (c1 y' = 0), and the body balance
    K_b x + k1 (x - x0) = 0 gives x = k1 x0 / (K_b + k1); the wheel balance then
    needs zero tyre force, so z_w = z_r = 0 and z_b = x (2.42 mm up)."""
    model = QuarterCarModel(car, spencer, ms.flat())
    eq = model.equilibrium(command)
    s, sig = eq["states"], eq["signals"]
    p, q = car.parameters.valuesdict(), spencer.parameters.valuesdict()
    expected = q["k1"] * q["x0"] / (p["k_b"] + q["k1"])
    assert s["z_b"] == pytest.approx(expected, rel=1e-10)
    assert abs(s["z_w"]) < 1e-14
    assert s["v_b"] == 0.0 and s["v_w"] == 0.0
    assert s["y"] == pytest.approx(s["z_b"] - s["z_w"], rel=1e-12)
    assert s["z"] == 0.0 and s["u_filtered"] == command
    assert abs(sig["body_acceleration"]) < 1e-12 and abs(sig["wheel_acceleration"]) < 1e-12
    # the damper carries the spring's share: F = -K_b x
    assert sig["damper_force"] == pytest.approx(-p["k_b"] * expected, rel=1e-10)
    assert abs(sig["tyre_force"]) < 1e-9
    res = ms.simulate(model, duration=2.0, dt=1e-3, command=command)
    for name, value in res.states.items():
        assert np.max(np.abs(value - s[name])) < 1e-12, name
    assert np.max(np.abs(res["body_acceleration"])) < 1e-9


def test_passive_equilibrium_is_zero(car, passive):
    eq = QuarterCarModel(car, passive, ms.bump(start=0.2)).equilibrium(0.0)
    assert all(v == pytest.approx(0.0, abs=1e-14) for v in eq["states"].values())


def test_parallel_damping_defaults(car, passive, spencer):
    m_pas = QuarterCarModel(car, passive, ms.bump())
    m_mr = QuarterCarModel(car, spencer, ms.bump())
    assert m_pas.parallel_damping is False
    assert m_mr.parallel_damping is True
    c_b = car.parameters["c_b"].value
    r = ms.simulate(m_pas, duration=1.0, dt=1e-3)
    _close(r["damper_force"], r["mr_force"], rel=ALGEBRAIC_ACCURACY)  # algebraic vs output
    _close(r["mr_force"], passive.parameters["c"].value * r["suspension_velocity"])  # both outputs
    r = ms.simulate(m_mr, duration=1.0, dt=1e-3, command=1.0)
    _close(r["damper_force"], r["mr_force"] + c_b * r["suspension_velocity"], rel=ALGEBRAIC_ACCURACY)
    # and not the damper alone
    assert np.max(np.abs(r["damper_force"] - r["mr_force"])) > 1e-2 * np.max(np.abs(r["damper_force"]))
    assert np.max(np.abs(c_b * r["suspension_velocity"])) > 100  # the parallel term matters here


def test_parallel_damping_overrides(car, passive, spencer):
    c_b = car.parameters["c_b"].value
    r = ms.simulate(car, passive, ms.bump(), duration=1.0, dt=1e-3, parallel_damping=True)
    assert r.model.parallel_damping is True
    _close(r["damper_force"], (passive.parameters["c"].value + c_b) * r["suspension_velocity"])
    r = ms.simulate(car, spencer, ms.bump(), duration=1.0, dt=1e-3, parallel_damping=False)
    assert r.model.parallel_damping is False
    _close(r["damper_force"], r["mr_force"])


def test_step_impulse_matches_python_control(car, passive):
    """An ideal step of h in z_r makes z_r' = h delta(t - t_s): the tyre damper
    gives the wheel an impulse c_w h, so z_w' jumps by c_w h / m_w. The exact
    response of the linear car is h (step response to z_r + impulse response to
    z_r'), computed by python-control, delayed to t_s = 0.5 s."""
    h, ts = 0.05, 0.5
    p = car.parameters.valuesdict()
    res = ms.simulate(car, passive, ms.step(h, ts), duration=2.5, dt=1e-3, rtol=1e-8, atol=1e-11)
    before = res.t <= ts + 1e-12
    for n in STATES:
        assert np.all(res[n][before] == 0.0), n  # nothing happens before the step
    after = res.t >= ts - 1e-12
    tau = res.t[after] - ts
    sys = linear_car(car, c=passive.parameters["c"].value, accelerations=False)
    y = h * (np.squeeze(control.step_response(sys, tau, input=0).outputs)
             + np.squeeze(control.impulse_response(sys, tau, input=1).outputs))
    # impulse response starts at B: the jump itself
    assert y[3, 0] == pytest.approx(p["c_w"] * h / p["m_w"], rel=1e-12)
    # the output at t_s is the left limit (before the jump); compare after it
    e = {n: float(np.max(np.abs(res[n][after][1:] - y[i, 1:]))) for i, n in enumerate(STATES)}
    assert e["z_b"] < 1e-7 and e["z_w"] < 1e-7, e  # measured 2e-9, 6e-9 m
    assert e["v_b"] < 1e-6 and e["v_w"] < 5e-6, e  # measured 2e-8, 5e-7 m/s


def test_jump_formula(car, passive):
    model = QuarterCarModel(car, passive, ms.step())
    x = np.array([0.01, 0.2, -0.003, 0.4])
    out = model.jump(x, 0.05)
    p = car.parameters.valuesdict()
    np.testing.assert_array_equal(out[:3], x[:3])  # positions and body velocity do not jump
    assert out[3] == pytest.approx(0.4 + p["c_w"] * 0.05 / p["m_w"], rel=1e-15)
    np.testing.assert_array_equal(x, [0.01, 0.2, -0.003, 0.4])  # input not modified


def test_sign_conventions(car, passive):
    """Extension (z_b' > z_w') gives a positive damper force, which pulls the
    body down and the wheel up; the tyre force is positive in compression."""
    r = ms.simulate(car, passive, ms.flat(), duration=0.05, dt=1e-3, initial={"v_b": 0.1})
    p = car.parameters.valuesdict()
    k = 1  # first integrated sample (t = 1 ms): still extending
    assert r["suspension_velocity"][k] > 0
    assert r["damper_force"][k] > 0
    assert r["body_acceleration"][k] < 0
    assert r["wheel_acceleration"][k] > 0
    # The accelerations are eq. 3.1 at every sample: body feels -F, wheel +F.
    d = r["suspension_deflection"]
    _close(p["m_b"] * r["body_acceleration"], -p["k_b"] * d - r["damper_force"])
    _close(p["m_w"] * r["wheel_acceleration"], p["k_b"] * d + r["damper_force"] + r["tyre_force"])
    _close(d, r["z_b"] - r["z_w"])
    _close(r["tyre_force"], p["k_w"] * (r["road_displacement"] - r["z_w"])
           + p["c_w"] * (r["road_velocity"] - r["v_w"]))
    # The wheel moves up, so the tyre decompresses: negative dynamic tyre load.
    assert r["z_w"][10] > 0 and r["tyre_force"][10] < 0
    # The acceleration signal is the derivative of the velocity state.
    dv = np.gradient(r["v_b"], r.t)
    np.testing.assert_allclose(dv[2:-2], r["body_acceleration"][2:-2], rtol=0,
                               atol=1e-3 * np.max(np.abs(r["body_acceleration"])))


def test_car_parameters_and_frequencies(car):
    assert car.m_b == 380.0 and car.m_w == 31.0 and car.k_b == 29000.0 and car.k_w == 228000.0
    assert car.c_b == 1500.0 and car.c_w == 110.0
    fb, fw = car.natural_frequencies()
    # undamped eigenfrequencies of [[m_b, 0], [0, m_w]] x'' + K x = 0, done here by hand
    a, b = car.m_b * car.m_w, -(car.m_b * (car.k_b + car.k_w) + car.m_w * car.k_b)
    cc = car.k_b * car.k_w
    w2 = np.sort(np.roots([a, b, cc]))
    assert (fb, fw) == pytest.approx(tuple(np.sqrt(w2) / (2 * math.pi)), rel=1e-10)
    assert 1.0 < fb < 1.5 and 13 < fw < 15


def test_bad_vehicle_values():
    with pytest.raises(ms.ParameterError, match="m_b"):
        ms.quarter_car(m_b=-1.0, m_w=31.0, k_b=29000.0, k_w=228000.0, c_b=1500.0, c_w=110.0)
    with pytest.raises(ms.ParameterError, match="c_w"):
        ms.quarter_car(m_b=380.0, m_w=31.0, k_b=29000.0, k_w=228000.0, c_b=1500.0)
    with pytest.raises(TypeError, match="car"):
        QuarterCarModel("thesis", ms.load_damper("passive"), ms.flat())


# -- tyre contact -------------------------------------------------------------------------

def _contact_lost_fraction(r, static):
    """Time share with the dynamic tyre load beyond the static one in unloading
    (each sample stands for half of each adjacent interval)."""
    lost = (r["tyre_force"] < -static).astype(float)
    w = np.zeros(r.t.size)
    d = np.diff(r.t)
    w[:-1] += d / 2
    w[1:] += d / 2
    return float(np.sum(w * lost) / (r.t[-1] - r.t[0]))


def test_linear_tyre_pulls_on_a_rough_road_and_the_run_warns(car, spencer):
    """ISO E at 20 m/s: the linear tyre of eq. 3.1/3.2 pulls the wheel down for a
    few percent of the time; the metric measures it and the run says so."""
    with pytest.warns(RuntimeWarning, match=r"pulled the wheel down.*tyre='unilateral'"):
        r = ms.simulate(car, spencer, ms.iso8608("E", 20.0, seed=1), duration=4.0, command=1.0)
    static = (car.m_b + car.m_w) * GRAVITY
    loss = r.metrics["tyre_contact_loss"]
    assert loss > 0.01
    assert loss == pytest.approx(_contact_lost_fraction(r, static), abs=1e-3)


def test_unilateral_tyre_cannot_pull_and_the_wheel_hops(car, spencer):
    lifted = dataclasses.replace(car, tyre="unilateral")
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no contact-loss warning for a tyre that cannot pull
        r = ms.simulate(lifted, spencer, ms.iso8608("E", 20.0, seed=1), duration=4.0, command=1.0)
    static = (car.m_b + car.m_w) * GRAVITY
    total = static + r["tyre_force"]
    assert np.min(total) > -1e-6 * static  # the ramp never goes below zero
    # in the air: total load below s ln 2, where the linear load would be negative
    airborne = _contact_lost_fraction(r, static - lifted.tyre_smoothing * math.log(2))
    assert r.metrics["tyre_contact_loss"] == pytest.approx(airborne, abs=1e-3) and airborne > 0.05
    # the wheel leaves the road: above where the tyre would be unloaded
    gap = r["z_w"] - r["road_displacement"] - static / car.k_w
    assert np.max(gap) > 1e-3
    with pytest.warns(RuntimeWarning, match="pulled the wheel down"):
        linear = ms.simulate(car, spencer, ms.iso8608("E", 20.0, seed=1), duration=4.0, command=1.0)
    assert np.max(np.abs(linear["z_w"] - r["z_w"])) > 1e-3  # it matters


def test_unilateral_tyre_is_the_linear_one_while_in_contact(car, passive):
    a = ms.simulate(car, passive, ms.bump(), duration=2.0, rtol=1e-9, atol=1e-12)
    b = ms.simulate(dataclasses.replace(car, tyre="unilateral"), passive, ms.bump(), duration=2.0,
                    rtol=1e-9, atol=1e-12)
    assert a.metrics["tyre_contact_loss"] == 0.0
    np.testing.assert_allclose(b["z_w"], a["z_w"], rtol=0, atol=1e-10)


def test_unilateral_tyre_matches_scipy_through_lift_off(car, passive):
    """A sharp bump (0.08 m in 0.08 s) throws the wheel off the road; the library
    against LSODA on the same equations, with the smooth ramp s log(1 + e^(L/s))
    written independently (numpy's logaddexp)."""
    s_f = 10.0
    lifted = dataclasses.replace(car, tyre="unilateral", tyre_smoothing=s_f)
    road = ms.bump(height=0.08, duration=0.08, start=0.05)
    res = ms.simulate(lifted, passive, road, duration=0.6, dt=1e-4, rtol=1e-9, atol=1e-12)
    p = car.parameters.valuesdict()
    c = passive.parameters["c"].value
    static = (p["m_b"] + p["m_w"]) * GRAVITY

    def rhs(t, y, on):
        zb, vb, zw, vw = y
        w = math.pi / 0.08
        zr, zv = (0.08 * math.sin(w * (t - 0.05)), 0.08 * w * math.cos(w * (t - 0.05))) if on else (0.0, 0.0)
        fs = p["k_b"] * (zb - zw) + c * (vb - vw)
        load = static + p["k_w"] * (zr - zw) + p["c_w"] * (zv - vw)
        tyre = s_f * np.logaddexp(0.0, load / s_f) - static
        return [vb, -fs / p["m_b"], vw, (fs + tyre) / p["m_w"]]

    opts = dict(method="LSODA", rtol=1e-11, atol=1e-13)
    t = res.t
    pieces = [(0.0, 0.05, False), (0.05, 0.13, True), (0.13, 0.6, False)]
    y = np.zeros(4)
    out = np.zeros((4, t.size))
    for ta, tb, on in pieces:
        sel = (t > ta + 1e-12) & (t <= tb + 1e-12)
        sol = solve_ivp(rhs, (ta, tb), y, t_eval=np.r_[t[sel], tb] if t[sel][-1] < tb else t[sel], args=(on,),
                        **opts)
        assert sol.success
        out[:, sel] = sol.y[:, :sel.sum()]
        y = sol.y[:, -1]
    lost = (static + res["tyre_force"]) < 1.0
    assert lost.mean() > 0.05  # the wheel is really in the air for a while
    assert np.max(np.abs(res["z_w"][1:] - out[2, 1:])) < 1e-7
    assert np.max(np.abs(res["z_b"][1:] - out[0, 1:])) < 1e-7


def test_tyre_option_is_checked(car):
    with pytest.raises(ms.ParameterError, match="tyre must be one of linear, unilateral"):
        dataclasses.replace(car, tyre="rubber")
    with pytest.raises(ms.ParameterError, match="tyre_smoothing must be a positive force"):
        dataclasses.replace(car, tyre="unilateral", tyre_smoothing=0.0)


def test_tyre_from_a_preset_file(tmp_path):
    text = (Path(ms.model.presets.models_dir()) / "vehicles" / "thesis.toml").read_text()
    f = tmp_path / "v.toml"
    f.write_text('tyre = "unilateral"\ntyre_smoothing = 5.0\n' + text)
    car = ms.load_vehicle(f)
    assert car.tyre == "unilateral" and car.tyre_smoothing == 5.0
    f.write_text('tyre = "solid"\n' + text)
    with pytest.raises(ms.PresetError, match="tyre must be one of 'linear', 'unilateral'"):
        ms.load_vehicle(f)


def test_unilateral_tyre_lands_as_scipy_says(car):
    """Many lift-offs and landings on a rough road (ISO E at 30 m/s). A landing
    is a sharp event an adaptive solver's error estimate can step over (without
    a bound on its step, IDAS was 0.06 m/s off here at any tolerance); against
    LSODA on the same equations and the same road (the sampled road's cubics,
    rebuilt here in numpy from its exact knots)."""
    bingham = ms.load_damper("thesis-bingham")
    lifted = dataclasses.replace(car, tyre="unilateral")
    res = ms.simulate(lifted, bingham, ms.iso8608("E", 30.0, seed=2), duration=3.0, dt=1e-3)
    h = res.road.step
    zk, vk = res.road.source.sample(0.0, h, int(3.0 / h) + 3)
    p, q = car.parameters.valuesdict(), bingham.parameters.valuesdict()
    static = (p["m_b"] + p["m_w"]) * GRAVITY
    s_f, eps = lifted.tyre_smoothing, bingham.smoothing

    def road(t):
        k = int(t // h)
        s, z0, z1, d0, d1 = t / h - k, zk[k], zk[k + 1], vk[k] * h, vk[k + 1] * h
        c2, c3 = 3 * (z1 - z0) - 2 * d0 - d1, 2 * (z0 - z1) + d0 + d1
        return ((c3 * s + c2) * s + d0) * s + z0, ((3 * c3 * s + 2 * c2) * s + d0) / h

    def rhs(t, y):
        zb, vb, zw, vw = y
        zr, zv = road(t)
        dv = vb - vw
        f = q["fc"] * math.tanh(dv / eps) + q["c0"] * dv + p["c_b"] * dv
        load = static + p["k_w"] * (zr - zw) + p["c_w"] * (zv - vw)
        tyre = s_f * np.logaddexp(0.0, load / s_f) - static
        return [vb, (-p["k_b"] * (zb - zw) - f) / p["m_b"], vw, (p["k_b"] * (zb - zw) + f + tyre) / p["m_w"]]

    y0 = [res[n][0] for n in ("z_b", "v_b", "z_w", "v_w")]
    sol = solve_ivp(rhs, (0.0, 3.0), y0, t_eval=res.t, method="LSODA", rtol=1e-11, atol=1e-13)
    assert sol.success
    assert ((static + res["tyre_force"]) < s_f).mean() > 0.2  # in the air a fifth of the time
    assert np.max(np.abs(res["v_w"] - sol.y[3])) < 3e-4  # measured 2.7e-5 m/s at the default rtol
    assert np.max(np.abs(res["z_w"] - sol.y[2])) < 3e-6
