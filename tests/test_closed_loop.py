"""Tests of mrsuspension.control.feedback: the sampled-data loop as one graph."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import controller


def _spencer_car_rhs(car, damper):
    """Thesis eq. 3.2 with Spencer's damper, in plain numpy, written from the
    papers (not from the library): the reference's right-hand side and force."""
    c = car.parameters.valuesdict()
    p = damper.parameters.valuesdict()
    eps = damper.smoothing
    eps_z = 1e-6 * (p["A"] / (p["beta"] + p["gamma"])) ** (1.0 / p["n"])

    def parts(y, command):
        zb, vb, zw, vw, z, yy, uf = y
        d, dv = zb - zw, vb - vw
        alpha, c0, c1 = p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf
        ydot = (alpha * z + c0 * dv + p["k0"] * (d - yy)) / (c0 + c1)
        q = dv - ydot
        az = math.sqrt(z * z + eps_z * eps_z)
        zdot = -p["gamma"] * q * math.tanh(q / eps) * az ** (p["n"] - 1) * z - p["beta"] * q * az ** p["n"] + p["A"] * q
        force = c1 * ydot + p["k1"] * (d - p["x0"])
        return d, dv, ydot, zdot, force

    def rhs(t, y, command, road):
        zb, vb, zw, vw, z, yy, uf = y
        d, dv, ydot, zdot, force = parts(y, command)
        zr, vr = road(t)
        f_mr = force + c["c_b"] * dv
        return [vb, (-c["k_b"] * d - f_mr) / c["m_b"], vw,
                (c["k_b"] * d + f_mr + c["k_w"] * (zr - zw) + c["c_w"] * (vr - vw)) / c["m_w"],
                zdot, ydot, -p["eta"] * (uf - command)]
    return rhs, parts


def _modified_skyhook_sfm(vb, vw, f, f_prev, period, c_sky=5000.0, alpha=0.5, v_max=2.25, k=1.0, n=6):
    """Eq. 3.42 (corrected) and eq. 3.39-3.40, written again in plain Python."""
    f_d = c_sky * (alpha * vb + (1 - alpha) * (vb - vw))
    sgn = lambda a: int(a > 0) - int(a < 0)  # noqa: E731
    total = sum(sgn((f_d - (1 + k * j) * f) * f) + 1 for j in range(n))
    v1 = v_max * total / (2 * n)
    rate = (f - f_prev) / period
    return 0.0 if (total == 2 * n and f * rate <= 0) else v1


_STATES = ("z_b", "v_b", "z_w", "v_w", "z", "y", "u_filtered")


def _reference_loop(car, damper, y0, n, period):
    """The independent loop: modified skyhook + SFM over the bump, one tight
    scipy integration per period. Returns the states (7 x n+1) and commands."""
    rhs, parts = _spencer_car_rhs(car, damper)
    h, T = 0.05, 0.5
    road = lambda t: (h * math.sin(math.pi * t / T), h * math.pi / T * math.cos(math.pi * t / T))  # noqa: E731
    y = np.array(y0, dtype=float)
    f_prev = parts(y, 0.0)[4]
    ys, us = [y], []
    for k in range(n):
        f = parts(y, 0.0)[4]
        u = _modified_skyhook_sfm(y[1], y[3], f, f_prev, period)
        f_prev = f
        sol = solve_ivp(rhs, (k * period, (k + 1) * period), y, args=(u, road), method="LSODA",
                        rtol=1e-11, atol=1e-14)
        assert sol.success
        y = sol.y[:, -1]
        ys.append(y)
        us.append(u)
    return np.array(ys).T, us


def _state_errors(res, Y) -> dict:
    """Each state's largest difference from the reference, over its range."""
    return {name: np.max(np.abs(res.states[name] - Y[j])) / max(np.ptp(Y[j]), 1e-12) for j, name in enumerate(_STATES)}


@pytest.fixture(scope="module")
def bump_reference(car, spencer):
    period, n = 1e-3, 150
    res = closed_loop(car, spencer, controller("modified-skyhook", "sfm"), ms.bump(), duration=n * period,
                      integration="adaptive", rtol=1e-10, atol=1e-13)
    Y, us = _reference_loop(car, spencer, [res.states[k][0] for k in _STATES], n, period)
    return res, Y, us


def test_closed_loop_agrees_with_a_python_loop_of_scipy_steps(bump_reference):
    """Modified skyhook + SFM at 1 kHz over the bump, adaptive integration:
    the one-graph loop and an independent loop of single-period scipy
    integrations of the same equations give the same commands and states."""
    res, Y, us = bump_reference
    np.testing.assert_array_equal(res.signals["command"][:-1], us)
    assert len(set(us)) > 3  # the test exercises several SFM levels, not one constant command
    assert max(_state_errors(res, Y).values()) < 1e-6


def test_fixed_step_loop_is_second_order_against_the_reference(car, spencer, bump_reference):
    """The default fixed-step loop (SDIRK2, compiled where a compiler is):
    the same commands as the reference at every sample; at one step per
    period the body's states within 5e-5 of their range (measured 4e-6 and
    2e-5) and every state within 5e-3 (the Bouc-Wen z: 2.1e-3); and, as long
    as no command flips (so over this short window only: over seconds a switching law's
    error is not a smooth function of the step), the error falls as h^2 (ratio 4 from 1 to
    2 substeps; 3 to 5.5 accepted)."""
    ref, Y, us = bump_reference
    c = controller("modified-skyhook", "sfm")
    errors = []
    for substeps in (1, 2):
        res = closed_loop(car, spencer, c, ms.bump(), duration=0.15, substeps=substeps)
        assert res.stats["integration"] == "fixed" and res.stats["substeps"] == substeps
        np.testing.assert_array_equal(res.signals["command"][:-1], us)
        errors.append(_state_errors(res, Y))
    assert errors[0]["z_b"] < 5e-5 and errors[0]["v_b"] < 5e-5, errors[0]
    assert max(errors[0].values()) < 5e-3, errors[0]
    for name in _STATES:
        assert 3.0 < errors[0][name] / errors[1][name] < 5.5, (name, errors)


@pytest.mark.parametrize("name", ["modified-skyhook+sfm", "skyhook+hsf", "groundhook+inverse", "hybrid+sfm",
                                  "skyhook+ideal"])
def test_semi_active_runs_stay_in_range_and_dissipate(car, spencer, name):
    c = controller(*name.split("+"))
    r = closed_loop(car, spencer, c, ms.iso8608("C", 20.0, seed=3), duration=1.0)
    m = r.metrics
    assert m["command_range_violations"] == 0
    assert m["energy_dissipated"] > 0
    if name.endswith("+ideal"):
        assert m["positive_work"] == 0.0  # by construction, at every instant
        assert r.model.damper.model == "ideal-semi-active"
        # its force never opposes dissipation
        assert np.all(r["mr_force"] * r["suspension_velocity"] >= 0)
    else:
        assert 0.0 <= m["command_min"] <= m["command_max"] <= 2.25
        assert m["positive_work"] >= 0


def test_the_thesis_sfm_setting_is_flagged_outside_the_range(car, spencer):
    r = closed_loop(car, spencer, controller("modified-skyhook", "sfm-thesis"), ms.bump(), duration=1.0)
    assert r.metrics["command_max"] == 12.0
    assert r.metrics["command_range_violations"] > 0


def test_energy_quadrature_matches_the_sampled_power(car, spencer):
    """The continuous energy integral agrees with a fine trapezoid of F v at the samples."""
    r = closed_loop(car, spencer, controller("skyhook", "hsf"), ms.bump(), duration=1.0, period=2.5e-4)
    power = r["mr_force"] * r["suspension_velocity"]
    trap = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(r.t)))
    assert r.metrics["energy_dissipated"] == pytest.approx(trap, rel=2e-3)
    assert np.all(np.diff(r["positive_work"]) >= -1e-12)


def test_step_road_jumps_and_delay_holds_commands(car, spencer):
    c = controller("skyhook", "hsf")
    r0 = closed_loop(car, spencer, c, ms.step(), duration=1.0)
    r2 = closed_loop(car, spencer, c, ms.step(), duration=1.0, delay=2)
    assert r0.metrics["body_displacement_peak"] > 0.04  # the step reached the body
    # with a delay the command applied is one computed two samples earlier from another trajectory,
    # so only the start is comparable: the first two samples hold the starting command
    assert np.all(r2["command"][:2] == 0.0)
    assert not np.array_equal(r0["command"], r2["command"])


def test_noise_is_seeded(car, spencer):
    c = controller("skyhook", "sfm")
    kw = dict(duration=0.3, noise={"damper_force": 50.0, "body_velocity": 0.01})
    a = closed_loop(car, spencer, c, ms.bump(), seed=1, **kw)
    b = closed_loop(car, spencer, c, ms.bump(), seed=1, **kw)
    d = closed_loop(car, spencer, c, ms.bump(), seed=2, **kw)
    np.testing.assert_array_equal(a["command"], b["command"])
    assert not np.array_equal(a["command"], d["command"])


def test_bad_arguments_are_refused_before_work(car, spencer):
    c = controller("skyhook", "sfm")
    with pytest.raises(TypeError, match="controller"):
        closed_loop(car, spencer, "skyhook+sfm", ms.bump(), duration=1.0)
    with pytest.raises(ValueError, match="whole number of control periods"):
        closed_loop(car, spencer, c, ms.bump(), duration=1.00005)
    with pytest.raises(ValueError, match="delay"):
        closed_loop(car, spencer, c, ms.bump(), duration=1.0, delay=-1)
    with pytest.raises(ValueError, match="noise"):
        closed_loop(car, spencer, c, ms.bump(), duration=1.0, noise={"tyre_force": 1.0})
    with pytest.raises(ValueError, match="breakpoint"):
        closed_loop(car, spencer, c, ms.bump(), duration=0.999, period=3e-3)
    with pytest.raises(ValueError, match="rtol"):
        closed_loop(car, spencer, c, ms.bump(), duration=1.0, rtol=math.nan)
    with pytest.raises(TypeError, match="damper"):
        closed_loop(car, None, c, ms.bump(), duration=1.0)


def test_active_lqr_is_python_controls_closed_loop_as_the_period_shrinks(car):
    """The ideal active actuator with the LQR law, sampled at 10 kHz, follows
    python-control's continuous closed loop of the linear car over the bump;
    the difference is the zero-order hold's and shrinks in proportion to the
    period."""
    import control

    from mrsuspension.control.laws import direct, lqr_law
    from mrsuspension.control.linear import lqr
    design = lqr(car)
    c = controller(lqr_law(design.K), direct("ideal-active"))
    t = np.linspace(0.0, 1.0, 10001)
    h, T = 0.05, 0.5
    v_road = np.where(t < T, h * math.pi / T * np.cos(math.pi * t / T), 0.0)
    lin = control.forced_response(design.closed_loop(), t, v_road.reshape(1, -1))
    names = list(design.closed_loop().output_labels)
    errors = []
    for period in (1e-4, 5e-4):
        r = closed_loop(car, None, c, ms.bump(), duration=1.0, period=period, rtol=1e-10, atol=1e-13)
        every = int(round(period / 1e-4))
        err = 0.0
        for mine, theirs in (("suspension_deflection", "suspension_deflection"), ("mr_force", "force")):
            y = lin.outputs[names.index(theirs)][::every]
            err = max(err, np.max(np.abs(r[mine] - y)) / np.ptp(y))
        errors.append(err)
    assert errors[0] < 2e-3, errors
    assert 3.0 < errors[1] / errors[0] < 7.0, errors  # first order in the period (ratio 5)


def _replay_mpc(r, m, road=None) -> list:
    """SemiActiveMPC.step at every sample of a closed-loop run, from its
    measured deviations from rest (and, given the road, its preview)."""
    m.reset()
    d0 = r["suspension_deflection"][0]
    t0 = r["z_w"][0] - r["road_displacement"][0]
    got = []
    for k in range(r.t.size - 1):
        q = [r["suspension_deflection"][k] - d0, r["v_b"][k], r["z_w"][k] - r["road_displacement"][k] - t0,
             r["v_w"][k]]
        ahead = road(r.t[k] + 1e-3 * np.arange(m.horizon))[1] if road is not None else None
        got.append(m.step(np.array(q), r["suspension_velocity"][k], road_preview=ahead)[0])
    return got


def test_the_mpc_in_the_loop_graph_is_the_mpcs_own_step(car):
    """mpc+ideal: the QP solved inside the loop's graph gives, at every
    sample, the force SemiActiveMPC.step gives for the same measurements
    and the same warm-start history; the ideal device does no positive work."""
    from mrsuspension.control.laws import direct
    from mrsuspension.control.mpc import mpc, mpc_law
    m = mpc(car)
    r = closed_loop(car, None, controller(mpc_law(m), direct()), ms.iso8608("C", 20.0, seed=1), duration=0.2)
    got = _replay_mpc(r, m)
    assert np.ptp(got) > 50.0  # the MPC is doing something
    np.testing.assert_allclose(r["desired_force"][:-1], got, rtol=0, atol=1e-8)
    assert r.metrics["positive_work"] == 0.0


def test_python_controls_mpc_in_the_loop_agrees_with_the_casadi_mpc(car):
    """mpc-control+ideal against mpc+ideal over 150 samples of ISO C: the
    python-control MPC called once per sample inside the loop gives the
    same forces as the CasADi MPC's QP to within SLSQP's accuracy (5 N or
    2 %; 0.2 N measured per step in benchmarks/mpc.py), on the same run."""
    from mrsuspension.control.laws import direct
    from mrsuspension.control.mpc import mpc, mpc_control, mpc_control_law, mpc_law
    road = ms.iso8608("C", 20.0, seed=1)
    fast = closed_loop(car, None, controller(mpc_law(mpc(car)), direct()), road, duration=0.15)
    slow = closed_loop(car, None, controller(mpc_control_law(mpc_control(car)), direct()), road, duration=0.15)
    f_fast, f_slow = fast["desired_force"][:-1], slow["desired_force"][:-1]
    assert np.ptp(f_fast) > 20.0
    np.testing.assert_allclose(f_slow, f_fast, rtol=0.02, atol=5.0)


def test_the_mpc_with_road_preview_sees_the_road_ahead(car):
    """mpc_law(preview=True) in the loop: at every sample the force is
    SemiActiveMPC.step's with road_preview = the road velocity at this and
    the next N - 1 samples; and knowing the road lowers the tyre load
    variation on ISO C (it is what the MPC's cost weighs most)."""
    from mrsuspension.control.laws import direct
    from mrsuspension.control.mpc import mpc, mpc_law
    road = ms.iso8608("C", 20.0, seed=1)
    m = mpc(car)
    r = closed_loop(car, None, controller(mpc_law(m, preview=True), direct()), road, duration=0.2)
    got = _replay_mpc(r, m, road)
    np.testing.assert_allclose(r["desired_force"][:-1], got, rtol=0, atol=1e-6)
    blind = closed_loop(car, None, controller(mpc_law(mpc(car)), direct()), road, duration=2.0)
    seeing = closed_loop(car, None, controller(mpc_law(mpc(car), preview=True), direct()), road, duration=2.0)
    assert seeing.metrics["tyre_load_rms_ratio"] < blind.metrics["tyre_load_rms_ratio"]


def test_damping_energy_adds_the_cars_parallel_damping(car, spencer):
    """damping_energy counts all the suspension's damping: on the passive car
    it is the damper's energy_dissipated; with the MR damper it exceeds the
    device's by the work of the car's C_b, the integral of C_b v^2 (checked
    against the trapezoid of the sampled v to 1 %)."""
    from mrsuspension.control.registry import controller_by_name
    road = ms.iso8608("C", 20.0, seed=2)
    held, passive_damper = controller_by_name("passive", car, spencer)
    p = closed_loop(car, passive_damper, held, road, duration=1.0)
    assert p.metrics["damping_energy"] == pytest.approx(p.metrics["energy_dissipated"], rel=1e-12)
    r = closed_loop(car, spencer, controller("skyhook", "sfm"), road, duration=1.0)
    c_b = car.parameters["c_b"].value
    v = r["suspension_velocity"]
    parallel = float(np.sum(0.5 * (v[1:] ** 2 + v[:-1] ** 2) * np.diff(r.t))) * c_b
    extra = r.metrics["damping_energy"] - r.metrics["energy_dissipated"]
    assert extra == pytest.approx(parallel, rel=0.01)
    assert extra > 0.2 * r.metrics["damping_energy"]  # C_b's share is not negligible: the test can tell


@pytest.mark.parametrize("integration", ["fixed", "adaptive"])
def test_a_delay_of_one_sample_holds_each_command_one_period(car, spencer, integration):
    """delay=1: the command applied over period k is the one computed at k - 1."""
    c = controller("skyhook", "sfm")
    road = ms.iso8608("C", 20.0, seed=1)
    r0 = closed_loop(car, spencer, c, road, duration=0.2, integration=integration)
    r1 = closed_loop(car, spencer, c, road, duration=0.2, delay=1, integration=integration)
    assert r1["command"][0] == 0.0  # the command held before the run
    assert np.ptp(r1["command"]) > 0 and not np.array_equal(r0["command"], r1["command"])


@pytest.mark.parametrize("integration", ["fixed", "adaptive"])
def test_a_breakpoint_not_bit_equal_to_a_sample_time_still_switches_the_road(car, spencer, integration):
    """0.7 s is not 700 * 1e-3 in floating point: the step at 0.7 s still
    happens (the body ends near the new road height) and a bump ending at
    0.8 s ends there (the road never goes negative)."""
    c = controller("skyhook", "sfm")
    r = closed_loop(car, spencer, c, ms.step(time=0.7), duration=1.5, integration=integration)
    assert r["road_displacement"][-1] == pytest.approx(0.05)
    assert r["z_b"][-1] - r["z_b"][0] > 0.04
    b = closed_loop(car, spencer, c, ms.bump(start=0.1, duration=0.7), duration=1.5, integration=integration)
    assert b["road_displacement"].min() > -1e-12


def test_a_sampled_road_runs_in_the_fixed_loop(car, spencer):
    """A road the user sampled (roads.sampled) is read by its own numbers:
    the fixed loop agrees with the adaptive one on it."""
    road = ms.roads.sampled(ms.iso8608("C", 20.0, seed=1))
    c = controller("skyhook", "sfm")
    f = closed_loop(car, spencer, c, road, duration=0.5)
    a = closed_loop(car, spencer, c, road, duration=0.5, integration="adaptive")
    assert f.metrics["body_acceleration_rms"] == pytest.approx(a.metrics["body_acceleration_rms"], rel=2e-3)


def test_a_samples_noise_does_not_depend_on_the_run_length(car, spencer):
    """The same seed gives each sample the same noise whether the run is
    1.0 s or 1.1 s long (the blocks it is cut into differ): the runs agree
    over their common samples (the states to rounding: the road's values at
    a time depend in the last bit on where the block that samples it starts)."""
    c = controller("modified-skyhook", "sfm")
    noise = {"body_velocity": 0.01, "damper_force": 20.0}
    road = ms.iso8608("C", 20.0, seed=1)
    a = closed_loop(car, spencer, c, road, duration=1.0, noise=noise, seed=3)
    b = closed_loop(car, spencer, c, road, duration=1.1, noise=noise, seed=3)
    np.testing.assert_array_equal(a["command"][:-1], b["command"][:1000])
    np.testing.assert_allclose(a["z_b"], b["z_b"][:1001], rtol=1e-12, atol=0)


# -- the default fixed step's accuracy, per default controller ----------------------------------

#: What the README and the module state the default fixed step (one implicit step per 1 ms
#: period) meets against the adaptive loop at tight tolerances, for every controller compare
#: runs by default: the largest relative error of the RMS ride metrics and the energies, of
#: the peaks, and the car's states' largest difference over their range. A semi-active
#: controller switches (HSF and SFM between command levels, the ideal device and clipped LQR
#: at the dissipative set's edge, the inverse at the command range's ends): a state error
#: flips a switch now and then where the reference does not, so it gets the wider bound; the
#: rows without a switch (passive, a constant command, active LQR) follow the reference to
#: second order.
SWITCHING_ACCURACY = {"rms": 5e-3, "energy": 5e-3, "peaks": 1e-2, "car_states": 5e-2}
SMOOTH_ACCURACY = {"rms": 1e-3, "energy": 1e-3, "peaks": 1e-3, "car_states": 2e-3}
#: substeps=8, stated for the switching laws.
EIGHT_SUBSTEPS_ACCURACY = {"rms": 2e-4, "energy": 2e-4, "peaks": 5e-4}
#: compare's rows without a switch.
_SMOOTH_ROWS = ("passive", "mr-constant", "active-lqr")

_RMS = ("body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio")
_ENERGIES = ("damping_energy", "energy_dissipated")
_PEAKS = ("body_acceleration_peak", "suspension_travel_peak", "body_displacement_peak", "body_velocity_peak")
_CAR = ("z_b", "v_b", "z_w", "v_w")


def _accuracy(r, ref) -> dict:
    """Largest relative errors of ``r`` against ``ref`` by kind of quantity."""
    def worst(keys):
        return max(abs(r.metrics[k] / ref.metrics[k] - 1) for k in keys)
    return {"rms": worst(_RMS), "energy": worst(_ENERGIES), "peaks": worst(_PEAKS),
            "car_states": max(np.max(np.abs(r[k] - ref[k])) / np.ptp(ref[k]) for k in _CAR)}


def _switching(name: str) -> bool:
    return name not in _SMOOTH_ROWS


@pytest.fixture(scope="module")
def default_scenario():
    return ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")


_ACCURACY_ROADS = {"iso-C": (lambda: ms.iso8608("C", 20.0, seed=1), 2.0), "bump": (ms.bump, 2.0)}
_REFERENCES: dict = {}


def _reference_and_default(car, damper, name, road_name, substeps=1):
    """The adaptive loop at rtol 1e-9 (100 times tighter moves the metrics by 1e-6 relative,
    measured) and the fixed step, over 2 s of the road, kept across the tests of a module."""
    from mrsuspension.control.registry import controller_by_name
    make_road, duration = _ACCURACY_ROADS[road_name]
    c, plant = controller_by_name(name, car, damper)
    key = (name, road_name)
    if key not in _REFERENCES:
        _REFERENCES[key] = closed_loop(car, plant, c, make_road(), duration=duration, integration="adaptive",
                                       rtol=1e-9, atol=1e-12)
    return _REFERENCES[key], closed_loop(car, plant, c, make_road(), duration=duration, substeps=substeps)


@pytest.mark.parametrize("road_name", list(_ACCURACY_ROADS))
@pytest.mark.parametrize("name", __import__("mrsuspension.control.registry", fromlist=["x"]).DEFAULT_CONTROLLERS)
def test_the_default_fixed_step_meets_the_stated_accuracy(default_scenario, name, road_name):
    """Each default controller of compare, on the default car and damper, over 2 s of ISO C
    (20 m/s, seed 1) and of the bump: the default fixed step against the tight adaptive loop
    is within the accuracy the README states (measured at most, over these runs and 10 s of
    ISO C, 5 s of the bump, both settings: RMS 0.29 %, peaks 0.60 %, car states 2.6e-2 for
    the switching rows; RMS and energies 0.07 %, peaks 0.06 %, car states 1.2e-3 for the
    others)."""
    car, damper = default_scenario
    ref, r = _reference_and_default(car, damper, name, road_name)
    assert r.stats["integration"] == "fixed" and r.stats["substeps"] == 1
    bound = SWITCHING_ACCURACY if _switching(name) else SMOOTH_ACCURACY
    got = _accuracy(r, ref)
    assert all(got[k] <= bound[k] for k in bound), (name, road_name, got)
    assert got["rms"] > 0  # two different integrations, not the reference compared with itself
    if name.endswith(("+hsf", "+sfm")):  # their commands equal the exact run's at 93 % of the samples or more
        lo, hi = damper.command.min, damper.command.max
        same = np.abs(r["command"] - ref["command"]) <= 1e-9 * (hi - lo)
        assert same.mean() >= 0.93, (name, road_name, same.mean())


@pytest.mark.parametrize("name", ["groundhook+hsf", "modified-skyhook+sfm"])
def test_eight_substeps_bring_a_switching_law_to_the_stated_accuracy(default_scenario, name):
    """substeps=8, where the README says a switching law's result is checked: within 0.02 %
    on the RMS metrics and 0.05 % on the peaks over 2 s of ISO C (measured 0.0003 % and
    0.0001 % for groundhook+hsf, whose default step is 0.04 % and 0.04 % off here)."""
    car, damper = default_scenario
    ref, r = _reference_and_default(car, damper, name, "iso-C", substeps=8)
    got = _accuracy(r, ref)
    assert all(got[k] <= EIGHT_SUBSTEPS_ACCURACY[k] for k in EIGHT_SUBSTEPS_ACCURACY), (name, got)


def test_a_constant_command_converges_at_second_order(default_scenario):
    """mr-constant over 2 s of ISO C: no command to flip, so the error of every metric and
    state falls as h^2: substeps=2 quarters it (ratios 3-5 accepted; the RMS metrics and car
    states measured 3.9-4.1)."""
    car, damper = default_scenario
    ref, one = _reference_and_default(car, damper, "mr-constant", "iso-C")
    _, two = _reference_and_default(car, damper, "mr-constant", "iso-C", substeps=2)
    a, b = _accuracy(one, ref), _accuracy(two, ref)
    for k in ("rms", "car_states"):
        assert 3.0 < a[k] / b[k] < 5.0, (k, a, b)


def test_the_mpc_acts_beyond_the_lqr_gain_but_sfm_hides_it(default_scenario):
    """mpc+sfm on the default car over 1 s of ISO C: where no bound binds over its horizon,
    the MPC's first move is the discrete LQR's -K_d q (its terminal cost is that LQR's
    cost-to-go); elsewhere it is not the clipped LQR force (more than 1 N from sat(-K_d q) at
    about 12 % of the samples, measured over 10 s). SFM then maps both forces to the same
    command at most samples (about 95 %): why lqr+sfm and mpc+sfm nearly agree."""
    from mrsuspension.control.registry import controller_by_name
    from mrsuspension.control.mpc import mpc
    car, damper = default_scenario
    c, plant = controller_by_name("mpc+sfm", car, damper)
    r = closed_loop(car, plant, c, ms.iso8608("C", 20.0, seed=1), duration=1.0)
    m = mpc(car)
    d0, t0 = r["suspension_deflection"][0], r["z_w"][0] - r["road_displacement"][0]
    q = np.vstack([r["suspension_deflection"] - d0, r["v_b"], r["z_w"] - r["road_displacement"] - t0,
                   r["v_w"]])[:, :-1]
    v, f_d = r["suspension_velocity"][:-1], r["desired_force"][:-1]
    unconstrained = -m.model.K.ravel() @ q
    sat = np.where(v >= 0, np.clip(unconstrained, 0, m.force_max), np.clip(unconstrained, -m.force_max, 0))
    away = np.abs(f_d - sat) > 1.0
    assert 0.03 < away.mean() < 0.5, away.mean()
    assert np.mean(np.abs(f_d - unconstrained) < 1e-3) > 0.2  # the discrete LQR where nothing binds
    f = r["mr_force"][:-1]
    f_prev = np.r_[f[0], f[:-1]]

    def sfm(force):
        total = sum(np.sign((force - (1 + j) * f) * f) + 1 for j in range(6))
        return np.where((total >= 11.5) & (f * (f - f_prev) <= 0), 0.0, 2.25 * total / 12)
    np.testing.assert_array_equal(sfm(f_d), r["command"][:-1])  # the replayed SFM is the loop's
    k_clip = -m.design.K.ravel() @ q
    same = np.mean(sfm(f_d) == sfm(np.where(k_clip * v >= 0, k_clip, 0.0)))
    assert same > 0.9, same


@pytest.mark.parametrize("name", ["groundhook+hsf", "skyhook+ideal", "modified-skyhook+inverse"])
def test_the_tight_reference_is_the_independent_scipy_loop(default_scenario, name):
    """The accuracy tests' reference, the adaptive loop at rtol 1e-9, on the default setting
    (the MR damper in place of c_b) over 0.1 s of ISO C: the scipy loop of tests/reference.py,
    written from the equations, gives the same commands (the continuous ones to 1e-4 of
    their range) and states within 1e-5 of their range (9e-7 measured over 1 s)."""
    from reference import closed_loop_scipy

    from mrsuspension.control.registry import controller_by_name
    car, damper = default_scenario
    road = ms.iso8608("C", 20.0, seed=1)
    c, plant = controller_by_name(name, car, damper)
    ref = closed_loop(car, plant, c, road, duration=0.1, integration="adaptive", rtol=1e-9, atol=1e-12)
    names = [k for k in _STATES if k in ref.states]
    Y, us = closed_loop_scipy(car, damper, name, road, 0.1, [ref[k][0] for k in names])
    u = ref["command"][:-1]
    assert np.ptp(u) > 0
    np.testing.assert_allclose(u, us, rtol=0, atol=1e-4 * np.ptp(u))
    for j, k in enumerate(names):
        if np.ptp(Y[j]) > 0:
            assert np.max(np.abs(ref[k] - Y[j])) < 1e-5 * np.ptp(Y[j]), k


def test_solver_options_reach_the_adaptive_integrator_and_bad_ones_are_refused(car, spencer):
    """IDAS options pass through (as simulate's solver_options): a lower
    maximum order changes the steps IDAS takes (the result is not the same
    to the bit) but not the result beyond its global error (order 2 at
    rtol 1e-8: 3e-6 of the range of z_b, measured, where the Bouc-Wen state
    turns); an unknown option is refused, naming it."""
    c = ms.controller("mr-constant", car=car)
    kw = dict(duration=0.2, integration="adaptive", rtol=1e-8, atol=1e-11)
    a = closed_loop(car, spencer, c, ms.bump(), **kw)
    b = closed_loop(car, spencer, c, ms.bump(), solver_options={"max_order": 2}, **kw)
    assert not np.array_equal(b["z_b"], a["z_b"])
    np.testing.assert_allclose(b["z_b"], a["z_b"], rtol=0, atol=1e-5 * np.ptp(a["z_b"]))
    with pytest.raises(ValueError, match="no_such_option"):
        closed_loop(car, spencer, c, ms.bump(), solver_options={"no_such_option": 1}, **kw)


def test_both_loops_clip_to_the_range_they_read_from_the_models_damper(car, spencer):
    """The command range reaches the loops once, in the model's damper: each
    loop's law clips to :func:`command_range` of it (an ideal device's too);
    a range handed besides must be the same, or is refused naming it."""
    from mrsuspension.control.feedback import AdaptiveLoop, FixedLoop, command_range
    from mrsuspension.model.vehicle import QuarterCarModel
    model = QuarterCarModel(car, spencer)
    c = ms.controller("skyhook+sfm")
    assert command_range(spencer.command) == (spencer.command.min, spencer.command.max)
    fixed = FixedLoop(model, ms.bump(), c, 1e-3, 1)
    slow = AdaptiveLoop(model, ms.bump(), c, 1e-3, 1e-6, 1e-9, 200_000)
    assert (fixed.lo, fixed.hi) == (slow.lo, slow.hi) == command_range(spencer.command)
    assert FixedLoop(model, ms.bump(), c, 1e-3, 1, fixed.lo, fixed.hi, 0).hi == fixed.hi
    with pytest.raises(ValueError, match="hi = 9.0"):
        FixedLoop(model, ms.bump(), c, 1e-3, 1, fixed.lo, 9.0, 0)
    with pytest.raises(ValueError, match="lo = -1.0"):
        AdaptiveLoop(model, ms.bump(), c, 1e-3, 1e-6, 1e-9, 200_000, -1.0, fixed.hi, 0)
    ci = ms.controller("skyhook+ideal")
    from mrsuspension.dampers import damper as make_damper
    device = make_damper(ci.plant)
    on_ideal = FixedLoop(QuarterCarModel(car, device), ms.bump(), ci, 1e-3, 1)
    assert (on_ideal.lo, on_ideal.hi) == command_range(device.command) != (fixed.lo, fixed.hi)
    r = closed_loop(car, spencer, c, ms.bump(), duration=0.6)
    assert fixed.lo <= r.metrics["command_min"] and r.metrics["command_max"] <= fixed.hi
    assert r.metrics["command_max"] == fixed.hi  # the bump drives sfm to the top of the range
