"""Tests of mrsuspension.control.nmpc: the nonlinear MPC on the damper model.

References independent of the NMPC's own code: the closed loop's step
(``integrate.fixed_step``) for its prediction, central finite differences
for its sensitivities, the linear MPC (exact zero-order-hold sampling, its
own condensing) for its plan on a damper that makes the car linear, and
Ipopt on the stage equations for the converged plan.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.comparison import compare
from mrsuspension.control.registry import controller_by_name
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.mpc import mpc
from mrsuspension.control.nmpc import NMPCController, nmpc, nmpc_controller
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.simulation.stepper import fixed_step
from mrsuspension.roads import SumOfSines

F_MAX = 1600.0  # N, the linear MPC's default and the frictionless Bingham's top force
#: nmpc's commands over 1 s of ms.iso8608("C", 20.0, seed=1) on the default car and damper, recorded
#: before the road preview was added (compiled with the system's C compiler, x86-64, -O2)
FLAT_COMMANDS = Path(__file__).parent / "data" / "nmpc_commands_iso_c_seed1_1s.npy"


@pytest.fixture(scope="module")
def car():
    return ms.load_vehicle("passenger-car")


@pytest.fixture(scope="module")
def spencer():
    return ms.load_damper("spencer1997-passenger-car")


@pytest.fixture(scope="module")
def ctrl(car, spencer):
    return nmpc(car, spencer)


@pytest.fixture(scope="module")
def ahead_ctrl(car, spencer):
    return nmpc(car, spencer, preview=True)


def _linear_damper():
    """Bingham without friction at zero command and no dashpot: ``F = fc_b u sign(v)``,
    so the car is the linear MPC's, with the force set by the command."""
    return ms.damper("bingham", {"c0": 0.0, "fc": 0.0, "fc_b": F_MAX / 2.25, "f0": 0.0},
                     command=CommandSpec("voltage", 0.0, 2.25))


def _states(ctrl, n, seed):
    rng = np.random.default_rng(seed)
    x = np.tile(ctrl.x_rest, (n, 1))
    x[:, :4] += rng.normal(size=(n, 4)) * [0.01, 0.3, 0.01, 0.5]
    return x


@pytest.mark.parametrize("preview", [False, True])
def test_prediction_is_the_loops_step_and_its_derivative(ctrl, ahead_ctrl, car, spencer, preview):
    """The shooting interval is integrate.fixed_step on the same DAE, with the
    road held (flat) or its height and velocity at each stage (preview); its
    sensitivities match central differences."""
    c = ahead_ctrl if preview else ctrl
    dae = ms.QuarterCarModel(car, spencer).dae
    ref = fixed_step(dae, c.period, 1)
    p = np.asarray(dae.parameter_vector(None), dtype=float)
    interval = c._interval()
    for k, x in enumerate(_states(c, 6, seed=3)):
        u, zr = 0.4 * k % 2.25, 0.003 * k
        # the stages' road: a flat NMPC ignores a road velocity, so it is given none
        R = np.array([[zr, zr + 0.002], [0.3 - 0.1 * k, 0.25]]) if preview else np.array([[zr, zr], [0.0, 0.0]])
        U = np.vstack([[u, u], R])  # rows: the DAE's inputs command, road_displacement, road_velocity
        x_ref = np.asarray(ref(x, p, 0.0, U)[0]).ravel()
        x_end, A, B, *_ = (np.asarray(v) for v in interval(x, u, R))
        scale = np.maximum(np.abs(x_ref), 1e-6)
        assert np.max(np.abs(x_end.ravel() - x_ref) / scale) < 1e-10
        h = 1e-7
        fd_B = (np.asarray(interval(x, u + h, R)[0]) - np.asarray(interval(x, u - h, R)[0])).ravel() / (2 * h)
        np.testing.assert_allclose(B.ravel(), fd_B, rtol=1e-4, atol=1e-6 * np.abs(fd_B).max())
        for j in (1, 3):  # the velocities: the damper's fast states react most
            e = np.zeros(c.nx)
            e[j] = 1e-6
            fd = (np.asarray(interval(x + e, u, R)[0]) - np.asarray(interval(x - e, u, R)[0])).ravel() / 2e-6
            np.testing.assert_allclose(A[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    if preview:  # the road's velocity reaches the prediction (through the tyre's damping)
        x = c.x_rest
        R = np.array([[0.0, 0.0], [0.0, 0.0]])
        moved = np.asarray(interval(x, 0.0, R + [[0, 0], [0.5, 0.5]])[0]) - np.asarray(interval(x, 0.0, R)[0])
        assert abs(moved[c.state_names.index("v_w")]) > 1e-4


def test_plan_on_a_linear_damper_equals_the_linear_mpc(car):
    """Bingham without friction: the NMPC's planned forces are the linear
    MPC's semi-active plan, up to the step's discretisation, which falls
    at second order in the step."""
    lin = mpc(car, horizon=20, force_max=F_MAX)
    dm = lin.model
    rng = np.random.default_rng(1)
    cases = []
    while len(cases) < 5:
        q = np.array([0.02, 0.5, 0.004, 0.5]) * rng.normal(size=4)
        lin.reset()
        _, info = lin.step(q, q[1] - q[3])
        F = info["forces"]
        # only states whose planned relative velocity keeps its sign (with margin) over the horizon:
        # there the linear MPC's fixed-sign bound is the damper's own, and the problems are the same
        qq, vs = q.copy(), []
        for k in range(20):
            vs.append(qq[1] - qq[3])
            qq = dm.A @ qq + dm.B @ np.array([F[k], 0.0])
        interior = np.sum((np.abs(F) > 1.0) & (np.abs(F) < F_MAX - 1.0))
        if np.all(np.array(vs) * np.sign(vs[0]) > 0.02) and interior >= 10:
            cases.append((q, F))
    errors = []
    for ns in (1, 4):
        c = nmpc(car, _linear_damper(), substeps=ns)
        worst = 0.0
        for q, F in cases:
            x = c.x_rest + np.array([q[0] + q[2], q[1], q[2], q[3]])
            c.reset()
            _, info = c.step(x, 0.0)  # one Gauss-Newton step is exact on a linear-quadratic problem
            planned = info["plan"] * (F_MAX / 2.25) * np.sign(q[1] - q[3])
            worst = max(worst, np.max(np.abs(planned - F)))
        errors.append(worst)
    # measured: 0.18 N at one step per period, 0.012 N at four (forces of a few hundred N)
    assert errors[0] < 0.5, errors
    assert errors[1] < errors[0] / 10, errors


@pytest.mark.parametrize("preview", [False, True])
def test_rti_tracks_the_converged_nmpc_on_a_smooth_road(ctrl, ahead_ctrl, car, spencer, preview):
    c = ahead_ctrl if preview else ctrl
    road = SumOfSines((0.02, 0.01), (2 * math.pi * 1.2, 2 * math.pi * 3.1), (0.0, 1.0))
    r = closed_loop(car, spencer, nmpc_controller(c), road, duration=1.0)
    assert r.stats["adaptive_periods"] == 0
    names = c.state_names
    # the RTI's own plans along the run (the standalone step is the loop's node: same commands; with
    # preview, from the road ahead evaluated here, so the loop handed it the same road at the same times)
    c.reset()
    plans = []
    ahead = [c.road_ahead(road, r.t[k]) if preview else None for k in range(1000)]
    for k in range(1000):
        x = np.array([r.states[n][k] for n in names])
        u, info = c.step(x, r["road_displacement"][k], ahead=ahead[k])
        plans.append(info["plan"])
        assert abs(u - r["command"][k]) < 1e-5
    close, gaps = 0, []
    checked = range(300, 1000, 35)
    for k in checked:
        x = np.array([r.states[n][k] for n in names])
        zr = r["road_displacement"][k]
        best, info = c.solve(x, zr, ahead=ahead[k])
        gaps.append(c.plan_cost(x, zr, plans[k], ahead=ahead[k]) / info["cost"] - 1.0)
        close += abs(best[0] - r["command"][k]) <= 0.02 * 2.25
    # measured without preview: the RTI's plan within 2.8 % of the optimal cost at every checked
    # sample, its command within 2 % of the range at 16 of 20 (it lags where the optimum leaves a
    # bound); with preview: within 0.11 % of the optimal cost, its command within 2 % at 19 of 20
    # (a road known ahead is a smaller change between samples than a road that jumps from flat)
    assert min(gaps) > -1e-6, gaps  # Ipopt's optimum is no worse than the RTI's plan
    assert max(gaps) < 0.05, gaps
    assert close >= 0.7 * len(checked), close


@pytest.mark.parametrize("preview", [False, True])
def test_command_range_and_dissipation_in_the_loop(ctrl, ahead_ctrl, car, spencer, preview):
    c = ahead_ctrl if preview else ctrl
    r = closed_loop(car, spencer, nmpc_controller(c), ms.iso8608("C", 20.0, seed=2), duration=1.0)
    u = r["command"]
    assert r.metrics["command_range_violations"] == 0
    assert np.all(u >= 0.0) and np.all(u <= 2.25)
    assert u.max() - u.min() > 2.0  # it uses the range
    assert r.stats["adaptive_periods"] == 0
    # the MR damper only takes energy out: the work it returns is a tiny share of what it absorbs
    assert r.metrics["energy_dissipated"] > 0
    assert r.metrics["positive_work"] < 1e-3 * r.metrics["energy_dissipated"]
    F, v = r["mr_force"], r["suspension_velocity"]
    moving = np.abs(v) > 0.02  # away from the reversals, where the hysteresis lags
    assert np.mean(F[moving] * v[moving] >= 0) > 0.99


@pytest.mark.parametrize("preset", ["sine-tests-modified-bouc-wen-shear-thinning", "sine-tests-lugre"])
def test_the_nmpc_plans_on_a_fitted_preset_in_amperes(car, preset):
    """Fit, then control: the NMPC built on a damper fitted to the measured
    sine tests (commanded in amperes, 0-1 A; Bouc-Wen with shear thinning, 7
    states with the car's, and LuGre, 5) plans on that model's own states,
    keeps to its range and uses it, and the damper stays dissipative. The
    other tests use Spencer's model alone, so a plan hard-wired to its
    states or its 0-2.25 V would pass them."""
    fitted = ms.load_damper(preset)
    assert fitted.command.unit == "A" and (fitted.command.min, fitted.command.max) == (0.0, 1.0)
    ctrl = nmpc(car, fitted)
    assert ctrl.nx == len(ms.QuarterCarModel(car, fitted).dae.state_names)
    r = closed_loop(car, fitted, nmpc_controller(ctrl), ms.iso8608("C", 20.0, seed=2), duration=1.0)
    u = r["command"]
    assert r.metrics["command_range_violations"] == 0 and r.stats["adaptive_periods"] == 0
    assert u.min() >= 0.0 and u.max() <= 1.0
    # measured: both reach 0 and 1 A, with over a hundred distinct commands in between
    assert u.max() - u.min() > 0.9 and len(np.unique(np.round(u, 3))) > 20
    assert r.metrics["energy_dissipated"] > 0
    assert r.metrics["positive_work"] < 1e-2 * r.metrics["energy_dissipated"]


def test_flat_nmpc_commands_are_unchanged(ctrl, car, spencer):
    """nmpc (no preview) gives, to the last bit, the commands it gave before the preview existed."""
    ref = np.load(FLAT_COMMANDS)
    r = closed_loop(car, spencer, nmpc_controller(ctrl), ms.iso8608("C", 20.0, seed=1), duration=1.0)
    u = np.asarray(r["command"])
    assert u.shape == ref.shape
    moved = np.nonzero(u != ref)[0]
    assert moved.size == 0, (moved[:5], (u - ref)[moved[:5]])


def test_preview_prediction_is_the_plants_road(ctrl, ahead_ctrl, car, spencer):
    """With the road ahead, the plan's next-sample damper force is the plant's wherever the plan did
    not move (the same step on the same road, at the same times); without, the held road misses."""
    road = ms.iso8608("C", 20.0, seed=4)
    err = {}
    for c in (ctrl, ahead_ctrl):
        r = closed_loop(car, spencer, nmpc_controller(c), road, duration=0.5)
        err[c.preview] = np.abs(np.asarray(r["desired_force"])[:-1] - np.asarray(r["mr_force"])[1:])
    # measured (seed 1, 1.5 s): median 4e-13 N with preview, 0.95 N without (forces of 1-2 kN)
    assert np.median(err[True]) < 1e-8, np.median(err[True])
    assert np.median(err[False]) > 1e-2, np.median(err[False])


def test_preview_plans_for_a_bump_before_it_arrives(ctrl, ahead_ctrl, car, spencer):
    """A bump at 0.3 s: the preview plan is nmpc's until the horizon reaches the bump and departs from
    it within a horizon before the bump; over the bump, a lower ride cost and no worse comfort."""
    road = ms.bump(0.05, 0.1, start=0.3)  # 5 cm over 2 m at 20 m/s
    N, T = ahead_ctrl.horizon, ahead_ctrl.period
    x = ahead_ctrl.x_rest.copy()
    x[ahead_ctrl.state_names.index("v_b")] = -0.2  # the body moving down as the bump comes
    plans = {}
    for label, t in (("beyond", 0.3 - N * T - 0.01), ("within", 0.3 - 0.01)):
        ahead_ctrl.reset()
        plans[label] = ahead_ctrl.step(x, ahead=ahead_ctrl.road_ahead(road, t))[1]["plan"]
    ctrl.reset()
    flat = ctrl.step(x, 0.0)[1]["plan"]
    # measured: equal to 1e-12 V beyond the horizon; within it, 0.5 V then 0.05-1 V against 2.25 V
    # then 1.3-0.9 V: the preview softens the damper before the bump pushes the wheel up
    np.testing.assert_allclose(plans["beyond"], flat, rtol=0, atol=1e-9)
    assert np.max(np.abs(plans["within"] - flat)) > 0.5 * 2.25, plans["within"]
    assert plans["within"][0] < flat[0] - 1.0
    runs = {c.preview: closed_loop(car, spencer, nmpc_controller(c), road, duration=1.5) for c in (ctrl, ahead_ctrl)}
    u0, u1 = (np.asarray(runs[p]["command"]) for p in (False, True))
    k0 = 300  # the bump's first sample
    # in the loop the car is at rest until the bump, and both stay at the lowest command: the same
    # commands to the last bit until the horizon's last stage (t + N T) reaches the bump (measured: the
    # first difference at sample 281, of 1e-10 V: at rest the optimum stays on the bound)
    assert np.array_equal(u0[:k0 - N], u1[:k0 - N])
    for r in runs.values():
        assert r.metrics["command_range_violations"] == 0 and r.stats["adaptive_periods"] == 0
        assert np.all((r["command"] >= 0.0) & (r["command"] <= 2.25))
    # the ride cost the NMPC minimises (weighted body acceleration, travel, tyre deflection and
    # force), from the plant's signals over the run
    d = ahead_ctrl.design
    w, rest = d.weights, ahead_ctrl.rest

    def ride_cost(r):
        y = (w["body_acceleration"] * (r["body_acceleration"] - rest["body_acceleration"]) ** 2
             + w["suspension_deflection"] * (r["suspension_deflection"] - rest["suspension_deflection"]) ** 2
             + w["tyre_deflection"] * (r.states["z_w"] - r["road_displacement"] - rest["tyre_deflection"]) ** 2
             + d.force_weight * (r["mr_force"] - rest["mr_force"]) ** 2)
        return float(np.sum(y[:-1]) * ahead_ctrl.period)
    m0, m1 = runs[False].metrics, runs[True].metrics
    # measured: ride cost -4.8 %, Wk-weighted acceleration -1.9 %, dynamic tyre load -5.0 %, peak
    # travel -0.1 %; RMS travel +4.6 % (the cost weighs the tyre deflection 25 times the travel)
    assert ride_cost(runs[True]) < 0.98 * ride_cost(runs[False])
    assert m1["body_acceleration_wk_rms"] < m0["body_acceleration_wk_rms"]
    assert m1["suspension_travel_peak"] <= 1.005 * m0["suspension_travel_peak"]
    assert m1["tyre_load_rms_ratio"] < m0["tyre_load_rms_ratio"]


def test_ekf_tracks_the_plants_states(ctrl, car, spencer):
    """The NMPC's extended Kalman filter, fed what a car measures from a run of
    another controller, follows that run's states and road height."""
    from mrsuspension.control.laws import controller
    from mrsuspension.control.nmpc import EKF_MEASUREMENTS, nmpc_ekf
    r = closed_loop(car, spencer, controller("skyhook", "sfm"), ms.iso8608("C", 20.0, seed=3), duration=1.0)
    needs = tuple(EKF_MEASUREMENTS)
    ekf = nmpc_ekf(ctrl)  # these measurements, in this order
    source = {"body_velocity": "v_b", "wheel_velocity": "v_w", "body_acceleration": "body_acceleration",
              "suspension_deflection": "suspension_deflection", "damper_force": "mr_force"}
    X = np.array([r.states[n] for n in ctrl.state_names])
    zr, u = r["road_displacement"], r["command"]
    rng = np.random.default_rng(0)
    sigma = np.array([EKF_MEASUREMENTS[n] for n in needs])
    names = [*ctrl.state_names, "z_r"]
    scale = np.r_[X.std(axis=1), zr.std()]
    for noisy in (False, True):
        xi, P = np.r_[X[:, 0], zr[0]], np.eye(ctrl.nx + 1) * 1e-12
        err = []
        for k in range(1, 1000):
            m = np.array([r[source[n]][k] for n in needs]) + (rng.normal(size=len(needs)) * sigma if noisy else 0)
            xi, P = (np.asarray(v) for v in ekf(xi, P, u[k - 1], m))  # the command held over the last period
            xi = xi.ravel()
            err.append(xi - np.r_[X[:, k], zr[k]])
        rel = dict(zip(names, np.sqrt(np.mean(np.array(err)[200:] ** 2, axis=0)) / scale))
        # measured, of each state's spread over the run, clean / with the assumed sensor noise: car
        # states 0.1 % / 1-2 %, Bouc-Wen z 2.6 % / 5.6 %, road height 16 % / 17 % (an unpredicted road
        # is a random walk to the filter; without its updates the road height error would be 100 %)
        for n in ("z_b", "v_b", "z_w"):
            assert rel[n] < (0.005 if not noisy else 0.05), (n, rel)
        assert rel["v_w"] < 0.05 and rel["z"] < 0.12 and rel["z_r"] < 0.3, rel


def test_the_ekf_refuses_what_it_cannot_filter_before_building(ctrl):
    from mrsuspension.control.nmpc import nmpc_ekf
    with pytest.raises(TypeError, match="nmpc_ekf takes the NMPC"):
        nmpc_ekf("nmpc")
    with pytest.raises(TypeError, match="needs must be a sequence"):
        nmpc_ekf(ctrl, "damper_force")
    for bad in ([], ["tyre_deflection"], ["damper_force", "damper_force"]):
        with pytest.raises(ValueError, match="needs must name each measurement once, from body_velocity"):
            nmpc_ekf(ctrl, bad)


def test_compare_runs_nmpc(car, spencer):
    names = ["nmpc", "nmpc-predicted", "nmpc-ekf"]
    table = compare(car, spencer, "iso-C", duration=0.5, seeds=1, controllers=names)
    runs = {r.controller: r for r in table.runs}
    for name in names:
        assert runs[name].error is None, runs[name].error
        assert runs[name].metrics["command_range_violations"] == 0
        assert name in table.table()
    # the damper's internal states predicted from the last sample instead of read from the model: the
    # car's states are exact, and they drive the hysteresis back onto the model's branch (3 s of ISO C
    # measured 0.01 % apart)
    wk = [runs[n].metrics["body_acceleration_wk_rms"] for n in names]
    assert abs(wk[1] / wk[0] - 1) < 0.01, wk
    # every state from the filter on what a car measures: 3 s of ISO C measured 0.2 % apart
    assert abs(wk[2] / wk[0] - 1) < 0.03, wk
    assert runs["nmpc"].metrics["body_acceleration_wk_rms"] < runs["passive"].metrics["body_acceleration_wk_rms"]
    c, d = controller_by_name("nmpc", car, spencer)
    assert isinstance(c, NMPCController) and c.name == "nmpc" and d is spencer


def test_compare_runs_nmpc_preview(car, spencer):
    from mrsuspension.control.registry import controller_names
    assert "nmpc-preview" in dict(controller_names())
    c, d = controller_by_name("nmpc-preview", car, spencer)
    assert isinstance(c, NMPCController) and c.name == "nmpc-preview" and c.nmpc.preview and d is spencer
    table = compare(car, spencer, "iso-C", duration=0.3, seeds=1, controllers=["nmpc-preview"])
    run, = [r for r in table.runs if r.controller == "nmpc-preview"]
    assert run.error is None, run.error
    assert run.metrics["command_range_violations"] == 0
    assert "nmpc-preview" in table.table()


def test_bad_input(car, spencer, ctrl):
    with pytest.raises(ValueError, match="command range"):
        nmpc(car, ms.load_damper("thesis-bingham"))
    with pytest.raises(ValueError, match="horizon"):
        nmpc(car, spencer, horizon=0)
    with pytest.raises(TypeError, match="car must be a QuarterCar"):
        nmpc(3.0, spencer)  # a vehicle preset's name is read (the test below runs one)


        nmpc(42, spencer)  # a preset's name is read, a number is refused
    with pytest.raises(ValueError, match="x must be 7 finite numbers"):
        ctrl.step(np.zeros(4))
    with pytest.raises(ValueError, match="period"):
        closed_loop(car, spencer, nmpc_controller(ctrl), ms.bump(), duration=0.1, period=5e-4)
    with pytest.raises(ValueError, match="model of 7 states"):  # built for Spencer's damper, run on another
        closed_loop(car, _linear_damper(), nmpc_controller(ctrl), ms.bump(), duration=0.01)
    with pytest.raises(TypeError, match="nmpc_controller takes"):
        nmpc_controller(mpc(car))
    with pytest.raises(ValueError, match="observer"):
        nmpc_controller(ctrl, "estimated")


def test_bad_preview_input(car, spencer, ctrl, ahead_ctrl):
    n = 2 * ahead_ctrl.horizon  # two stages per interval
    with pytest.raises(TypeError, match="preview must be True"):
        nmpc(car, spencer, preview="yes")
    with pytest.raises(ValueError, match="ahead is required"):
        ahead_ctrl.step(ahead_ctrl.x_rest)
    with pytest.raises(ValueError, match=rf"ahead must be .* shape \(2, {n}\)"):
        ahead_ctrl.step(ahead_ctrl.x_rest, ahead=np.zeros((2, n - 1)))
    with pytest.raises(ValueError, match="ahead must be"):
        ahead_ctrl.solve(ahead_ctrl.x_rest, ahead=np.full((2, n), np.nan))
    with pytest.raises(ValueError, match="takes the road ahead as flat"):
        ctrl.step(ctrl.x_rest, ahead=np.zeros((2, n)))
    with pytest.raises(ValueError, match="observer must be 'model'"):
        nmpc_controller(ahead_ctrl, "ekf")
    with pytest.raises(TypeError, match="road must be a road"):
        ahead_ctrl.road_ahead("iso-C", 0.0)
