"""Tests of mrsuspension.control.mpc: the CasADi dense-QP MPC and the python-control baseline.

References are built here independently of the condensing: python-control's
``c2d``/``dlqr`` for the sampled plant and gain, an explicit step-by-step
simulation for the horizon cost, a backward Riccati recursion for the
finite-horizon gain, and the continuous LQR of ``linear.lqr`` as T -> 0.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.linear import lqr
from mrsuspension.control.mpc import (ControlMPC, MPCError, SemiActiveMPC, available_solvers, discretize, mpc,
                                      mpc_control)

SCALE = np.array([0.02, 0.3, 0.005, 0.5])  # typical q [m, m/s, m, m/s]


@pytest.fixture(scope="module")
def design():
    return lqr(ms.load_vehicle("thesis"))


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=4) * SCALE for _ in range(n)]


def _horizon_cost(dm, q, F, w, terminal=True):
    """Explicit simulation of the sampled cost (no condensing)."""
    J = 0.0
    for k in range(len(F)):
        z = np.concatenate([q, [F[k], w[k]]])
        J += z @ dm.M @ z
        q = dm.A @ q + dm.B @ np.array([F[k], w[k]])
    return J + (q @ dm.P @ q if terminal else 0.0)


def test_discretisation_matches_python_control(design):
    dm = discretize(design, 1e-3)
    ref = control.c2d(design.plant, 1e-3, method="zoh")
    np.testing.assert_allclose(dm.A, ref.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(dm.B, ref.B, rtol=1e-10, atol=1e-14)
    Kd, _, _ = control.dlqr(dm.A, dm.B[:, :1], dm.M[:4, :4], dm.M[4:5, 4:5], dm.M[:4, 4:5])
    np.testing.assert_allclose(dm.K, Kd, rtol=1e-8)
    # the sampled cost is the continuous one integrated over the period (z = [q; F; w], z' = Abar z):
    # M = T Mc + T^2 / 2 (Abar' Mc + Mc Abar) + O(T^3)
    P_ = design.plant
    W = np.diag([design.weights[n] for n in P_.output_labels])
    CD = np.hstack([np.asarray(P_.C), np.asarray(P_.D)])
    Mc = CD.T @ W @ CD
    Mc[4, 4] += design.force_weight
    Abar = np.zeros((6, 6))
    Abar[:4, :4], Abar[:4, 4:] = np.asarray(P_.A), np.asarray(P_.B)
    T = 1e-6
    expected = T * Mc + T ** 2 / 2 * (Abar.T @ Mc + Mc @ Abar)
    np.testing.assert_allclose(discretize(design, T).M, expected, rtol=1e-6, atol=1e-7 * np.abs(expected).max())


@pytest.mark.parametrize("horizon", [1, 20])
def test_unconstrained_first_move_is_discrete_lqr(design, horizon):
    ctrl = mpc(design, horizon=horizon, force_max=1e9, constraint="box")
    K = ctrl.model.K
    for q in _states(20):
        f, info = ctrl.step(q, v_rel=q[1] - q[3])
        ref = -(K @ q)[0]
        assert abs(f - ref) <= 1e-8 * np.abs(K).max() * np.abs(q).max(), (f, ref)
        assert info["success"] and not info["bound_active"]


def test_unconstrained_first_move_tends_to_continuous_lqr(design):
    """-K_d q -> -K q (linear.lqr) as T -> 0, at first order in T."""
    qs = np.array(_states(30, seed=1)).T
    ref = -(design.K @ qs)[0]
    errs = []
    for T in (1e-3, 1e-4, 1e-5):
        ctrl = mpc(design, horizon=5, period=T, force_max=1e9, constraint="box")
        f = np.array([ctrl.step(q, 0.0)[0] for q in qs.T])
        errs.append(np.max(np.abs(f - ref)) / np.max(np.abs(ref)))
    assert errs[2] < 2e-3
    assert errs[0] / errs[1] > 5 and errs[1] / errs[2] > 5, errs


def test_finite_horizon_without_terminal_cost_is_riccati_recursion(design):
    N = 15
    ctrl = mpc(design, horizon=N, force_max=1e9, constraint="box", terminal="none")
    dm = ctrl.model
    A, b = dm.A, dm.B[:, :1]
    Q, S, R = dm.M[:4, :4], dm.M[:4, 4:5], dm.M[4:5, 4:5]
    P = np.zeros((4, 4))
    for _ in range(N):
        K = np.linalg.solve(R + b.T @ P @ b, b.T @ P @ A + S.T)
        P = Q + A.T @ P @ A - (A.T @ P @ b + S) @ K
    assert not np.allclose(K, dm.K, rtol=1e-3)  # the horizon matters without the terminal cost
    for q in _states(10, seed=2):
        f, _ = ctrl.step(q, 0.0)
        assert f == pytest.approx(-(K @ q)[0], rel=1e-8, abs=1e-6)


def test_road_preview_minimises_the_simulated_cost(design):
    N = 10
    ctrl = mpc(design, horizon=N, force_max=1e9, constraint="box")
    rng = np.random.default_rng(3)
    q, w = rng.normal(size=4) * SCALE, rng.normal(size=N) * 0.5
    f, info = ctrl.step(q, 0.0, road_preview=w)
    F = info["forces"]
    assert np.max(np.abs(F - ctrl.step(q, 0.0)[1]["forces"])) > 10.0  # the preview changes the plan
    # the cost is quadratic in F: central differences give its gradient exactly, which must vanish
    h, J0 = 10.0, _horizon_cost(ctrl.model, q, F, w)
    grad = np.array([(_horizon_cost(ctrl.model, q, F + h * e, w) - _horizon_cost(ctrl.model, q, F - h * e, w))
                     / (2 * h) for e in np.eye(N)])
    hess = (_horizon_cost(ctrl.model, q, F + h * np.eye(N)[0], w) - 2 * J0
            + _horizon_cost(ctrl.model, q, F - h * np.eye(N)[0], w)) / h ** 2
    assert np.max(np.abs(grad)) < 1e-7 * hess * 1e3
    assert ctrl.cost(q, F, w) == pytest.approx(J0, rel=1e-10)


def test_semi_active_bound(design):
    fmax = 800.0
    ctrl = mpc(design, force_max=fmax)
    active = 0
    for q in _states(200, seed=4):
        v = q[1] - q[3]
        f, info = ctrl.step(q, v)
        assert f * v >= 0 and abs(f) <= fmax
        F = info["forces"]
        assert np.all(F * v >= 0) and np.all(np.abs(F) <= fmax)
        active += info["bound_active"]
    assert 20 < active < 190  # both active and inactive cases were exercised


def test_semi_active_clips_to_zero_or_fmax(design):
    ctrl = mpc(design, force_max=300.0)
    q = np.array([0.0, 0.5, 0.0, -0.5])  # extension at 1 m/s, body rising: LQR wants a large resisting force
    assert ctrl.step(q, 1.0)[0] == pytest.approx(300.0, rel=1e-9)
    assert ctrl.step(-q, -1.0)[0] == pytest.approx(-300.0, rel=1e-9)
    # a force that the LQR wants against the sign of v is impossible: zero
    f_lqr = -(ctrl.model.K @ q)[0]
    assert f_lqr > 0
    assert ctrl.step(q, -1.0)[0] == pytest.approx(0.0, abs=1e-6)


def test_control_baseline_agrees(design):
    fmax = 1600.0
    fast, slow = mpc(design, horizon=20), mpc_control(design, horizon=20)
    assert isinstance(fast, SemiActiveMPC) and isinstance(slow, ControlMPC)
    states = _states(6, seed=5)
    states[0] = np.array([0.0, 2.0, 0.0, -2.0])  # LQR wants 1.8 kN: bound F_max active
    states[1] = np.array([0.02, 0.05, 0.0, 0.0])  # LQR wants -107 N at v > 0: bound 0 active
    active = 0
    for q in states:
        v = q[1] - q[3]
        f1, i1 = fast.step(q, v)
        f2, i2 = slow.step(q, v)
        assert abs(f1 - f2) <= 0.01 * fmax, (q, f1, f2)
        # the CasADi answer is the better (or equal) one for the common objective
        assert fast.cost(q, i1["forces"]) <= fast.cost(q, i2["forces"]) * (1 + 1e-9) + 1e-12
        active += i1["bound_active"]
    assert active >= 2


def test_bad_arguments(design):
    with pytest.raises(ValueError, match="horizon"):
        mpc(design, horizon=0)
    with pytest.raises(ValueError, match="horizon"):
        mpc_control(design, horizon=2.5)
    with pytest.raises(ValueError, match="period"):
        mpc(design, period=-1e-3)
    with pytest.raises(ValueError, match="force_max"):
        mpc(design, force_max=float("nan"))
    with pytest.raises(ValueError, match="solver"):
        mpc(design, solver="nope")
    with pytest.raises(ValueError, match="solver"):
        mpc(design, solver="qrqp")  # known to give wrong answers: refused
    with pytest.raises(ValueError, match="constraint"):
        mpc(design, constraint="active")
    with pytest.raises(ValueError, match="terminal"):
        mpc_control(design, terminal="lqr")
    with pytest.raises(TypeError, match="design_or_car"):
        mpc(3.0)
    with pytest.raises(ValueError, match="no vehicle preset named 'nope'"):
        mpc("nope")  # a name is a vehicle preset's, as everywhere a car is taken
    ctrl = mpc(design, horizon=5)
    with pytest.raises(ValueError, match="q must"):
        ctrl.step([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="v_rel"):
        ctrl.step(np.zeros(4), float("inf"))
    with pytest.raises(ValueError, match="road_preview"):
        ctrl.step(np.zeros(4), 0.0, road_preview=np.zeros(4))


def test_solver_failure_raises(design):
    if "osqp" not in available_solvers():
        pytest.skip("osqp plugin not available")
    ctrl = mpc(design, solver="osqp", solver_options={"osqp": {"max_iter": 1, "verbose": False, "polish": False}})
    with pytest.raises(MPCError, match="osqp.*status"):
        ctrl.step(np.array([0.0, 0.5, 0.0, -0.5]), 1.0)


def test_car_factory_and_warm_start(design):
    ctrl = mpc(ms.load_vehicle("thesis"), horizon=10)
    np.testing.assert_allclose(ctrl.design.K, design.K)
    q = np.array([0.01, 0.2, 0.001, -0.1])
    f1, _ = ctrl.step(q, 0.3)
    f2, _ = ctrl.step(q, 0.3)  # warm-started from the shifted solution: same answer
    ctrl.reset()
    f3, _ = ctrl.step(q, 0.3)
    assert f1 == pytest.approx(f2, abs=1e-9) and f1 == pytest.approx(f3, abs=1e-9)


# -- the QP in C, the loop's node where a compiler is -----------------------------------

def _c_node(ctrl):
    from mrsuspension.control import mpc as mpc_module
    from mrsuspension.simulation.native import native_available
    if not native_available():
        pytest.skip("no C compiler: the loop uses the conic solver's node")
    node = mpc_module._qp_node(ctrl)
    assert node is not None
    return lambda g, lo, hi: np.asarray(node(g, [lo, hi])).ravel()


def _box_qp_by_enumeration(H, g, lo, hi):
    """The minimiser of 0.5 x'Hx + g'x over lo <= x <= hi by trying every
    working set (each variable free, on lo or on hi): the feasible
    stationary point whose held gradients point out of the box."""
    import itertools
    n = len(g)
    for sides in itertools.product((0, -1, 1), repeat=n):
        s = np.array(sides)
        x = np.where(s < 0, lo, np.where(s > 0, hi, 0.0))
        free = s == 0
        if free.any():
            x[free] = np.linalg.solve(H[np.ix_(free, free)], -(g[free] + H[np.ix_(free, ~free)] @ x[~free]))
        grad = H @ x + g
        if (np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12) and np.all(grad[s < 0] >= -1e-12)
                and np.all(grad[s > 0] <= 1e-12)):
            return x
    raise AssertionError("no working set is optimal")


@pytest.mark.parametrize("constraint", ["semi-active", "box"])
def test_the_c_qp_is_the_minimiser_found_by_enumeration(design, constraint):
    """Horizon 6 (3^6 working sets): the C solver's answer equals the
    enumerated minimiser to rounding, for states that leave it free, on
    one bound or on both (a force limit of 300 N is reached)."""
    ctrl = mpc(design, horizon=6, force_max=300.0, constraint=constraint)
    solve = _c_node(ctrl)
    held = 0
    for k, q in enumerate(_states(60, seed=3)):
        q = q * (1.0 + 4.0 * (k % 3))  # larger states press the forces onto the limit
        v = 0.2 if k % 2 else -0.2
        lo, hi = (b / 1000.0 for b in ctrl.bounds(v))
        g = ctrl._Gq @ q
        x = solve(g, lo, hi)
        ref = _box_qp_by_enumeration(ctrl._H, g, lo, hi)
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12)
        held += int(np.any(np.isclose(ref, lo) | np.isclose(ref, hi)))
    assert held >= 20  # the bounds were exercised


def test_the_c_qp_agrees_with_daqp_over_a_closed_loop_run(design):
    """The default horizon on the states of a closed-loop run (thesis car,
    1 s of ISO C): the C node's first force equals SemiActiveMPC.step's
    (daqp) within daqp's tolerance, and its optimality residual is rounding."""
    from mrsuspension.control.feedback import closed_loop
    from mrsuspension.control.laws import controller, direct
    from mrsuspension.control.mpc import mpc_law
    car = ms.load_vehicle("thesis")
    ctrl = mpc(car)
    solve = _c_node(ctrl)
    r = closed_loop(car, None, controller(mpc_law(ctrl), direct()), ms.iso8608("C", 20.0, seed=2), duration=1.0)
    ctrl.reset()
    d0, t0 = r["suspension_deflection"][0], r["z_w"][0] - r["road_displacement"][0]
    diff, kkt = [], []
    for k in range(r.t.size - 1):
        q = np.array([r["suspension_deflection"][k] - d0, r["v_b"][k], r["z_w"][k] - r["road_displacement"][k] - t0,
                      r["v_w"][k]])
        v = r["suspension_velocity"][k]
        f_daqp, info = ctrl.step(q, v)
        lo, hi = (b / 1000.0 for b in info["bounds"])
        g = ctrl._Gq @ q
        x = solve(g, lo, hi)
        diff.append(abs(1000.0 * x[0] - f_daqp))
        kkt.append(np.max(np.abs(x - np.clip(x - (ctrl._H @ x + g), lo, hi))))
        # the loop's own force at this sample is the C's (the same inputs)
        assert r["desired_force"][k] == pytest.approx(1000.0 * x[0], abs=1e-9)
    assert max(kkt) < 1e-14
    assert max(diff) < 1e-2  # daqp's answer is accepted at a residual of 1e-5 kN


def test_mpc_sfm_compiles_whole_and_matches_the_daqp_loop(monkeypatch):
    """mpc+sfm on the default car, 1 s of ISO C: with the C node the law is
    symbolic SX and the blocks native; the same run with daqp's node (as
    without a compiler) gives the same commands and ride metrics to 1e-9."""
    from mrsuspension.control.registry import controller_by_name
    from mrsuspension.control import mpc as mpc_module
    from mrsuspension.control.feedback import closed_loop
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    _c_node(mpc(car))
    road = ms.iso8608("C", 20.0, seed=4)
    c, plant = controller_by_name("mpc+sfm", car, damper)
    assert c.system.symbolic == "SX"
    fast = closed_loop(car, plant, c, road, duration=1.0)
    assert fast.stats["native"]
    monkeypatch.setattr(mpc_module, "_qp_node", lambda controller: None)
    c, plant = controller_by_name("mpc+sfm", car, damper)
    assert c.system.symbolic == "MX"
    slow = closed_loop(car, plant, c, road, duration=1.0)
    np.testing.assert_array_equal(fast["command"], slow["command"])
    assert np.max(np.abs(fast["desired_force"] - slow["desired_force"])) < 1e-2
    for k, v in slow.metrics.items():
        assert fast.metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-12, nan_ok=True), k


def test_the_c_qp_runs_in_the_adaptive_integration(monkeypatch):
    """integration='adaptive' evaluates the law outside machine code: the C
    node runs there too, and gives daqp's forces and commands (0.2 s)."""
    from mrsuspension.control.registry import controller_by_name
    from mrsuspension.control import mpc as mpc_module
    from mrsuspension.control.feedback import closed_loop
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    _c_node(mpc(car))
    road = ms.iso8608("C", 20.0, seed=5)
    runs = []
    for node in (mpc_module._qp_node, lambda controller: None):
        monkeypatch.setattr(mpc_module, "_qp_node", node)
        c, plant = controller_by_name("mpc+sfm", car, damper)
        runs.append(closed_loop(car, plant, c, road, duration=0.2, integration="adaptive"))
    fast, slow = runs
    np.testing.assert_array_equal(fast["command"], slow["command"])
    assert np.max(np.abs(fast["desired_force"] - slow["desired_force"])) < 1e-2
    assert np.ptp(fast["desired_force"]) > 10.0  # the law acted
