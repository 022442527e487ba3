"""Tests of mrsuspension.control.linear: exact linearisation and the LQR of the ideal active car.

References are built here, independently of the module: eq. 3.1 written out
from the car's parameters, python-control's own finite-difference
``control.linearize`` of the nonlinear DAE, ``control.lqr`` on hand-built
relative-coordinate matrices, and scipy's ``solve_ivp`` of the hand-built
closed loop.
"""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.control.linear import (DEFAULT_FORCE_WEIGHT, DEFAULT_OUTPUTS, DEFAULT_WEIGHTS, LQRDesign,
                                         linearize, lqr)

STATES = ["z_b", "v_b", "z_w", "v_w"]
INPUTS = ["command", "road_displacement", "road_velocity"]
Q_STATES = ["suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity"]


def _close(actual, desired, rel):
    """Entry-wise ``|actual - desired| <= rel * max|desired|``."""
    desired = np.asarray(desired)
    scale = max(np.max(np.abs(desired)), 1e-300)
    np.testing.assert_allclose(np.asarray(actual), desired, rtol=0, atol=rel * scale)


def _close_roots(actual, desired, rel):
    """Two sets of roots equal within ``rel * max|desired|``, in whatever order they come.

    Sorting cannot pair them: ``np.sort_complex`` orders a conjugate pair by the last bit
    of its real part, which differs between two eigenvalue solvers (and between machines).
    Each root is paired with its nearest by an optimal assignment instead.
    """
    from scipy.optimize import linear_sum_assignment
    actual, desired = np.asarray(actual).ravel(), np.asarray(desired).ravel()
    assert actual.shape == desired.shape
    rows, cols = linear_sum_assignment(np.abs(actual[:, None] - desired[None, :]))
    _close(actual[rows], desired[cols], rel)


def _values(car, **overrides):
    p = {**car.parameters.valuesdict(), **overrides}
    return p["m_b"], p["m_w"], p["k_b"], p["k_w"], p["c_b"], p["c_w"]


def eq31(car, c):
    """Eq. 3.1 in absolute states ``(z_b, z_b', z_w, z_w')``, inputs ``(command, z_r, z_r')``.

    ``c`` is the total suspension damping [N s/m]; returns ``A``, ``B`` and
    a dict of output rows ``name -> (C row, D row)``.
    """
    mb, mw, kb, kw, _, cw = _values(car)
    A = np.array([[0, 1, 0, 0],
                  [-kb / mb, -c / mb, kb / mb, c / mb],
                  [0, 0, 0, 1],
                  [kb / mw, c / mw, -(kb + kw) / mw, -(c + cw) / mw]])
    B = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, kw / mw, cw / mw]])
    rows = {
        "body_acceleration": (A[1], B[1]),
        "suspension_deflection": ([1, 0, -1, 0], [0, 0, 0]),
        "tyre_deflection": ([0, 0, 1, 0], [0, -1, 0]),
        "tyre_force": ([0, 0, -kw, -cw], [0, kw, cw]),
        "damper_force": ([0, c, 0, -c], [0, 0, 0]),
        "mr_force": ([0, c, 0, -c], [0, 0, 0]),
        "wheel_acceleration": (A[3], B[3]),
        "suspension_velocity": ([0, 1, 0, -1], [0, 0, 0]),
        **{n: (np.eye(4)[k], [0, 0, 0]) for k, n in enumerate(STATES)},
    }
    return A, B, rows


def relative_car(car, **overrides):
    """The ideal active car in ``q = (z_b - z_w, z_b', z_w - z_r, z_w')``, by hand.

    ``s' = v_b - v_w``, ``m_b v_b' = -k_b s - c_b (v_b - v_w) - F``,
    ``d' = v_w - z_r'``, ``m_w v_w' = k_b s + c_b (v_b - v_w) + F - k_w d - c_w (v_w - z_r')``;
    outputs ``(v_b', s, d)``. Returns ``A, b_F, b_v, C, d_F, d_v``.
    """
    mb, mw, kb, kw, cb, cw = _values(car, **overrides)
    A = np.array([[0, 1, 0, -1],
                  [-kb / mb, -cb / mb, 0, cb / mb],
                  [0, 0, 0, 1],
                  [kb / mw, cb / mw, -kw / mw, -(cb + cw) / mw]])
    b_f = np.array([[0], [-1 / mb], [0], [1 / mw]])
    b_v = np.array([[0], [0], [-1], [cw / mw]])
    C = np.array([A[1], [1, 0, 0, 0], [0, 0, 1, 0]])
    d_f = np.array([[-1 / mb], [0], [0]])
    d_v = np.zeros((3, 1))
    return A, b_f, b_v, C, d_f, d_v


def hand_lqr(car, weights, r, **overrides):
    A, b_f, _, C, d_f, _ = relative_car(car, **overrides)
    W = np.diag([weights[n] for n in DEFAULT_OUTPUTS])
    K, _, E = control.lqr(A, b_f, C.T @ W @ C, d_f.T @ W @ d_f + r, C.T @ W @ d_f)
    return K, E


# -- linearize ------------------------------------------------------------------------

def test_passive_linearization_is_eq_3_1(car, passive):
    """The passive car is linear: its exact Jacobians are eq. 3.1, to round-off."""
    # The passive preset is the car's own C_b (no second one in parallel).
    assert passive.parameters["c"].value == car.c_b
    model = ms.QuarterCarModel(car, passive)
    A, B, rows = eq31(car, car.c_b)
    sys = linearize(model)
    assert isinstance(sys, control.StateSpace) and sys.isctime()
    assert (sys.state_labels, sys.input_labels, sys.output_labels) == (STATES, INPUTS, list(DEFAULT_OUTPUTS))
    _close(sys.A, A, 1e-12)
    _close(sys.B, B, 1e-12)
    _close(sys.C, [rows[n][0] for n in DEFAULT_OUTPUTS], 1e-12)
    _close(sys.D, [rows[n][1] for n in DEFAULT_OUTPUTS], 1e-12)

    names = list(rows)
    every = linearize(model, outputs=names)
    assert every.output_labels == names
    _close(every.C, [rows[n][0] for n in names], 1e-12)
    _close(every.D, [rows[n][1] for n in names], 1e-12)


def test_linearization_uses_parameter_overrides(car, passive):
    """The passive damper's ``c`` is the suspension damping: overriding it changes A."""
    A, B, _ = eq31(car, 800.0)
    sys = linearize(ms.QuarterCarModel(car, passive), parameters={"c": 800.0})
    _close(sys.A, A, 1e-12)
    _close(sys.B, B, 1e-12)


def test_spencer_linearization_matches_python_control(car, spencer):
    """Exact Jacobians of Spencer's car at 1 V against python-control's finite differences.

    ``control.linearize`` takes forward differences with step 1e-6: their
    error is round-off ``~1e-16 |f| / 1e-6`` plus truncation ``1e-6 |f''| / 2``,
    measured at most about 1e-8 of each row's norm here. The bound, 1e-6 of
    the norm of the row of ``[A B]`` (or ``[C D]``) the entry is in, leaves
    100 times that, and is far below any modelling error: the command's
    effect on A, checked last, is 0.2-0.8 of the damper rows' norms, and a
    1 % error in the operating point fails.
    """
    command = 1.0
    model = ms.QuarterCarModel(car, spencer)
    names = [*DEFAULT_OUTPUTS, "damper_force", "tyre_force", "mr_force", "wheel_acceleration",
             "suspension_velocity", "z", "y"]
    exact = linearize(model, command, outputs=names)
    assert exact.state_labels == model.dae.state_names

    # the nonlinear DAE with z eliminated, as a python-control NonlinearIOSystem
    dae = model.dae
    g = dae.explicit_algebraic()
    rhs = ca.substitute(dae.ode, dae.z, g)
    out = ca.substitute(dae.output, dae.z, g)
    signal = {**{n: g[k] for k, n in enumerate(dae.algebraic_names)},
              **{n: out[k] for k, n in enumerate(dae.output_names)},
              **{n: dae.x[k] for k, n in enumerate(dae.state_names)},
              "tyre_deflection": dae.x[2] - dae.u[1]}
    F = ca.Function("F", [dae.t, dae.x, dae.p, dae.u], [rhs, ca.vertcat(*[signal[n] for n in names])])
    p = dae.parameter_vector()

    def updfcn(t, x, u, params):
        return np.array(F(t, x, p, u)[0]).ravel()

    def outfcn(t, x, u, params):
        return np.array(F(t, x, p, u)[1]).ravel()

    nl = control.nlsys(updfcn, outfcn, states=dae.x.numel(), inputs=3, outputs=len(names))
    x0, u0 = model.equilibrium(command)["x"], np.array([command, 0.0, 0.0])
    assert np.max(np.abs(updfcn(0.0, x0, u0, {}))) < 1e-12  # a static equilibrium
    assert abs(x0[0] - x0[2]) > 2e-3  # Spencer's accumulator shifts it (2.4 mm)
    fd = control.linearize(nl, x0, u0)

    for (M, Mfd, N) in ((exact.A, fd.A, exact.B), (exact.B, fd.B, exact.A), (exact.C, fd.C, exact.D),
                        (exact.D, fd.D, exact.C)):
        row_norm = np.linalg.norm(np.hstack([M, N]), axis=1, keepdims=True)
        assert np.all(np.abs(M - Mfd) <= 1e-6 * row_norm)

    # the command matters: at 0 V the damper rows differ far beyond the bound
    zero = linearize(model, 0.0, outputs=names)
    row_norm = np.linalg.norm(np.hstack([exact.A, exact.B]), axis=1)
    assert np.max(np.abs(zero.A - exact.A).max(axis=1) / row_norm) > 0.1


def test_linearize_refuses_bad_arguments(car, passive):
    model = ms.QuarterCarModel(car, passive)
    with pytest.raises(ValueError, match="outputs: unknown name.*'body_accel'.*valid: .*tyre_deflection"):
        linearize(model, outputs=["body_accel"])
    with pytest.raises(ValueError, match="outputs: repeated"):
        linearize(model, outputs=["z_b", "z_b"])
    with pytest.raises(ValueError, match="outputs"):
        linearize(model, outputs=[])
    with pytest.raises(ValueError, match="command"):
        linearize(model, float("nan"))
    with pytest.raises(ValueError, match="command"):
        linearize(model, "1 V")
    with pytest.raises(ValueError, match="nope"):
        linearize(model, parameters={"nope": 1.0})
    with pytest.raises(TypeError, match="model"):
        linearize(car)
    assert linearize(model, outputs="tyre_force").output_labels == ["tyre_force"]


# -- LQR -------------------------------------------------------------------------------

def test_relative_plant_is_the_hand_built_model(car):
    """The relative-coordinates plant, derived from the absolute linearisation, is the hand-built one."""
    design = lqr(car)
    A, b_f, b_v, C, d_f, d_v = relative_car(car)
    P = design.plant
    assert (P.state_labels, P.input_labels, P.output_labels) == (Q_STATES, ["force", "road_velocity"],
                                                                  list(DEFAULT_OUTPUTS))
    _close(P.A, A, 1e-12)
    _close(P.B, np.hstack([b_f, b_v]), 1e-12)
    _close(P.C, C, 1e-12)
    _close(P.D, np.hstack([d_f, d_v]), 1e-12)


@pytest.mark.parametrize("weights, r, overrides", [
    (None, DEFAULT_FORCE_WEIGHT, {}),
    ({"body_acceleration": 10.0, "tyre_deflection": 1e5}, 1e-7, {}),
    (None, DEFAULT_FORCE_WEIGHT, {"c_b": 1000.0, "m_b": 300.0}),
])
def test_lqr_gain_matches_hand_built_design(car, weights, r, overrides):
    design = lqr(car, weights, r, parameters=overrides or None)
    used = {**DEFAULT_WEIGHTS, **(weights or {})}
    assert dict(design.weights) == used and design.force_weight == r
    assert isinstance(design, LQRDesign) and design.state_names == tuple(Q_STATES)
    K, E = hand_lqr(car, used, r, **overrides)
    assert design.K.shape == (1, 4)
    _close(design.K, K, 1e-9)
    # stable closed loop, with the poles the design reports
    A, b_f, *_ = relative_car(car, **overrides)
    poles = np.linalg.eigvals(A - b_f @ K)
    assert np.all(poles.real < -0.5)
    assert np.all(design.poles.real < 0)
    _close_roots(design.poles, poles, 1e-9)
    _close_roots(design.closed_loop().poles(), poles, 1e-9)


def test_larger_force_weight_gives_smaller_gain(car):
    gains = [np.linalg.norm(lqr(car, force_weight=r).K) for r in (1e-7, DEFAULT_FORCE_WEIGHT, 1e-4)]
    assert gains[0] > gains[1] > gains[2] > 0


def test_force_is_minus_K_q(car):
    design = lqr(car)
    q = np.array([0.01, -0.2, 0.003, 0.5])
    assert design.force(q) == pytest.approx(-float(design.K[0] @ q), rel=1e-15)
    Q = np.column_stack([q, 2 * q, -q])
    np.testing.assert_allclose(design.force(Q), [design.force(q), 2 * design.force(q), -design.force(q)],
                               rtol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        design.force(np.ones(3))
    with pytest.raises(ValueError):
        design.K[0, 0] = 0.0  # the design is immutable


def test_lqr_refuses_bad_arguments(car):
    with pytest.raises(ValueError, match="weights: unknown.*'comfort'.*valid: body_acceleration"):
        lqr(car, {"comfort": 1.0})
    with pytest.raises(ValueError, match="weights"):
        lqr(car, {"tyre_deflection": -1.0})
    with pytest.raises(ValueError, match="force_weight"):
        lqr(car, force_weight=-1e-6)
    with pytest.raises(ValueError, match="force_weight"):
        lqr(car, {"body_acceleration": 0.0}, 0.0)
    with pytest.raises(TypeError, match="car"):
        lqr(ms.load_damper("passive"))


def test_closed_loop_response_matches_scipy(car):
    """A triangular road-velocity pulse (0.2 m/s peak over 40 ms: the road rises 4 mm).

    ``forced_response`` is exact for inputs linear between samples, and the
    pulse's corners are samples; scipy integrates the hand-built closed loop
    piece by piece between the corners (DOP853, rtol 1e-11), so the two agree
    to about 1e-11 of each signal's largest value (measured); the bound is 1e-9.
    """
    design = lqr(car)
    K = np.asarray(design.K)
    A, b_f, b_v, C, d_f, d_v = relative_car(car)
    Acl, Ccl = A - b_f @ K, np.vstack([C - d_f @ K, -K])
    Dcl = np.vstack([d_v, [[0.0]]])

    peak, half = 0.2, 0.02
    t = np.linspace(0.0, 3.0, 1501)  # the corners 0, 0.02, 0.04 s are samples

    def vr(tt):
        return peak * np.clip(1.0 - np.abs(np.asarray(tt) - half) / half, 0.0, None)

    sys = design.closed_loop()
    assert sys.input_labels == ["road_velocity"]
    assert sys.output_labels == [*DEFAULT_OUTPUTS, "force"]
    y = control.forced_response(sys, t, vr(t)).outputs

    ref, q0 = [], np.zeros(4)
    for lo, hi in ((0.0, half), (half, 2 * half), (2 * half, t[-1])):
        grid = t[(t >= lo - 1e-12) & (t <= hi + 1e-12)]
        sol = solve_ivp(lambda tt, q: Acl @ q + b_v[:, 0] * vr(tt), (lo, hi), q0, method="DOP853",
                        t_eval=grid, rtol=1e-11, atol=1e-14)
        assert sol.success
        ref.append(sol.y if lo == 0.0 else sol.y[:, 1:])
        q0 = sol.y[:, -1]
    Q = np.hstack(ref)
    y_ref = Ccl @ Q + Dcl @ vr(t)[None, :]
    assert np.max(np.abs(y_ref[3])) > 50.0  # the actuator works (N)
    for k in range(4):
        _close(y[k], y_ref[k], 1e-9)
    # the car settles on the raised road: no force, deflections back to zero
    for k in (0, 2):
        assert abs(Q[k, -1]) < 1e-3 * np.max(np.abs(Q[k]))
