"""MPC weights as tuning parameters: the QP's derivative on its active set,
the terminal cost's by the Riccati equation, chained through the loop."""

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.mpc import MPCWeights, held_solve, mpc, mpc_law, reweighted
from mrsuspension.control.registry import controller_by_name
from mrsuspension.control.tuning import LQR_WEIGHTS, TUNABLE_METRICS, loop_gradient, tune

WEIGHTS = list(LQR_WEIGHTS)


def _box_qp(H, g, lo, hi):
    """The box QP's solution by daqp (an active-set solver independent of the C)."""
    n = H.shape[0]
    qp = ca.conic("box", "daqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity(0, n)})
    return np.asarray(qp(h=H, g=g, lbx=lo, ubx=hi)["x"]).ravel()


def test_held_set_derivative_equals_finite_differences_of_the_qp_solution():
    # a random SPD problem with bounds active on both sides; the formula's
    # derivative (the active set taken from the solution) against central
    # differences of the solution itself, re-solved
    rng = np.random.default_rng(3)
    n, lo, hi = 12, -1.0, 1.0
    Z = rng.normal(size=(n, n))
    H = Z @ Z.T + n * np.eye(n)
    # the unconstrained minimiser far out on both sides for some, inside for the others
    target = np.r_[3.0, 3.0, 3.0, -3.0, -3.0, -3.0, rng.uniform(-0.3, 0.3, n - 6)]
    g = -H @ target + rng.normal(size=n)
    dH = rng.normal(size=(n, n))
    dH = dH + dH.T
    dg = rng.normal(size=n) * 10.0
    x = _box_qp(H, g, lo, hi)
    held = np.where(x <= lo + 1e-9, -1.0, np.where(x >= hi - 1e-9, 1.0, 0.0))
    assert (held == -1).sum() >= 2 and (held == 1).sum() >= 2 and (held == 0).sum() >= 2
    Hs, gs, t = ca.SX.sym("H", n, n), ca.SX.sym("g", n), ca.SX.sym("t")
    xs = held_solve(Hs + t * ca.DM(dH), gs + t * ca.DM(dg), ca.SX(lo), ca.SX(hi), ca.DM(held))
    f = ca.Function("f", [Hs, gs, t], [xs, ca.jacobian(xs, t)])
    value, slope = (np.asarray(v).ravel() for v in f(H, g, 0.0))
    assert np.max(np.abs(value - x)) < 1e-8  # the formula's value is the solution (daqp's tolerance)
    assert np.max(np.abs(slope)) > 0.1
    assert np.all(slope[held != 0] == 0.0)  # held forces stay on their bounds
    for h in (1e-4, 1e-5, 1e-6):
        fd = (_box_qp(H + h * dH, g + h * dg, lo, hi) - _box_qp(H - h * dH, g - h * dg, lo, hi)) / (2 * h)
        assert np.max(np.abs(fd - slope)) <= 1e-6 * np.max(np.abs(slope)), (h, fd, slope)


def test_terminal_cost_derivative_equals_central_differences_of_the_riccati_solution(setting):
    car, _ = setting
    w = MPCWeights(mpc(car))
    P, dP = w.terminal({})
    assert np.allclose(P, w.controller.model.P, rtol=1e-10, atol=0)
    for i, out in enumerate(w.outputs):
        w0 = w.weights0[out]
        for h in (1e-4, 1e-5):
            up, _ = w.terminal({out: w0 * math.exp(h)})
            down, _ = w.terminal({out: w0 * math.exp(-h)})
            fd = (up - down) / (2 * h)
            assert np.max(np.abs(fd - dP[i])) <= 1e-5 * np.max(np.abs(dP[i])), (out, h)
        assert np.max(np.abs(dP[i])) > 1e-3 * np.max(np.abs(P))  # every weight moves P


def test_linearized_qp_node_is_the_mpcs_solution_with_the_held_sets_derivative(setting):
    # the C node of the tuner's loop against the built MPC at other weights
    # (daqp) and against the formula's derivative written out (held_solve)
    car, _ = setting
    base = mpc(car)
    w = MPCWeights(base)
    weights = {"body_acceleration": 3.0, "tyre_deflection": 1.0e4}
    other = reweighted(base, weights)
    th, _ = w.theta(weights)
    H, _ = w.qp(th)
    assert np.max(np.abs(H - other._H * base._obj_scale / other._obj_scale)) < 1e-12
    needs = ("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity", "suspension_velocity")
    lin = w.linearization(needs, w.names)
    N, nt = base.horizon, len(w.names)
    qs, ts, bs, hs = ca.SX.sym("q", 4), ca.SX.sym("t", nt), ca.SX.sym("b", 2), ca.SX.sym("h", N)
    Hs, Gs = w.qp(ts)
    xh = held_solve(Hs, ca.mtimes(Gs, qs), bs[0], bs[1], hs)
    ref = ca.Function("ref", [qs, ts, bs, hs], [ca.jacobian(xh, ca.vertcat(qs, ts))])
    rng = np.random.default_rng(0)
    on_bound = 0
    for _ in range(60):
        q = rng.normal(size=4) * np.array([0.01, 0.1, 0.002, 0.3])
        v = float(rng.normal()) * 0.2
        force, info = other.step(q, v)
        out = np.asarray(lin([*q, v], th, np.zeros(5))).ravel()
        x0, J = out[:N], out[N:N + N * (4 + nt)].reshape(4 + nt, N).T
        assert np.max(np.abs(x0 * 1000.0 - info["forces"])) < 1e-6  # N; daqp's tolerance
        lo, hi = (0.0, 1.6) if v >= 0 else (-1.6, 0.0)
        held = np.where(x0 <= lo, -1.0, np.where(x0 >= hi, 1.0, 0.0))
        on_bound += bool(np.any(held))
        Jr = np.asarray(ref(q, th, [lo, hi], held))
        assert np.max(np.abs(J - Jr)) <= 1e-12 * np.max(np.abs(Jr))
    assert on_bound > 20


def test_loop_gradient_by_the_mpc_weights_equals_central_differences(setting):
    # mpc+ideal: the MPC's forces on the ideal device, no switching layer; the
    # QP's solution is continuous with kinks where the active set changes,
    # which steps this small cross at few samples (measured: 2e-8 to 2e-6
    # relative at 1e-4 and 1e-5)
    car, mr = setting
    c, plant = controller_by_name("mpc+ideal", car, mr)
    road = ms.iso8608("C", 20.0, seed=2)
    g = loop_gradient(car, plant, c, road, duration=1.0, parameters=WEIGHTS)
    base = closed_loop(car, plant, c, road, duration=1.0).metrics
    for k in TUNABLE_METRICS:
        assert g[k][0] == pytest.approx(base[k], rel=1e-10)
    source = c.system.source

    def run(weights):
        return closed_loop(car, plant, replace(c, system=mpc_law(reweighted(source, weights))), road,
                           duration=1.0).metrics
    for j, name in enumerate(WEIGHTS):
        out = LQR_WEIGHTS[name][0]
        w0 = source.design.weights[out]
        for h in (1e-4, 1e-5):  # in log w
            up, down = run({out: w0 * math.exp(h)}), run({out: w0 * math.exp(-h)})
            for k in TUNABLE_METRICS:
                fd = (up[k] - down[k]) / (2 * h)
                ad = g[k][1][j] * w0  # per unit of log w
                assert ad != 0.0
                assert abs(fd - ad) <= 5e-6 * abs(ad), (name, k, h, fd, ad)


def test_mpc_sfm_weights_tune_end_to_end_and_the_result_is_their_mpc(setting):
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(2)]
    names = ["w_body_acceleration", "w_suspension_deflection"]
    r = tune(car, mr, "mpc+sfm", roads, "comfort", parameters=names, duration=1.0, smoothing=[30.0], max_iter=8)
    assert r.objective["tuned_exact"] <= r.objective["initial"]
    assert r.gradient_evaluations >= 1
    tuned = {n: r.parameters[n]["tuned"] for n in names}
    for n in names:
        p = r.parameters[n]
        assert p["min"] <= p["tuned"] <= p["max"] and p["unit"] == LQR_WEIGHTS[n][1]
    design = r.controller.system.source.design
    assert r.controller.name == "mpc+sfm"
    if r.objective["tuned_exact"] < r.objective["initial"]:  # (not the start kept)
        for n in names:
            assert design.weights[LQR_WEIGHTS[n][0]] == pytest.approx(tuned[n], rel=1e-12)
    assert design.weights["tyre_deflection"] == mpc(car).design.weights["tyre_deflection"]  # not tuned
    again = np.mean([closed_loop(car, mr, r.controller, road, duration=1.0).metrics["body_acceleration_wk_rms"]
                     for road in roads])
    assert r.objective["tuned_exact"] == pytest.approx(again, rel=1e-12)


def test_mpc_tuning_refusals(setting):
    car, mr = setting
    road = [ms.iso8608("C", 20.0, seed=0)]
    with pytest.raises(ValueError, match="not tuned"):
        tune(car, mr, "mpc-preview+sfm", road)
    with pytest.raises(ValueError, match="not tuned"):
        tune(car, mr, "mpc-control+sfm", road)
    with pytest.raises(ValueError, match="MPC weights"):
        tune(car, mr, "mpc+sfm", road, parameters=["c_sky"])
    with pytest.raises(ValueError, match="MPC design weight"):
        tune(car, mr, "mpc+sfm", road, parameters={"w_body_acceleration": (2.0, 10.0)})


def test_mpc_sfm_tunes_on_its_defaults(setting):
    """``tune --controller mpc+sfm`` on its defaults (k, three seeds of 3 s
    of ISO C) ended with Error_In_Step_Computation, exit 1: Ipopt ran on
    towards k = 0, where all of SFM's levels switch through one steep tanh
    and the 10 N loop's sensitivities grow 1e50-fold over a run. Now it
    succeeds, its result the exact law's at the tuned k and better than the
    start. (It settles on the plateau the exact objective has for k between
    0.05 and 1, 0.7202-0.7219 m/s2, as a local method from k = 1 does; the
    grid's minimum is at k = 0, 0.7087 m/s2: the fallback from such an
    unstable stage is tested on modified-skyhook+hsf in test_tuning.)"""
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(3)]
    r = tune(car, mr, "mpc+sfm", roads)
    assert r.success, r.message
    assert list(r.parameters) == ["k"]
    base, _ = controller_by_name("mpc+sfm", car, mr)

    def exact(k):
        return np.mean([closed_loop(car, mr, base.with_values(k=k), road, duration=3.0)
                        .metrics["body_acceleration_wk_rms"] for road in roads])
    k = r.parameters["k"]["tuned"]
    assert r.objective["tuned_exact"] == pytest.approx(exact(k), rel=1e-12)
    assert r.objective["tuned_exact"] < r.objective["initial"] == pytest.approx(exact(1.0), rel=1e-12)