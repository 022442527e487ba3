"""Tests of mrsuspension.simulation.stepper: the one kernel every consumer integrates with."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.simulation.stepper import Kernel, SimulationError, check_tolerances
from mrsuspension.simulation.simulator import time_grid
from mrsuspension.model.vehicle import QuarterCarModel


def _oscillator(omega=2 * math.pi, zeta=0.1):
    """x'' + 2 zeta w x' + w^2 x = w^2 u, with the velocity as an explicit algebraic signal."""
    t, x, z, u = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("v_signal"), ca.SX.sym("u")
    p = ca.SX.sym("w")
    ode = ca.vertcat(x[1], p ** 2 * (u - x[0]) - 2 * zeta * p * x[1])
    return ms.DAE(t=t, x=x, z=z, p=p, u=u, ode=ode, alg=z - x[1],
                  states=(ms.Variable("q", "m"), ms.Variable("qd", "m/s")),
                  algebraic=(ms.Variable("velocity", "m/s"),),
                  parameters=(ms.Parameter("w", omega, "1/s"),), inputs=(ms.Variable("u", "m"),))


def _oscillator_exact(omega, zeta, x0, u, t):
    """Free plus step response of the oscillator from x0 with constant u."""
    wd = omega * math.sqrt(1 - zeta ** 2)
    e0, v0 = x0[0] - u, x0[1]
    a, b = e0, (v0 + zeta * omega * e0) / wd
    decay = np.exp(-zeta * omega * t)
    q = u + decay * (a * np.cos(wd * t) + b * np.sin(wd * t))
    qd = decay * ((-zeta * omega) * (a * np.cos(wd * t) + b * np.sin(wd * t))
                  + (-a * wd * np.sin(wd * t) + b * wd * np.cos(wd * t)))
    return q, qd


@pytest.mark.parametrize("solver", ["idas", "cvodes"])
def test_kernel_restarts_are_exact_from_any_state(solver):
    """Each call starts from a moving state (nonzero derivative): the result
    equals the closed form to the tolerance, for any start time, and one
    integrator serves every call with the same output offsets."""
    omega, zeta = 2 * math.pi * 1.3, 0.1
    k = Kernel(_oscillator(omega, zeta), solver=solver, rtol=1e-10, atol=1e-12)
    x = np.array([0.3, -2.0])
    t0 = 0.0
    for u in (1.0, -0.5, 0.25, 2.0):
        t = t0 + 0.01 * np.arange(51)
        xs, zs, _ = k.integrate(t, x, [omega], [u])
        q, qd = _oscillator_exact(omega, zeta, x, u, t[1:] - t0)
        np.testing.assert_allclose(xs[0], q, rtol=0, atol=1e-8)
        np.testing.assert_allclose(xs[1], qd, rtol=0, atol=1e-7)
        np.testing.assert_allclose(zs[0], xs[1], rtol=0, atol=1e-7)  # the algebraic signal
        x, t0 = xs[:, -1], t[-1]
    assert len(k._integrators) == 1  # one integrator for every start time


def _stiffening_oscillator():
    """x'' = f - 2 zeta w x', with a hardening spring force f defined only
    implicitly: f + f^3 / F^2 = w^2 (u - x)."""
    t, x, f, u = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("f"), ca.SX.sym("u")
    p = ca.SX.sym("w")
    big = 4.0
    return ms.DAE(t=t, x=x, z=f, p=p, u=u, ode=ca.vertcat(x[1], f - 0.2 * p * x[1]),
                  alg=f + f ** 3 / big ** 2 - p ** 2 * (u - x[0]),
                  states=(ms.Variable("q", "m"), ms.Variable("qd", "m/s")),
                  algebraic=(ms.Variable("f", "m/s2"),),
                  parameters=(ms.Parameter("w", 2 * math.pi, "1/s"),), inputs=(ms.Variable("u", "m"),)), big


def test_implicit_algebraic_variables_are_idas_unknowns_and_agree_with_scipy():
    """An algebraic variable with no explicit form stays an IDAS unknown
    (started by Newton); states and the variable agree with scipy on the
    same equations, the force found by numpy's cubic roots."""
    dae, big = _stiffening_oscillator()
    assert dae.explicit_algebraic() is None
    omega = 2 * math.pi
    k = Kernel(dae, rtol=1e-10, atol=1e-12, suppress_algebraic=False)
    assert k._solver_z
    with pytest.raises(ValueError, match="implicit"):
        Kernel(dae, solver="cvodes")

    def force(q, u):
        r = np.roots([1 / big ** 2, 0.0, 1.0, -omega ** 2 * (u - q)])
        return float(r[np.argmin(abs(r.imag))].real)  # the one real root: f + f^3/F^2 is monotone

    x, t0 = np.array([0.5, -1.0]), 0.0
    for u in (0.0, 1.0):  # the second call restarts from a moving state
        t = t0 + 0.01 * np.arange(101)
        xs, zs, _ = k.integrate(t, x, [omega], [u], z0=[0.0])
        ref = solve_ivp(lambda _, y: [y[1], force(y[0], u) - 0.2 * omega * y[1]], (t0, t[-1]), x,
                        method="DOP853", t_eval=t[1:], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(xs, ref.y, rtol=0, atol=1e-7)
        np.testing.assert_allclose(zs[0], [force(q, u) for q in ref.y[0]], rtol=0, atol=1e-6)
        x, t0 = xs[:, -1], t[-1]


def test_kernel_at_tight_tolerances_from_a_moving_state():
    """From a moving state at tight tolerances the kernel's start is
    consistent and meets the closed form. An IDAS started inconsistently
    (CasADi's xdot = 0 without calc_ic) fails there, which shows the start
    matters; CasADi's calc_ic would also work, at a Newton solve per call."""
    omega = 2 * math.pi * 1.3
    dae = _oscillator(omega, 0.1)
    k = Kernel(dae, rtol=1e-12, atol=1e-14)
    x0 = np.array([0.0, 5.0])
    xs, _, _ = k.integrate(np.linspace(0, 0.5, 11), x0, [omega], [0.0])
    q, _ = _oscillator_exact(omega, 0.1, x0, 0.0, np.linspace(0, 0.5, 11)[1:])
    np.testing.assert_allclose(xs[0], q, rtol=0, atol=1e-10)
    plain = ca.integrator("plain", "idas", dae.casadi_dict(), 0.0, np.linspace(0, 0.5, 11)[1:].tolist(),
                          {"reltol": 1e-12, "abstol": 1e-14, "calc_ic": False})
    with pytest.raises(RuntimeError):
        plain(x0=x0, z0=[5.0], p=[omega], u=0.0)


def test_step_function_equals_integrate_and_composes(car, spencer):
    """The graph form of one restarted interval (for closed loops) gives the
    same states as the numeric path, and mapaccum repeats it."""
    model = QuarterCarModel(car, spencer, ms.bump())
    dae = model.on_road(ms.bump())
    k = Kernel(dae, rtol=1e-8, atol=1e-11)
    eq = model.equilibrium(0.5)
    p = np.r_[dae.parameter_vector()]
    x, z = eq["x"], eq["z"]
    step = k.step_function(1e-3)
    cmds = 0.5 + 0.5 * np.sin(np.arange(20))
    xs_num = []
    xa, za = x, z
    for i, c in enumerate(cmds):
        xx, zz, _ = k.integrate(np.array([i * 1e-3, (i + 1) * 1e-3]), xa, p, [c], za)
        xa, za = xx[:, -1], zz[:, -1]
        xs_num.append(xa)
    many = step.mapaccum("loop", cmds.size, [0, 1], [0, 1])
    X, _ = many(x, z, np.tile(p[:, None], (1, cmds.size)), 1e-3 * np.arange(cmds.size).reshape(1, -1),
                cmds.reshape(1, -1))
    np.testing.assert_allclose(np.asarray(X), np.array(xs_num).T, rtol=1e-12, atol=1e-15)


def test_failure_reports_the_time_it_stopped_at():
    """The solver's report counts from the start of the call; the error says the run's time."""
    t, x, p = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("p")
    # finite-time blow-up at t = 1/x0 = 0.5 s from x0 = 2: x' = x^2
    dae = ms.DAE(t=t, x=x, z=ca.SX(0, 1), p=p, u=ca.SX(0, 1), ode=x * x, alg=ca.SX(0, 1),
                 states=(ms.Variable("x", "1"),), algebraic=(), parameters=(ms.Parameter("p", 0.0),), inputs=())
    k = Kernel(dae, rtol=1e-8, atol=1e-10)
    with pytest.raises(SimulationError) as info:
        k.integrate(10.0 + np.linspace(0, 1, 11), [2.0], [0.0], [])
    err = info.value
    assert err.status.startswith("IDA_")
    assert 10.45 < err.t_failed < 10.5 + 1e-6, err.t_failed
    assert f"t = {err.t_failed:.6g} s" in str(err)


@pytest.mark.parametrize("rtol, atol, steps, match", [
    (0.0, 1e-9, 10, "rtol"), (1e-16, 1e-9, 10, "tolerances below double precision"), (math.nan, 1e-9, 10, "rtol"),
    (-1.0, 1e-9, 10, "rtol"), (1e-6, 1e-200, 10, "atol"), (1e-6, math.inf, 10, "atol"), (1e-6, 1e-9, 0, "max_steps"),
    (1e-6, 1e-9, 2.5, "max_steps"), (True, 1e-9, 10, "rtol"), (1e-6, 1e-9, True, "max_steps"),
])
def test_check_tolerances(rtol, atol, steps, match):
    with pytest.raises(ValueError, match=match):
        check_tolerances(rtol, atol, steps)


def test_check_tolerances_takes_numpy_numbers():
    assert check_tolerances(np.float32(1e-6), np.float64(1e-9), np.int64(100)) == pytest.approx((1e-6, 1e-9, 100))


def test_memoryless_model_is_evaluated():
    d = ms.damper("passive", {"c": 1000.0})
    from mrsuspension.simulation.hysteresis import damper_dae, sine_stroke
    k = Kernel(damper_dae(d, sine_stroke(0.01, 1.0)))
    t = np.linspace(0, 1, 11)
    _, z, _ = k.integrate(t, [], [1000.0], [0.0])
    np.testing.assert_allclose(z[0], 1000.0 * 0.01 * 2 * math.pi * np.cos(2 * math.pi * t[1:]), rtol=1e-12)


# -- through simulate: any number of command changes -----------------------------------

def _filter_exact(cmd, eta, dt, u0):
    a = math.exp(-eta * dt)
    u = np.empty(cmd.size)
    u[0] = u0
    for k in range(cmd.size - 1):
        u[k + 1] = u[k] * a + cmd[k] * (1 - a)
    return u


def test_a_command_changing_at_every_sample_is_integrated_exactly(car, spencer):
    """1000 changes at the default tolerances: Spencer's filter u' = -eta (u - c)
    under a zero-order hold has the exact recursion u[k+1] = u[k] a + c[k] (1 - a).
    Before the kernel, CasADi's own continuation across the changes gave
    1.4e-4 V here; each change is now a restart from the exact state."""
    model = QuarterCarModel(car, spencer, ms.bump(start=0.1))
    t = time_grid(1.0, 1e-3)
    cmd = 1.0 + np.sin(2 * math.pi * 3.0 * t)
    r = ms.simulate(model, t=t, command=cmd)
    assert r.stats["segments"] == 1000  # one per sample: every change is a restart
    u = _filter_exact(cmd, spencer.parameters["eta"].value, 1e-3, cmd[0])
    err = np.max(np.abs(r["u_filtered"] - u))
    assert err < 3e-5, err  # 10-20 rtol: the global error of restarted BDF; measured 1.3e-5 V


def test_changes_after_a_time_leave_every_result_before_it_unchanged(car, spencer):
    """Causality to the last bit: the solver takes the same steps up to t1 whether
    the run changes its command at t1 or not."""
    model = QuarterCarModel(car, spencer, ms.bump(start=0.1))
    t = time_grid(1.5, 1e-3)
    base = ms.simulate(model, t=t, command=0.5)
    later = ms.simulate(model, t=t, command=np.where(t >= 1.0, 2.0, 0.5))
    before = t < 1.0
    for name in ("z_b", "z", "u_filtered", "damper_force"):
        np.testing.assert_array_equal(later[name][before], base[name][before])
        # at t1 one run stops its last step there, the other interpolates: they
        # agree to the tolerance (rtol 1e-6, atol 1e-9)
        b = base[name][1000]
        assert abs(later[name][1000] - b) < 10 * (1e-6 * abs(b) + 1e-9), name
    assert np.max(np.abs(later["mr_force"][~before] - base["mr_force"][~before])) > 10


def test_chunked_run_matches_an_independent_scipy_integration(car, spencer):
    """A run longer than one kernel call (2048 samples): the chunk restarts are
    exact, against scipy's Radau on the same equations at tight tolerance."""
    from reference import quarter_car_scipy  # noqa: F401  (shared reference helpers)

    road = ms.random_road(seed=2)
    model = QuarterCarModel(car, spencer, road)
    res = ms.simulate(model, duration=5.0, dt=1e-3, command=1.0, rtol=1e-9, atol=1e-12)
    assert res.stats["calls"] >= 3
    p, q = car.parameters.valuesdict(), spencer.parameters.valuesdict()
    eps = spencer.smoothing
    # |z| smoothed as the damper smooths it (sqrt(z^2 + eps_z^2), eps_z 1e-6 of the z bound),
    # written out: the reference does not take the library's helpers
    eps_z = 1e-6 * (q["A"] / (q["beta"] + q["gamma"])) ** (1.0 / q["n"])

    def rhs(tt, y):
        zb, vb, zw, vw, z, yy, uf = y
        zr, zv = road(tt)
        d, dv = zb - zw, vb - vw
        alpha, c0, c1 = q["alpha_a"] + q["alpha_b"] * uf, q["c0a"] + q["c0b"] * uf, q["c1a"] + q["c1b"] * uf
        ydot = (alpha * z + c0 * dv + q["k0"] * (d - yy)) / (c0 + c1)
        qq = dv - ydot
        az = math.sqrt(z * z + eps_z * eps_z)
        zdot = -q["gamma"] * qq * math.tanh(qq / eps) * az ** (q["n"] - 1) * z - q["beta"] * qq * az ** q["n"] \
            + q["A"] * qq
        f = c1 * ydot + q["k1"] * (d - q["x0"]) + p["c_b"] * dv
        tyre = p["k_w"] * (zr - zw) + p["c_w"] * (zv - vw)
        return [vb, (-p["k_b"] * d - f) / p["m_b"], vw, (p["k_b"] * d + f + tyre) / p["m_w"], zdot, ydot,
                -q["eta"] * (uf - 1.0)]

    y0 = [res.states[n][0] for n in res.states]
    sol = solve_ivp(rhs, (0.0, 5.0), y0, t_eval=res.t, method="LSODA", rtol=1e-11, atol=1e-14)
    assert sol.success
    zb = sol.y[0]
    assert np.max(np.abs(res["z_b"] - zb)) < 1e-6 * np.ptp(zb), np.max(np.abs(res["z_b"] - zb))


def test_batched_one_sample_segments_equal_one_by_one(car, spencer, monkeypatch):
    """A command changing at every sample runs in blocks inside CasADi; the
    numbers are those of integrating each interval on its own."""
    from mrsuspension.simulation import simulator as sim

    model = QuarterCarModel(car, spencer, ms.bump(start=0.1))
    t = time_grid(0.6, 1e-3)
    cmd = 1.0 + np.sin(2 * math.pi * 3.0 * t)
    batched = ms.simulate(model, t=t, command=cmd)
    assert batched.stats["batched_intervals"] >= 500
    monkeypatch.setattr(sim, "_BLOCKS", ())
    single = ms.simulate(model, t=t, command=cmd)
    assert "batched_intervals" not in single.stats and single.stats["calls"] == 600
    for name in ("z_b", "v_w", "z", "u_filtered", "damper_force", "tyre_force", "mr_force"):
        # the same integrator and inputs: rounding only (the shift is added in CasADi or numpy)
        scale = np.max(np.abs(single[name]))
        np.testing.assert_allclose(batched[name], single[name], rtol=0, atol=1e-12 * scale, err_msg=name)


def test_a_failure_inside_a_batch_says_when(car, spencer):
    model = QuarterCarModel(car, spencer, ms.bump(start=0.1))
    t = time_grid(0.6, 1e-3)
    cmd = 1.0 + np.sin(2 * math.pi * 3.0 * t)
    with pytest.raises(SimulationError) as info:
        ms.simulate(model, t=t, command=cmd, max_steps=4)
    assert info.value.status.endswith("TOO_MUCH_WORK")
    assert 0.0 < info.value.t_failed < 1e-3  # the first interval already needs more steps
