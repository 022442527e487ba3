"""Tests of mrsuspension.control.nmpc: the nonlinear MPC on the damper model.

References independent of the NMPC's own code: the closed loop's step
(``integrate.fixed_step``) for its prediction, central finite differences
for its sensitivities, the linear MPC (exact zero-order-hold sampling, its
own condensing) for its plan on a damper that makes the car linear, and
Ipopt on the stage equations for the converged plan.
"""

from __future__ import annotations

import math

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


@pytest.fixture(scope="module")
def car():
    return ms.load_vehicle("passenger-car")


@pytest.fixture(scope="module")
def spencer():
    return ms.load_damper("spencer1997-passenger-car")


@pytest.fixture(scope="module")
def ctrl(car, spencer):
    return nmpc(car, spencer)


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


def test_prediction_is_the_loops_step_and_its_derivative(ctrl, car, spencer):
    """The shooting interval is integrate.fixed_step on the same DAE; its
    sensitivities match central differences."""
    dae = ms.QuarterCarModel(car, spencer).dae
    ref = fixed_step(dae, ctrl.period, 1)
    p = np.asarray(dae.parameter_vector(None), dtype=float)
    interval = ctrl._interval()
    for k, x in enumerate(_states(ctrl, 6, seed=3)):
        u, zr = 0.4 * k % 2.25, 0.003 * k
        U = np.tile(np.array([[u], [zr], [0.0]]), (1, 2))
        x_ref = np.asarray(ref(x, p, 0.0, U)[0]).ravel()
        x_end, A, B, *_ = (np.asarray(v) for v in interval(x, u, zr))
        scale = np.maximum(np.abs(x_ref), 1e-6)
        assert np.max(np.abs(x_end.ravel() - x_ref) / scale) < 1e-10
        h = 1e-7
        fd_B = (np.asarray(interval(x, u + h, zr)[0]) - np.asarray(interval(x, u - h, zr)[0])).ravel() / (2 * h)
        np.testing.assert_allclose(B.ravel(), fd_B, rtol=1e-4, atol=1e-6 * np.abs(fd_B).max())
        for j in (1, 3):  # the velocities: the damper's fast states react most
            e = np.zeros(ctrl.nx)
            e[j] = 1e-6
            fd = (np.asarray(interval(x + e, u, zr)[0]) - np.asarray(interval(x - e, u, zr)[0])).ravel() / 2e-6
            np.testing.assert_allclose(A[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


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


def test_rti_tracks_the_converged_nmpc_on_a_smooth_road(ctrl, car, spencer):
    road = SumOfSines((0.02, 0.01), (2 * math.pi * 1.2, 2 * math.pi * 3.1), (0.0, 1.0))
    r = closed_loop(car, spencer, nmpc_controller(ctrl), road, duration=1.0)
    assert r.stats["adaptive_periods"] == 0
    names = ctrl.state_names
    # the RTI's own plans along the run (the standalone step is the loop's node: same commands)
    ctrl.reset()
    plans = []
    for k in range(1000):
        x = np.array([r.states[n][k] for n in names])
        u, info = ctrl.step(x, r["road_displacement"][k])
        plans.append(info["plan"])
        assert abs(u - r["command"][k]) < 1e-5
    close, gaps = 0, []
    checked = range(300, 1000, 35)
    for k in checked:
        x = np.array([r.states[n][k] for n in names])
        zr = r["road_displacement"][k]
        best, info = ctrl.solve(x, zr)
        gaps.append(ctrl.plan_cost(x, zr, plans[k]) / info["cost"] - 1.0)
        close += abs(best[0] - r["command"][k]) <= 0.02 * 2.25
    # measured: the RTI's plan within 2.8 % of the optimal cost at every checked sample, its
    # command within 2 % of the range at 16 of 20 (it lags where the optimum leaves a bound)
    assert min(gaps) > -1e-6, gaps  # Ipopt's optimum is no worse than the RTI's plan
    assert max(gaps) < 0.05, gaps
    assert close >= 0.7 * len(checked), close


def test_command_range_and_dissipation_in_the_loop(ctrl, car, spencer):
    r = closed_loop(car, spencer, nmpc_controller(ctrl), ms.iso8608("C", 20.0, seed=2), duration=1.0)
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

def test_ekf_tracks_the_plants_states(ctrl, car, spencer):
    """The NMPC's extended Kalman filter, fed what a car measures from a run of
    another controller, follows that run's states and road height."""
    from mrsuspension.control.laws import controller
    from mrsuspension.control.nmpc import EKF_MEASUREMENTS, _ekf
    r = closed_loop(car, spencer, controller("skyhook", "sfm"), ms.iso8608("C", 20.0, seed=3), duration=1.0)
    needs = tuple(EKF_MEASUREMENTS)
    ekf = _ekf(ctrl, needs)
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


def test_bad_input(car, spencer, ctrl):
    with pytest.raises(ValueError, match="command range"):
        nmpc(car, ms.load_damper("thesis-bingham"))
    with pytest.raises(ValueError, match="horizon"):
        nmpc(car, spencer, horizon=0)
    with pytest.raises(TypeError, match="car must be a QuarterCar"):
        nmpc(3.0, spencer)  # a vehicle preset's name is read (the test below runs one)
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
