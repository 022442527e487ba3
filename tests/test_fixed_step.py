"""Tests of mrsuspension.simulation.stepper.fixed_step: one interval of the two-stage,
second-order, L-stable SDIRK method (Alexander 1977) the closed loop runs."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.simulation.stepper import NEWTON_TOLERANCE, SDIRK_GAMMA, fixed_step

_NONE = ca.SX(0, 1)

#: The linear test problem x' = lam (x - u(t)) with u = sin(w t).
LAM, OMEGA = -5.0, 10.0


def _linear(with_input=True, forcing_of_time=False):
    """x' = lam (x - u), or x' = lam x without an input, or with
    ``forcing_of_time`` x' = lam (x - sin(w t)) with t explicit; lam a parameter."""
    t, x, lam = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("lam")
    u = ca.SX.sym("u") if with_input and not forcing_of_time else _NONE
    ode = lam * (x - ca.sin(OMEGA * t)) if forcing_of_time else lam * (x - u) if with_input else lam * x
    return ms.DAE(t=t, x=x, z=_NONE, p=lam, u=u, ode=ode, alg=_NONE,
                  states=(ms.Variable("x", "m"),), algebraic=(),
                  parameters=(ms.Parameter("lam", LAM, "1/s"),),
                  inputs=(ms.Variable("u", "m"),) if u.numel() else ())


def _linear_exact(x0, t0, t1, lam=LAM, w=OMEGA):
    """Closed form of x' = lam (x - sin(w t)) from x(t0) = x0."""
    a, b = lam ** 2 / (lam ** 2 + w ** 2), lam * w / (lam ** 2 + w ** 2)

    def particular(s):
        return a * math.sin(w * s) + b * math.cos(w * s)

    return particular(t1) + (x0 - particular(t0)) * math.exp(lam * (t1 - t0))


def _stage_times(t_a, period, substeps):
    """The columns of U: t_a + (j + gamma) h and t_a + (j + 1) h, j = 0 .. substeps - 1."""
    h = period / substeps
    return np.array([t_a + (j + c) * h for j in range(substeps) for c in (SDIRK_GAMMA, 1.0)])


@pytest.mark.parametrize("forcing_of_time", [False, True], ids=["input", "time"])
def test_error_falls_as_h_squared_with_a_time_varying_forcing(forcing_of_time):
    """x' = lam (x - sin(w t)) over one 0.2 s interval from t_a = 0.3 s, the
    forcing an input given at the stage times (the columns of U), or an
    explicit function of t (the stage times inside the step): against the
    closed form the error falls by 4 when the substeps double (measured 4.21
    from 16 to 32 and 4.11 from 32 to 64, both forms; 3.5 to 4.5 accepted).
    Forcing taken at the wrong times (a stage time off, or the columns of U
    swapped) breaks the h^2 ratio: checked by mutating a copy of the
    library."""
    dae = _linear(forcing_of_time=forcing_of_time)
    period, t_a, x0 = 0.2, 0.3, 1.0
    exact = _linear_exact(x0, t_a, t_a + period)
    errors = []
    for substeps in (16, 32, 64):
        step = fixed_step(dae, period, substeps)
        times = _stage_times(t_a, period, substeps)
        U = ca.DM(0, 2 * substeps) if forcing_of_time else np.sin(OMEGA * times)[None, :]
        x_end, residual = step(x0, LAM, t_a, U)
        assert float(residual) < NEWTON_TOLERANCE
        errors.append(abs(float(x_end) - exact))
    assert errors[0] < 1e-4, errors  # the numbers are the solution's, not only their convergence
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(3.5 < r < 4.5 for r in ratios), (errors, ratios)


def test_one_very_stiff_step_damps_to_zero_where_the_trapezoid_rule_rings():
    """L-stability: x' = lam x with lam h = -1e6, one step of h = 1 ms from
    x0 = 1 leaves |x_end| <= 1e-5 (measured 4.8e-6, the stability function
    (1 + (1 - 2 gamma) z) / (1 - gamma z)^2 at z = -1e6); the trapezoid rule,
    A- but not L-stable, would give (1 + z/2) / (1 - z/2) = -0.999996. The
    model has no inputs (U is 0 x 2)."""
    z, h = -1e6, 1e-3
    step = fixed_step(_linear(with_input=False), h, 1)
    x_end, residual = step(1.0, z / h, 0.0, ca.DM(0, 2))
    g = SDIRK_GAMMA
    assert abs(float(x_end)) <= 1e-5
    assert float(x_end) == pytest.approx((1 + (1 - 2 * g) * z) / (1 - g * z) ** 2, rel=1e-9)
    assert float(residual) < NEWTON_TOLERANCE
    # and at a moderate z the same function is the exponential to second order
    x_mid, _ = step(1.0, -0.1 / h, 0.0, ca.DM(0, 2))
    assert float(x_mid) == pytest.approx(math.exp(-0.1), abs=1e-4)


def _with_energy(ordinary):
    """x1' = lam (x1 - u), x2' = x1^2. With ``ordinary`` x2' = x1^2 + k x2 with
    a parameter k (passed as 0): the same equations, but x2 now depends on
    itself, so the step cannot treat it as a quadrature."""
    t, x, u, lam, k = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("lam"), ca.SX.sym("k")
    rate = x[0] ** 2 + (k * x[1] if ordinary else 0)
    params = (ms.Parameter("lam", LAM, "1/s"),) + ((ms.Parameter("k", 0.0, "1/s"),) if ordinary else ())
    return ms.DAE(t=t, x=x, z=_NONE, p=ca.vertcat(lam, k) if ordinary else lam, u=u,
                  ode=ca.vertcat(lam * (x[0] - u), rate), alg=_NONE,
                  states=(ms.Variable("x1", "m"), ms.Variable("x2", "m2 s")), algebraic=(),
                  parameters=params, inputs=(ms.Variable("u", "m"),))


def _newton_unknowns(step):
    return [f.size1_in(0) for f in step.find_functions() if f.class_name() == "FastNewton"]


def test_a_quadrature_state_is_integrated_explicitly_to_second_order():
    """x2' = x1^2 (nothing depends on x2) is left out of the Newton iteration
    (one Newton unknown, not two), is second order against scipy at rtol
    1e-13 (error 9.3e-6 at 16 substeps, ratios measured 3.99 and 4.00 from
    16 to 32 to 64; 3.5 to 4.5 accepted), and equals the result of
    integrating it as an ordinary state (x2' = x1^2 + 0 x2) to within the
    Newton iteration's stopping tolerance (abstol 1e-12 per stage, over up to
    128 stages: 1e-10 accepted; 4e-13 measured)."""
    period, t_a, x0 = 0.2, 0.3, np.array([1.0, 0.0])
    ref = solve_ivp(lambda s, y: [LAM * (y[0] - math.sin(OMEGA * s)), y[0] ** 2], (t_a, t_a + period), x0,
                    method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    errors = []
    for substeps in (16, 32, 64):
        quad = fixed_step(_with_energy(False), period, substeps)
        full = fixed_step(_with_energy(True), period, substeps)
        assert _newton_unknowns(quad) == [1] and _newton_unknowns(full) == [2]
        U = np.sin(OMEGA * _stage_times(t_a, period, substeps))[None, :]
        xq, rq = quad(x0, LAM, t_a, U)
        xf, rf = full(x0, [LAM, 0.0], t_a, U)
        assert float(rq) < NEWTON_TOLERANCE and float(rf) < NEWTON_TOLERANCE
        np.testing.assert_allclose(xq.full().ravel(), xf.full().ravel(), rtol=0, atol=1e-10)
        errors.append(abs(float(xq[1]) - ref[1]))
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert errors[0] < 1e-4 and all(3.5 < r < 4.5 for r in ratios), (errors, ratios)


#: Spencer's damper (models/dampers/spencer1997.toml): A and gamma + beta.
BW_A, BW_B = 301.0, 7.26e6
BW_ZMAX = math.sqrt(BW_A / BW_B)  # 6.4 mm


def _bouc_wen():
    """z' = A v - b |v| z |z|: Bouc-Wen with n = 2 and gamma = beta, the
    relative velocity v an input; |z| <= sqrt(A / b) is invariant."""
    t, z, v, a, b = ca.SX.sym("t"), ca.SX.sym("z"), ca.SX.sym("v"), ca.SX.sym("A"), ca.SX.sym("b")
    return ms.DAE(t=t, x=z, z=_NONE, p=ca.vertcat(a, b), u=v, ode=a * v - b * ca.fabs(v) * z * ca.fabs(z),
                  alg=_NONE, states=(ms.Variable("z", "m"),), algebraic=(),
                  parameters=(ms.Parameter("A", BW_A, ""), ms.Parameter("b", BW_B, "m^-2")),
                  inputs=(ms.Variable("v", "m/s"),))


def test_a_stiff_bouc_wen_step_converges_and_stays_near_the_bound():
    """Spencer-like Bouc-Wen, one 1 ms step at |v| = 1 to 100 m/s (the
    linearised stiffness 2 sqrt(A b) |v| = 9e4 to 9e6 1/s, so 90 to 9000
    per step), from either bound, the middle, and half way: the residual is
    below NEWTON_TOLERANCE (Newton converged: measured at most 4.5e-13) and
    |z_end| <= 1.2 sqrt(A / b). SDIRK is not monotone like backward Euler: a
    stage may overshoot the bound, so the bound is tested with a 20 % margin
    (measured overshoot here at most 9 %, at 1 m/s from the far bound; for
    smaller dimensionless steps see the next test). After a few steps at
    constant v, z settles at the bound, alternating about it (the stability
    function is negative at stiff steps): within 1e-6 of it after 10 steps
    (measured 1.6e-12)."""
    step = fixed_step(_bouc_wen(), 1e-3, 1)
    p = [BW_A, BW_B]
    worst = 0.0
    for v in (1.0, -1.0, 3.0, -10.0, 100.0):
        for s0 in (-1.0, -0.5, 0.0, 0.5, 1.0):
            z_end, residual = step(s0 * BW_ZMAX, p, 0.0, np.array([[v, v]]))
            assert float(residual) < NEWTON_TOLERANCE, (v, s0, float(residual))
            worst = max(worst, abs(float(z_end)) / BW_ZMAX)
    assert worst <= 1.2, worst
    assert worst > 1.0  # the overshoot the margin is for is real (not backward Euler)
    z = -BW_ZMAX
    for _ in range(10):
        z, _ = step(z, p, 0.0, np.array([[1.0, 1.0]]))
    assert abs(float(z) / BW_ZMAX - 1) < 1e-6


def test_the_bouc_wen_overshoot_is_bounded_for_every_step():
    """Characterisation, not a requirement: in the dimensionless step
    tau = h A |v| / z_max one step from the far bound overshoots by at most
    30 % (measured 29 % at tau ~ 6.4: v = 0.14 m/s at 1 ms for Spencer's
    damper), with the Newton iteration converged everywhere, and the
    overshoot vanishes as tau grows (L-stability: measured 0.5 % at tau =
    1e3) and as it shrinks (none at tau <= 2; the first overshoot on this
    grid at tau = 2.8)."""
    step = fixed_step(_bouc_wen(), 1.0, 1)
    taus = np.logspace(-2, 5, 141)
    many = step.map(len(taus))
    # z_max = 1 with A = b = 1: then v = tau
    z_end, residual = many(-1.0, ca.DM([1.0, 1.0]), 0.0, np.repeat(taus, 2)[None, :])
    z_end, residual = z_end.full().ravel(), residual.full().ravel()
    assert np.all(residual < NEWTON_TOLERANCE), residual.max()
    assert np.all(z_end <= 1.3) and z_end.max() > 1.2, z_end.max()
    assert np.all(z_end[taus >= 1e3] < 1.006) and np.all(z_end[taus <= 2.0] <= 1.0)


def _arctan_decay():
    """x' = -k atan(x): Newton's method on a stage diverges from |x| = 10 when
    gamma h k is large (the tangent of atan overshoots to the other side)."""
    t, x, k = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("k")
    return ms.DAE(t=t, x=x, z=_NONE, p=k, u=_NONE, ode=-k * ca.atan(x), alg=_NONE,
                  states=(ms.Variable("x", "m"),), algebraic=(), parameters=(ms.Parameter("k", 1.0, "m/s"),),
                  inputs=())


def test_a_compiled_step_flags_a_failed_newton_iteration_in_its_residual(monkeypatch, tmp_path):
    """Compiled (mrsuspension.simulation.native), a stage whose Newton iteration
    diverges returns a residual above NEWTON_TOLERANCE (measured 1.96 at
    k = 1e6 from x = 10), which the closed loop reads to integrate that
    period with the adaptive kernel; a converging one (k = 1) stays below."""
    from mrsuspension.simulation import native as nat
    monkeypatch.setenv("MRSUSPENSION_CACHE", str(tmp_path))
    monkeypatch.setattr(nat, "_loaded", {})
    monkeypatch.setattr(nat, "_failed_once", False)
    if not nat.native_available():
        pytest.skip("no C compiler (or MRSUSPENSION_NATIVE=0)")
    step = nat.native(fixed_step(_arctan_decay(), 1e-3, 1))
    assert step.class_name() == "External"
    _, good = step(10.0, 1.0, 0.0, ca.DM(0, 2))
    _, bad = step(10.0, 1e6, 0.0, ca.DM(0, 2))
    assert float(good) < NEWTON_TOLERANCE
    assert not float(bad) <= NEWTON_TOLERANCE  # NaN counts as flagged, as in the closed loop


def test_an_uncompiled_step_flags_a_failed_newton_iteration_in_its_residual():
    """Without native code (no compiler, MRSUSPENSION_NATIVE=0) the same
    diverging stage must also come back as a residual above
    NEWTON_TOLERANCE, not as an exception, or the closed loop's fallback to
    the adaptive kernel never runs."""
    step = fixed_step(_arctan_decay(), 1e-3, 1)
    _, bad = step(10.0, 1e6, 0.0, ca.DM(0, 2))
    assert not float(bad) <= NEWTON_TOLERANCE


@pytest.mark.parametrize("substeps", [0, -1, True, 1.5, "2", None])
def test_substeps_must_be_a_whole_number_from_one(substeps):
    with pytest.raises(ValueError, match="substeps"):
        fixed_step(_linear(), 1e-3, substeps)


@pytest.mark.parametrize("period", [0.0, -1e-3, math.nan, math.inf])
def test_period_must_be_a_positive_number(period):
    with pytest.raises(ValueError, match="period"):
        fixed_step(_linear(), period, 1)


def test_an_implicit_algebraic_variable_is_refused_naming_the_adaptive_kernel():
    """f + f^3 / F^2 = w^2 (u - x) has no explicit form: a fixed step does not
    solve it and says to integrate with integration='adaptive'. An explicit
    one (z - g) is substituted and integrates."""
    t, x, f, u, w = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("f"), ca.SX.sym("u"), ca.SX.sym("w")
    common = dict(t=t, x=x, z=f, p=w, u=u, ode=ca.vertcat(x[1], f - 0.2 * w * x[1]),
                  states=(ms.Variable("q", "m"), ms.Variable("qd", "m/s")),
                  algebraic=(ms.Variable("f", "m/s2"),),
                  parameters=(ms.Parameter("w", 2 * math.pi, "1/s"),), inputs=(ms.Variable("u", "m"),))
    implicit = ms.DAE(alg=f + f ** 3 / 16.0 - w ** 2 * (u - x[0]), **common)
    with pytest.raises(ValueError, match="adaptive"):
        fixed_step(implicit, 1e-3, 1)
    explicit = ms.DAE(alg=f - w ** 2 * (u - x[0]), **common)
    x_end, residual = fixed_step(explicit, 1e-3, 1)([0.0, 0.0], 2 * math.pi, 0.0, np.array([[1.0, 1.0]]))
    # from rest under a unit input the velocity grows as w^2 t to first order
    assert float(x_end[1]) == pytest.approx((2 * math.pi) ** 2 * 1e-3, rel=1e-2)
    assert float(residual) < NEWTON_TOLERANCE


@pytest.mark.parametrize("which", ["quadrature", "bouc-wen", "period-input"])
def test_the_steps_parameter_sensitivities_are_its_exact_derivatives(which):
    """The sensitivities the step carries (stage by stage, from the converged
    Newton stages) equal the derivative of the step itself: CasADi's
    automatic derivative through the Newton iteration, to 1e-9 relative.
    With a quadrature state, a stiff Bouc-Wen step crossing the bound, and
    the period as an input."""
    if which == "quadrature":
        dae, x0, p, period, U = _with_energy(False), np.array([1.0, 0.2]), [LAM], 0.2, None
        U = np.sin(OMEGA * _stage_times(0.3, period, 4))[None, :]
    else:
        dae, x0, p, period = _bouc_wen(), np.array([0.8 * BW_ZMAX]), [BW_A, BW_B], 1e-3
        U = np.full((1, 8), -0.5)  # reverses the state across its range
    free = list(range(len(p)))
    T = None if which == "period-input" else period
    step = fixed_step(dae, T, 4)
    sens = fixed_step(dae, T, 4, sensitivities=free)
    x, P = ca.MX.sym("x", dae.x.numel()), ca.MX.sym("p", len(p))
    extra = [period] if T is None else []
    exact = ca.Function("d", [x, P], [ca.jacobian(step(x, P, 0.3, U, *extra)[0], P)])(x0, p).full()
    S0 = np.zeros((dae.x.numel(), len(free)))
    x_end, S_end, res = sens(x0, S0, p, 0.3, U, *extra)
    np.testing.assert_allclose(x_end.full(), step(x0, p, 0.3, U, *extra)[0].full(), rtol=0, atol=1e-14)
    np.testing.assert_allclose(S_end.full(), exact, rtol=1e-9, atol=1e-12 * np.max(np.abs(exact)))
    assert float(res) < NEWTON_TOLERANCE
    # the incoming sensitivity is carried through: S0 = I adds dx_end/dx0 S0
    if dae.x.numel() == len(free):
        J_x = ca.Function("dx", [x, P], [ca.jacobian(step(x, P, 0.3, U, *extra)[0], x)])(x0, p).full()
        _, S_carried, _ = sens(x0, np.eye(len(free)), p, 0.3, U, *extra)
        np.testing.assert_allclose(S_carried.full(), exact + J_x, rtol=1e-9, atol=1e-12 * np.max(np.abs(exact)))


def test_sensitivities_of_an_unknown_parameter_are_refused():
    with pytest.raises(ValueError, match="sensitivities"):
        fixed_step(_bouc_wen(), 1e-3, 1, sensitivities=[2])
