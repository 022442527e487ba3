"""Tests of mrsuspension.simulation.metrics: pure functions on signals with known answers,
the ISO 2631-1 Wk weighting and its discrete filter, and metrics of real runs
checked against an independent linear quarter-car solution."""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp, trapezoid
from scipy.optimize import brentq

import mrsuspension as ms
from mrsuspension.simulation import metrics as M
from mrsuspension.simulation.simulator import time_grid


# -- elementary statistics ------------------------------------------------------

def test_rms_and_peak_of_a_sine():
    A, f = 0.7, 3.0
    t = np.linspace(0.0, 2.0, 2001)              # 6 whole periods, quarter periods on the grid
    x = A * np.sin(2 * np.pi * f * t)
    assert M.rms(x, t) == pytest.approx(A / math.sqrt(2), rel=1e-12)
    assert M.rms(x[:-1]) == pytest.approx(A / math.sqrt(2), rel=1e-12)   # sample mean, whole periods
    assert M.peak(x) == pytest.approx(A, rel=1e-12)
    assert M.peak(-x) == pytest.approx(A, rel=1e-12)
    c = 0.2
    assert M.rms(c + x, t) == pytest.approx(math.sqrt(c * c + A * A / 2), rel=1e-12)


def test_rms_is_a_time_average_on_a_non_uniform_grid():
    # samples crowded near a zero of the sine must not weigh more than their time share
    A, f = 1.3, 2.0
    t = np.r_[np.linspace(0, 0.1, 5001)[:-1], np.linspace(0.1, 5.0, 2001)]
    x = A * np.sin(2 * np.pi * f * t)
    assert M.rms(x, t) == pytest.approx(A / math.sqrt(2), rel=1e-5)
    assert M.rms(x) < 0.95 * A / math.sqrt(2)   # the plain sample mean is biased here


def test_rms_and_peak_reject_bad_input():
    with pytest.raises(ValueError, match="one length"):
        M.rms([1.0, 2.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="increasing"):
        M.rms([1.0, 2.0, 3.0], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="non-empty"):
        M.peak([])


def test_uniform_step():
    t = time_grid(5.0, 1e-3)
    assert M.uniform_step(t) == pytest.approx(1e-3, rel=1e-12)
    bad = np.r_[t[:100], t[100:] + 3e-4]
    with pytest.raises(ValueError, match="uniformly sampled"):
        M.uniform_step(bad)
    with pytest.raises(ValueError, match="increasing"):
        M.uniform_step([0.0, 1.0, 0.5])


# -- Wk weighting -----------------------------------------------------------------

# |Wk| at these frequencies, thesis notes (ISO 2631-1 Table 3, rounded to 2 digits)
WK_TABLE = [(1.0, 0.48), (4.0, 0.97), (6.3, 1.05), (8.0, 1.04), (80.0, 0.13)]


@pytest.mark.parametrize("f, gain", WK_TABLE)
def test_wk_gain_at_tabulated_frequencies(f, gain):
    assert abs(M.wk_weighting(f)) == pytest.approx(gain, rel=0.02)


def test_wk_asymptotes():
    g = np.abs(M.wk_weighting([0.0, 1e-3, 1e-2, 1e3, 1e4]))
    assert g[0] == 0.0
    assert g[2] / g[1] == pytest.approx(100.0, rel=1e-3)   # 2nd-order high-pass: +40 dB/decade
    assert g[4] / g[3] == pytest.approx(1e-3, rel=1e-2)    # 2nd-order low-pass x 1st-order roll-off: -60 dB/decade
    with pytest.raises(ValueError, match="frequencies"):
        M.wk_weighting([-1.0])


@pytest.mark.parametrize("f, amp_tol, phase_tol_deg", [(1.0, 1e-3, 0.5), (4.0, 1e-3, 0.5), (8.0, 1e-3, 0.5),
                                                       (16.0, 1e-3, 0.5), (50.0, 1e-2, 2.0)])
def test_wk_filter_reproduces_the_analytic_gain_on_a_sine(f, amp_tol, phase_tol_deg):
    dt = 1e-3
    t = np.arange(0.0, 12.0, dt)                  # the 0.4 Hz high-pass forgets the start in a few s
    y = M.wk_filter(np.sin(2 * np.pi * f * t), dt)
    tail = t >= 9.0
    # least-squares steady-state sine: y = c1 sin + c2 cos = Im(H e^{i w t})
    X = np.column_stack([np.sin(2 * np.pi * f * t[tail]), np.cos(2 * np.pi * f * t[tail])])
    c1, c2 = np.linalg.lstsq(X, y[tail], rcond=None)[0]
    h = M.wk_weighting(f)
    assert math.hypot(c1, c2) == pytest.approx(abs(h), rel=amp_tol)
    dphase = math.degrees(math.atan2(c2, c1) - np.angle(h))
    assert abs((dphase + 180) % 360 - 180) < phase_tol_deg


def test_wk_filter_needs_fine_uniform_sampling():
    with pytest.raises(ValueError, match="dt < 5 ms"):
        M.wk_filter(np.zeros(10), 5e-3)
    with pytest.raises(ValueError, match="positive"):
        M.wk_sos(-1e-3)
    t = np.r_[0.0, np.cumsum(np.full(99, 1e-3)) * np.linspace(1, 1.5, 99)]
    with pytest.raises(ValueError, match="uniformly sampled"):
        M.wk_rms(np.zeros(t.size), t)


def test_wk_rms_of_a_sine_is_gain_times_rms():
    dt = 1e-3
    t = time_grid(20.0, dt)
    f, A = 5.0, 2.0
    aw = M.wk_rms(A * np.sin(2 * np.pi * f * t), t)
    # start-up transient of the high-pass costs a little over 20 s
    assert aw == pytest.approx(abs(M.wk_weighting(f)) * A / math.sqrt(2), rel=5e-3)


# -- comfort classes ---------------------------------------------------------------

@pytest.mark.parametrize("aw, words", [
    (0.0, "not uncomfortable"), (0.2, "not uncomfortable"), (0.3149, "not uncomfortable"),
    (0.315, "a little uncomfortable"), (0.45, "a little uncomfortable"),
    (0.55, "a little uncomfortable"), (0.57, "fairly uncomfortable"),      # overlap 0.5-0.63, split at 0.561
    (0.7, "fairly uncomfortable"), (0.85, "fairly uncomfortable"), (0.95, "uncomfortable"),  # 0.8-1 at 0.894
    (1.1, "uncomfortable"), (1.4, "uncomfortable"), (1.45, "very uncomfortable"),  # 1.25-1.6 at 1.414
    (1.8, "very uncomfortable"), (2.2, "very uncomfortable"), (2.3, "extremely uncomfortable"),  # 2-2.5 at 2.236
    (10.0, "extremely uncomfortable"),
])
def test_comfort_class(aw, words):
    assert M.comfort_class(aw) == words


def test_comfort_bands_show_the_overlaps():
    assert M.comfort_bands(0.2) == ("not uncomfortable",)
    assert M.comfort_bands(0.55) == ("a little uncomfortable", "fairly uncomfortable")
    assert M.comfort_bands(0.9) == ("fairly uncomfortable", "uncomfortable")
    assert M.comfort_bands(3.0) == ("extremely uncomfortable",)
    for aw in np.linspace(0.0, 4.0, 401):   # the single class is always one of the standard's bands
        assert M.comfort_class(aw) in M.comfort_bands(aw)
    for bad in (-0.1, math.nan):
        with pytest.raises(ValueError, match="wk_rms"):
            M.comfort_class(bad)


# -- transient metrics on analytic second-order responses --------------------------

def second_order_step(tau, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), tau >= 0 (zeta < 1)."""
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)
    return 1 - np.exp(-zeta * wn * tau) / math.sqrt(1 - zeta ** 2) * np.sin(wd * tau + phi)


def exact_last_crossing(err, t_end, band, h=1e-5):
    """Last time at which the continuous |err(t)| equals band (fine scan + brentq)."""
    tt = np.arange(0.0, t_end, h)
    out = np.nonzero(np.abs(err(tt)) > band)[0][-1]
    return brentq(lambda s: abs(err(s)) - band, tt[out], tt[out + 1], xtol=1e-12)


@pytest.mark.parametrize("zeta", [0.2, 0.45, 0.7])
def test_overshoot_and_settling_of_a_second_order_step(zeta):
    wn, H, ts, z0 = 2 * math.pi * 1.5, 0.05, 0.5, 2.4e-3   # a static offset z0, a step at ts
    dt = 1e-3
    t = time_grid(8.0, dt)
    tau = np.clip(t - ts, 0.0, None)
    y = z0 + H * second_order_step(tau, zeta, wn)
    target = z0 + H
    os_exact = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert M.step_overshoot(y, target, H) == pytest.approx(os_exact, abs=1e-4)
    assert M.step_overshoot(2 * z0 - y, 2 * z0 - target, -H) == pytest.approx(os_exact, abs=1e-4)

    ts_num = M.settling_time(t, y, target, H, start=ts)
    ts_exact = exact_last_crossing(lambda s: second_order_step(s, zeta, wn) - 1, 8.0 - ts, 0.02)
    assert abs(ts_num - ts_exact) < dt
    # envelope estimate: |e| <= exp(-zeta wn t) / sqrt(1 - zeta^2) bounds it above; the error's
    # extrema (every pi / wd) are exactly exp(-zeta wn t_k), so the last one above the band is
    # within pi / wd before ln(50) / (zeta wn) and the crossing comes after it
    wd = wn * math.sqrt(1 - zeta ** 2)
    t_env = math.log(1 / (0.02 * math.sqrt(1 - zeta ** 2))) / (zeta * wn)
    t_peaks = math.log(1 / 0.02) / (zeta * wn)
    assert t_peaks - math.pi / wd < ts_num < t_env + dt
    assert M.steady_state_error(y, target) == pytest.approx(y[-1] - target, abs=0)


def test_critically_damped_step_has_no_overshoot():
    wn, dt = 2 * math.pi, 1e-3
    t = time_grid(5.0, dt)
    y = 1 - (1 + wn * t) * np.exp(-wn * t)
    assert M.step_overshoot(y, 1.0, 1.0) == 0.0
    x = brentq(lambda x: (1 + x) * math.exp(-x) - 0.02, 1.0, 20.0)     # (1 + wn t) e^{-wn t} = 0.02
    assert M.settling_time(t, y, 1.0, 1.0) == pytest.approx(x / wn, abs=dt)


def test_settling_time_edge_cases():
    t = time_grid(2.0, 1e-3)
    y = 1 - np.exp(-t)                       # still 13 % away at the end: never settles in the record
    assert math.isnan(M.settling_time(t, y, 1.0, 1.0))
    assert M.settling_time(t, np.ones_like(t), 1.0, 1.0) == 0.0   # never outside the band
    with pytest.raises(ValueError, match="amplitude"):
        M.settling_time(t, y, 1.0, 0.0)
    with pytest.raises(ValueError, match="start"):
        M.settling_time(t, y, 1.0, 1.0, start=3.0)


@pytest.mark.parametrize("zeta", [0.15, 0.3, 0.6])
def test_rebound_of_a_pulse_response(zeta):
    # free response after an impulse: successive opposite extrema shrink by exp(-zeta pi / sqrt(1 - zeta^2))
    wn, dt = 2 * math.pi * 1.4, 1e-4
    t = time_grid(6.0, dt)
    e = np.exp(-zeta * wn * t) * np.sin(wn * math.sqrt(1 - zeta ** 2) * t)
    ratio = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert M.rebound_overshoot(0.3 + 0.02 * e, 0.3) == pytest.approx(ratio, rel=1e-3)
    assert M.rebound_overshoot(0.3 - 0.02 * e, 0.3) == pytest.approx(ratio, rel=1e-3)
    assert math.isnan(M.rebound_overshoot(np.full(5, 0.3), 0.3))


def test_transient_reference():
    ref = M.transient_reference(ms.step(0.05, 0.5), z_b_eq=2e-3, z_r0=0.0, t0=0.0)
    assert ref == pytest.approx({"target": 0.052, "height": 0.05, "start": 0.5})
    ref = M.transient_reference(ms.bump(0.05, 0.5, start=1.0), z_b_eq=0.0, z_r0=0.0, t0=0.0)
    assert ref == pytest.approx({"target": 0.0, "height": 0.0, "start": 1.0})
    # a run that starts after the step, on the raised road: nothing left to settle
    ref = M.transient_reference(ms.step(0.05, 0.5), z_b_eq=0.05, z_r0=0.05, t0=1.0)
    assert ref == pytest.approx({"target": 0.05, "height": 0.0, "start": 1.0})
    assert M.transient_reference(ms.random_road(), 0.0, 0.0, 0.0) is None


def test_run_starting_on_the_raised_road_after_a_step():
    res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.step(0.05, 0.5), t=time_grid(1.0, 1e-3, t0=1.0))
    assert res.equilibrium["states"]["z_b"] == pytest.approx(0.05, rel=1e-9)
    m = res.metrics
    assert abs(m["steady_state_error"]) < 1e-9 and m["body_displacement_peak"] < 1e-9
    assert math.isnan(m["settling_time"]) and math.isnan(m["overshoot"])


# -- real runs ----------------------------------------------------------------------

def linear_reference(car, c, road, t):
    """Independent plain-scipy solution of the linear passive quarter car (eq. 3.1).

    Samples at a breakpoint are the left limit (as :func:`ms.simulate` returns
    them); an ideal step gives the wheel the velocity jump c_w H / m_w.
    """
    m_b, m_w, k_b, k_w, c_w = car.m_b, car.m_w, car.k_b, car.k_w, car.c_w

    def rhs(_t, x, zr, zv):
        zb, vb, zw, vw = x
        fs = k_b * (zb - zw) + c * (vb - vw)
        return [vb, -fs / m_b, vw, (fs + k_w * (zr(_t) - zw) + c_w * (zv(_t) - vw)) / m_w]

    X = np.zeros((4, t.size))
    if isinstance(road, ms.roads.Step):
        H, t1 = road.height, road.time
        pieces = [(t1, t[-1], lambda s: H, lambda s: 0.0, c_w * H / m_w)]
    else:
        h, T, t0 = road.height, road.duration, road.start
        w = math.pi / T
        pieces = [(t0, t0 + T, lambda s: h * math.sin(w * (s - t0)), lambda s: h * w * math.cos(w * (s - t0)), 0.0),
                  (t0 + T, t[-1], lambda s: 0.0, lambda s: 0.0, 0.0)]
        assert t0 == t[0]
    x = np.zeros(4)
    for ta, tb, zr, zv, dv_w in pieces:
        x = x + [0, 0, 0, dv_w]
        idx = np.nonzero((t > ta) & (t <= tb + 1e-12))[0]
        sol = solve_ivp(rhs, (ta, tb), x, method="DOP853", t_eval=t[idx], rtol=1e-11, atol=1e-14, args=(zr, zv))
        X[:, idx] = sol.y
        x = sol.y[:, -1]
    zr = np.asarray(road(t)[0]) if not isinstance(road, ms.roads.Step) else np.where(t > road.time, road.height, 0.0)
    zv = np.asarray(road(t)[1]) if not isinstance(road, ms.roads.Step) else np.zeros_like(t)
    if not isinstance(road, ms.roads.Step):
        zv[t == road.start + road.duration] = road.height * (math.pi / road.duration) * math.cos(math.pi)  # left limit
    zb, vb, zw, vw = X
    acc = -(k_b * (zb - zw) + c * (vb - vw)) / m_b
    tyre = k_w * (zr - zw) + c_w * (zv - vw)
    return zb, vb, acc, zb - zw, tyre


@pytest.fixture(scope="module")
def passive_runs():
    car, damper = ms.quarter_car(), ms.load_damper("passive")
    runs = {name: ms.simulate(car, damper, road, duration=5.0, rtol=1e-8, atol=1e-11)
            for name, road in (("step", ms.step()), ("bump", ms.bump()))}
    return car, damper.parameters["c"].value, runs


@pytest.mark.parametrize("name", ["step", "bump"])
def test_passive_run_metrics_match_an_independent_linear_solution(passive_runs, name):
    car, c, runs = passive_runs
    res = runs[name]
    m = res.metrics
    assert list(m) == list(M.METRIC_UNITS)
    assert all(isinstance(v, float) and math.isfinite(v) for v in m.values())

    zb, vb, acc, defl, tyre = linear_reference(car, c, res.model.road, res.t)
    assert np.max(np.abs(res["z_b"] - zb)) < 1e-7          # same motion (prerequisite)
    t = res.t
    g = 9.80665
    assert m["body_displacement_peak"] == pytest.approx(M.peak(zb), rel=1e-5)
    assert m["body_velocity_peak"] == pytest.approx(M.peak(vb), rel=1e-5)
    assert m["body_acceleration_peak"] == pytest.approx(M.peak(acc), rel=1e-5)
    assert m["body_acceleration_rms"] == pytest.approx(M.rms(acc, t), rel=1e-5)
    assert m["body_acceleration_wk_rms"] == pytest.approx(M.wk_rms(acc, t), rel=1e-5)
    assert m["suspension_travel_peak"] == pytest.approx(M.peak(defl), rel=1e-5)
    assert m["suspension_travel_rms"] == pytest.approx(M.rms(defl, t), rel=1e-5)
    assert m["tyre_load_rms_ratio"] == pytest.approx(M.rms(tyre, t) / ((car.m_b + car.m_w) * g), rel=1e-5)

    road = res.model.road
    if name == "step":
        H = road.height
        assert m["overshoot"] == pytest.approx(M.step_overshoot(zb, H, H), abs=1e-5)
        assert m["settling_time"] == pytest.approx(M.settling_time(t, zb, H, H, start=road.time), abs=1e-3)
        assert m["steady_state_error"] == pytest.approx(zb[-1] - H, abs=1e-7)
        assert abs(m["steady_state_error"]) < 0.02 * H     # settled: the end lies in the band
    else:
        A = M.peak(zb)
        assert m["overshoot"] == pytest.approx(M.rebound_overshoot(zb, 0.0), abs=1e-5)
        assert m["settling_time"] == pytest.approx(M.settling_time(t, zb, 0.0, A, start=road.start), abs=1e-3)
        assert m["steady_state_error"] == pytest.approx(zb[-1], abs=1e-7)
        assert abs(m["steady_state_error"]) < 0.02 * A
    assert 0 < m["overshoot"] < 1
    assert 0 < m["settling_time"] < t[-1] - road.breakpoints[0]


def test_static_offset_of_the_spencer_damper_is_not_motion():
    res = ms.simulate(ms.quarter_car(), ms.load_damper("spencer1997"), ms.flat(), duration=1.0, command=1.5)
    assert res.equilibrium["states"]["z_b"] > 2e-3          # the accumulator lifts the body
    m = res.metrics
    assert m["body_displacement_peak"] < 1e-9
    assert m["suspension_travel_peak"] < 1e-9
    assert abs(m["steady_state_error"]) < 1e-9
    assert math.isnan(m["settling_time"]) and math.isnan(m["overshoot"])   # no disturbance


def test_random_road_has_no_transient_metrics():
    res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.random_road(seed=1), duration=3.0)
    m = res.metrics
    for k in ("settling_time", "overshoot", "steady_state_error"):
        assert math.isnan(m[k])
    for k in set(M.METRIC_UNITS) - {"settling_time", "overshoot", "steady_state_error", "tyre_contact_loss"}:
        assert math.isfinite(m[k]) and m[k] > 0
    assert m["tyre_contact_loss"] == 0.0     # the wheel stays on this road (a fraction, 0 when it never lifts)
    assert M.comfort_class(m["body_acceleration_wk_rms"]) in {b[2] for b in M.COMFORT_BANDS}


def test_non_uniform_grid_warns_and_drops_only_the_weighted_rms():
    t = np.r_[np.arange(0.0, 1.0, 1e-3), np.arange(1.0, 2.0 + 1e-9, 2e-3)]
    # simulate accumulates the metrics as it runs, so it warns, at the caller's line
    with pytest.warns(RuntimeWarning, match="body_acceleration_wk_rms is nan.*uniformly") as during:
        res = ms.simulate(ms.quarter_car(), ms.load_damper("passive"), ms.bump(), t=t)
    assert during[0].filename == __file__
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = M.metrics(res)
    assert any("body_acceleration_wk_rms" in str(w.message) and "uniformly" in str(w.message) for w in caught)
    assert math.isnan(m["body_acceleration_wk_rms"]) and math.isnan(res.metrics["body_acceleration_wk_rms"])
    assert math.isfinite(m["body_acceleration_rms"]) and m["body_displacement_peak"] > 0.01


def test_metric_table():
    assert set(M.METRIC_UNITS) == {
        "body_displacement_peak", "body_velocity_peak", "body_acceleration_peak", "body_acceleration_rms",
        "body_acceleration_wk_rms", "suspension_travel_peak", "suspension_travel_rms", "tyre_load_rms_ratio",
        "settling_time", "overshoot", "steady_state_error", "tyre_contact_loss"}
    assert M.METRIC_UNITS["body_acceleration_wk_rms"] == "m/s^2"
    assert M.METRIC_UNITS["tyre_contact_loss"] == ""
    assert M.METRIC_UNITS["overshoot"] == "" and M.METRIC_UNITS["settling_time"] == "s"
    text = M.describe_metrics()
    for name in M.METRIC_UNITS:
        assert name in text


def test_tyre_load_ratio_uses_overridden_masses():
    import mrsuspension as ms
    from mrsuspension.model.vehicle import GRAVITY

    car, dmp = ms.load_vehicle("thesis"), ms.load_damper("passive")
    res = ms.simulate(car, dmp, ms.bump(), duration=1.0, parameters={"m_b": 500.0})
    assert res.parameters["m_b"] == 500.0
    rms_tyre = np.sqrt(trapezoid(res["tyre_force"] ** 2, res.t) / (res.t[-1] - res.t[0]))
    assert res.metrics["tyre_load_rms_ratio"] == pytest.approx(rms_tyre / ((500.0 + 31.0) * GRAVITY), rel=1e-9)
