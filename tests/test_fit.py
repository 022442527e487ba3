"""Tests of mrsuspension.identify.fitting: damper parameters fitted to measured force."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.identify.data import DatasetError, sine_tests
from mrsuspension.identify.synthetic import synthetic
from mrsuspension.identify.fitting import FitError, FitResult, default_start, fit, fit_start, nrmse, predict
from mrsuspension.identify.solver import CONVERGED, held_by_bounds, step_in_stderr
from mrsuspension.model.parameters import ParameterError

SHAPE = ["A", "n", "eta", "x0", "f0", "gamma", "beta", "k0", "c1a", "c1b", "k1"]
SUCCEEDED = {"Solve_Succeeded", "Solved_To_Acceptable_Level", CONVERGED}


@pytest.fixture(scope="module")
def tests_v(spencer):
    """Two synthetic tests of Spencer's damper (0 and 2 V), 5 N of noise."""
    return [synthetic(spencer, amplitude=0.01, frequency=2.0, command=c, cycles=2, step=1e-3, noise=5.0, seed=k)
            for k, c in enumerate([0.0, 2.0])]


@pytest.fixture(scope="module")
def recovered(spencer, tests_v):
    true = spencer.parameters.valuesdict()
    start = {k: v * (1.3 if k in ("c0a", "alpha_a", "alpha_b", "c0b") else 1.0) for k, v in true.items()}
    return fit("modified-bouc-wen", tests_v, start=start, fix=SHAPE)


def test_a_fit_recovers_the_parameters_that_made_the_data(spencer, recovered):
    """From 30 % off, the four force-scale parameters come back within four
    standard errors and 2 % of the values that generated the data, and the
    fit's NRMSE is the noise's (5 N against the tests' force spread)."""
    r = recovered
    assert r.success and r.free == ["c0a", "c0b", "alpha_a", "alpha_b"]
    true = spencer.parameters.valuesdict()
    for k in r.free:
        assert abs(r.values[k] - true[k]) < 4 * r.stderr[k] + 1e-9, (k, r.values[k], true[k], r.stderr[k])
        assert r.values[k] == pytest.approx(true[k], rel=0.02)
    for d in r.datasets:
        noise_only = 100 * 5.0 / np.std(d.force)
        assert r.nrmse[d.name] == pytest.approx(noise_only, rel=0.25)


def test_the_result_carries_statistics_and_a_report(recovered):
    r = recovered
    assert isinstance(r, FitResult)
    c = r.correlation
    np.testing.assert_allclose(c, c.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(c), 1.0, atol=1e-9)
    assert all(r.stderr[k] > 0 for k in r.free)
    text = r.report()
    for k in r.free:
        assert k in text
    assert r.success and r.status in text and "(held)" in text
    assert r.iterations > 0 and r.wall_time > 0
    assert r.damper.command.unit == "V"  # the data's unit


def test_a_fit_simulates_each_point_once_and_predicts_from_its_own_simulation(spencer, tests_v, monkeypatch):
    """Each simulation of a fit is at a point no other simulation of it was
    at (to 1e-12), and the fit's prediction needs no simulation of its own.
    Before: Ipopt's second-order correction recomputed every first rejected
    trial point to within rounding (1e-15: the fit has no constraints to
    correct) and the fit simulated it again, and the prediction at the
    optimum was one more simulation. The prediction is still the fitted
    damper's: predict() of it gives the same force. The case has rejected
    trial points (more simulations than iterations), so the line search's
    path is exercised."""
    from mrsuspension.identify import fitting as mfit
    from mrsuspension.identify import problem
    points, plain = [], []
    run_all = mfit.run_all

    def counted(sims, p, free):
        (points if free is not None else plain).append(np.array(p, dtype=float))
        return run_all(sims, p, free)

    monkeypatch.setattr(mfit, "run_all", counted)
    monkeypatch.setattr(problem, "run_all", counted)
    true = spencer.parameters.valuesdict()
    start = {k: v * (1.3 if k in ("c0a", "c0b", "alpha_a", "alpha_b", "gamma") else 1.0) for k, v in true.items()}
    r = fit("modified-bouc-wen", tests_v, start=start)
    assert r.success
    assert len(points) > r.iterations + 2  # the start, every iterate, the optimum on its bounds, and rejected trials
    P = np.array(points)
    for i in range(len(P)):
        same = np.all(np.abs(P[i + 1:] - P[i]) <= 1e-12 * np.abs(P[i]), axis=1)
        assert not np.any(same), f"simulation {i} repeated as {i + 1 + np.flatnonzero(same)}"
    assert not plain
    monkeypatch.setattr(mfit, "run_all", run_all)
    monkeypatch.setattr(problem, "run_all", run_all)
    again = predict(r.damper, tests_v)
    for k, d in enumerate(tests_v):
        assert np.max(np.abs(r.prediction.force[k] - again.force[k])) < 1e-9 * np.std(d.force)
        assert r.nrmse[d.name] == pytest.approx(again.nrmse[d.name], rel=1e-9)


def test_the_starts_scaling_simulation_serves_the_first_iterate(spencer, tests_v, monkeypatch):
    """A parameter starting at 0 is scaled by its column at the start
    (_scale_zero_starts), which changes the coordinates but not the point:
    the residual and Jacobian the fit then uses at the start are, bit for
    bit, those of a new simulation in the new scaling, without one."""
    from mrsuspension.identify import fitting as mfit
    from mrsuspension.identify import problem
    seen, runs = {}, []
    scale, run_all = mfit._scale_zero_starts, mfit.run_all

    def counted(sims, p, free):
        runs.append(1)
        return run_all(sims, p, free)

    def kept(ls, p0, free_idx, scales, *rest):
        before = scales.copy()
        scale(ls, p0, free_idx, scales, *rest)
        theta = problem.to_theta(p0[free_idx], scales)
        r, J, _ = ls.at(theta)
        seen.update(before=before, after=scales.copy(), runs=len(runs), r=r.copy(), J=J.copy())
        fresh = problem.LeastSquares(ls.sims, ls.masks, ls.p0, ls.free, scales.copy())
        seen["fresh"] = fresh.at(theta)

    monkeypatch.setattr(mfit, "run_all", counted)
    monkeypatch.setattr(problem, "run_all", counted)
    monkeypatch.setattr(mfit, "_scale_zero_starts", kept)
    fit("bingham", tests_v, start={"c0": 3000.0, "fc": 500.0, "f0": 0.0}, max_iter=1)
    assert not np.array_equal(seen["before"], seen["after"])  # f0 was rescaled
    assert seen["runs"] == 1  # the scaling's own simulation, and no other
    r, J, _ = seen["fresh"]
    assert np.array_equal(seen["r"], r) and np.array_equal(seen["J"], J)


def test_a_parameter_its_bound_holds_is_found():
    """Ipopt ends a parameter pressed on its bound a little inside it (k0 =
    1.4e-11 N/m was seen in a preset; f0 = 0.0013 N for a bound at 0 with a
    3 N standard error). Within a hundredth of its conditional standard error
    ``s / |J_i|``, with the gradient pressing it on the bound, it is held (and
    the fit puts it on the bound: the next test); farther, or pressed away, or
    with an infinite bound, it is not."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(400, 4))
    r = rng.normal(scale=0.1, size=400)
    g = J.T @ r
    s = math.sqrt(float(r @ r) / (400 - 4))
    near = 1e-2 * s / np.linalg.norm(J, axis=0)
    theta = np.ones(4)
    lbx, ubx = np.full(4, -np.inf), np.full(4, np.inf)
    # g > 0: the cost falls as the parameter falls, so a lower bound holds it
    # 0: half its tolerance from the bound it is pressed on; 1: twice its
    # tolerance; 2: as near, but the bound on the other side; 3: no bound
    for i, d, pressed in ((0, 0.5, True), (1, 2.0, True), (2, 0.5, False)):
        if (g[i] > 0) == pressed:
            lbx[i] = theta[i] - d * near[i]
        else:
            ubx[i] = theta[i] + d * near[i]
    lower, upper = held_by_bounds(theta, r, J, lbx, ubx)
    np.testing.assert_array_equal(lower | upper, [True, False, False, False])
    np.testing.assert_array_equal(lower[0], g[0] > 0)  # held by the bound it is pressed on


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["lower", "upper"])
def test_a_fit_ends_a_weakly_pressed_parameter_on_its_bound(side):
    """Bingham's offset f0 bounded below by 0 where the data's offset is
    negative (the reviewer's case: the fit had ended at f0 = 0.0013 N), and
    the mirror case, bounded above by 0 where it is positive: the fit ends
    with f0 = 0 exactly, reported as at its bound. Without being put on the
    bound the fits end at f0 = 6.7e-5 N and -5.0e-5 N (measured by skipping
    that step). The other parameters are left where the fit converged: a fit
    from the result with f0 held at 0 stops before its first iteration
    (measured: it moved them by 1e-13 standard errors; with them moved by a
    relative 1e-5 while f0 was put on its bound, it took two iterations)."""
    from mrsuspension.dampers import CommandSpec, damper
    true = {"c0": 1300.0, "fc": 100.0, "fc_b": 120.0, "f0": -0.5 * side}
    d = damper("bingham", true, command=CommandSpec("voltage", 0.0, 2.0), name="true-bingham")
    tests = [synthetic(d, amplitude=0.01, frequency=1.5, command=c, cycles=2, noise=5.0, seed=21 + k)
             for k, c in enumerate((0.0, 2.0))]
    bounds = (0.0, 10.0) if side > 0 else (-10.0, 0.0)
    r = fit("bingham", tests, start={**true, "f0": 1.0 * side}, bounds={"f0": bounds})
    assert r.success and r.values["f0"] == 0.0 and r.at_bound == ["f0"]
    line = next(ln for ln in r.report().splitlines() if ln.startswith("f0 "))
    assert "at bound" in line
    again = fit("bingham", tests, start=r.damper, fix={"f0": 0.0})
    assert again.success and again.iterations == 0 and again.free == ["c0", "fc", "fc_b"], again.status
    for k in again.free:
        assert abs(again.values[k] - r.values[k]) < 1e-9 * r.stderr[k], (k, again.values[k], r.values[k])


def test_the_report_marks_a_parameter_on_its_bound(recovered):
    """A parameter that ends on its bound has the standard error of an
    unconstrained estimate, not a relative error: the report says so."""
    import dataclasses
    k = recovered.free[0]
    on_bound = dataclasses.replace(recovered, values={**recovered.values, k: 0.0}, at_bound=[k])
    line = next(ln for ln in on_bound.report().splitlines() if ln.startswith(k + " "))
    assert "at bound" in line and "%" not in line
    assert recovered.at_bound == [] and "at bound" not in recovered.report()


def test_the_stopping_test_measures_the_gauss_newton_step_in_standard_errors():
    """On a linear least-squares problem the Gauss-Newton step from any
    point is the way to the optimum: its length in standard errors is
    ``sqrt(d' J'J d / s^2)``, zero at the optimum. A parameter pressed on
    its bound by the gradient does not count; an infinite bound holds
    nothing (a bug caught: ``theta - (-inf) <= inf`` held every parameter
    with an infinite lower bound and stopped a fit 30 % above its optimum)."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(200, 3))
    y = J @ np.array([1.0, -2.0, 0.5]) + rng.normal(scale=0.1, size=200)
    best = np.linalg.lstsq(J, y, rcond=None)[0]
    inf = np.full(3, np.inf)
    s2 = float(np.sum((J @ best - y) ** 2)) / (200 - 3)
    assert step_in_stderr(best, J @ best - y, J, -inf, inf) < 1e-9
    d = np.array([0.01, 0.0, -0.02])
    off = best + d
    r = J @ off - y
    dof_s2 = float(r @ r) / (200 - 3)
    assert step_in_stderr(off, r, J, -inf, inf) == pytest.approx(math.sqrt(d @ J.T @ J @ d / dof_s2), rel=1e-9)
    assert dof_s2 > s2
    # the first parameter on its lower bound, the gradient pushing it down: not counted
    lb = np.array([off[0], -np.inf, -np.inf])
    g = J.T @ r
    assert g[0] > 0
    J2 = J[:, 1:]
    U = np.linalg.svd(J2, full_matrices=False)[0]
    assert step_in_stderr(off, r, J, lb, inf) == pytest.approx(math.sqrt(np.sum((U.T @ r) ** 2) / dof_s2), rel=1e-9)


def test_the_fits_own_stopping_test_ends_at_ipopts_optimum(spencer, tests_v, recovered, monkeypatch):
    """The stopping test ends the fit where Ipopt's own tolerance would have
    (it is switched off here): the parameters agree within a twentieth of a
    standard error, the cost to 1e-6."""
    import mrsuspension.identify.solver as solver
    true = spencer.parameters.valuesdict()
    start = {k: v * (1.3 if k in ("c0a", "alpha_a", "alpha_b", "c0b") else 1.0) for k, v in true.items()}
    monkeypatch.setattr(solver, "STEP_TOLERANCE", 0.0)
    tight = fit("modified-bouc-wen", tests_v, start=start, fix=SHAPE)
    assert tight.status != CONVERGED and tight.success
    assert recovered.iterations <= tight.iterations
    for k in recovered.free:
        assert abs(recovered.values[k] - tight.values[k]) < 0.05 * tight.stderr[k], k
    assert recovered.nrmse_overall == pytest.approx(tight.nrmse_overall, rel=1e-6)


def test_a_prediction_does_not_depend_on_the_datas_sampling_step(spencer):
    """The same test at 1 ms and decimated to 5 ms: the model is integrated
    on its own internal step (the stroke interpolated between samples), so
    the predicted force at the common times agrees to 0.5 % of its range."""
    d1 = synthetic(spencer, amplitude=0.01, frequency=2.0, command=1.0, cycles=2, step=1e-3)
    d5 = d1.decimated(5)
    f1 = predict(spencer, d1).force[0]
    f5 = predict(spencer, d5).force[0]
    assert np.max(np.abs(f1[::5] - f5)) < 5e-3 * np.ptp(f1)


def test_the_prediction_of_the_true_model_is_the_data(spencer):
    """Noise-free synthetic data (integrated by the adaptive kernel) and the
    fit's fixed-step prediction of the same model: NRMSE below 0.5 %."""
    d = synthetic(spencer, amplitude=0.01, frequency=2.0, command=1.0, cycles=2, step=1e-3)
    assert predict(spencer, d).nrmse[d.name] < 0.5


def test_a_predictions_frame_holds_each_tests_samples_and_the_compared_ones_give_its_nrmse():
    pytest.importorskip("pandas")
    tests = sine_tests()[:2]
    p = predict("sine-tests-modified-bouc-wen-saturating", tests, skip=0.5)
    df = p.to_dataframe()
    assert len(df) == sum(d.n for d in tests)
    for d, f in zip(tests, p.force):
        rows = df[df.test == d.name]
        assert np.array_equal(rows.t, d.t) and np.array_equal(rows.force, d.force)
        assert np.array_equal(rows.predicted, f) and np.array_equal(rows.command, d.command)
        kept = rows[rows.compared]
        assert kept.t.iloc[0] - d.t[0] >= 0.5 > rows[~rows.compared].t.iloc[-1] - d.t[0]
        assert nrmse(kept.predicted, kept.force) == pytest.approx(p.nrmse[d.name], rel=1e-12)


def test_a_prediction_splits_its_nrmse_into_the_steady_part_and_the_ramps():
    """On a measured sine test, which ramps its amplitude at both ends, the
    prediction's NRMSE on the steady part and on the ramps are those of the
    samples inside and outside Dataset.steady (after skip), each over the
    spread of the whole compared force, so they split the test's NRMSE
    (its square is their sample-weighted mean square). They reach the
    report and the JSON; a test without a steady part has None for both."""
    import json
    d = sine_tests()[0]
    skip = 0.3
    p = predict("sine-tests-modified-bouc-wen-saturating", d, skip=skip)
    f = p.force[0]
    keep = d.t - d.t[0] >= skip
    inside = (d.t >= d.steady[0]) & (d.t <= d.steady[1])
    spread = np.std(d.force[keep])
    def part(m):
        return 100 * np.sqrt(np.mean((f[m] - d.force[m]) ** 2)) / spread
    steady, ramps = p.nrmse_steady[d.name], p.nrmse_ramps[d.name]
    assert steady == pytest.approx(part(keep & inside), rel=1e-12)
    assert ramps == pytest.approx(part(keep & ~inside), rel=1e-12)
    share = np.count_nonzero(keep & inside) / np.count_nonzero(keep)
    assert p.nrmse[d.name] ** 2 == pytest.approx(share * steady ** 2 + (1 - share) * ramps ** 2, rel=1e-10)
    assert 0.6 < share < 0.8 and ramps > steady  # the ramps: about 30 % of the test, and predicted worse
    row = json.loads(json.dumps(p.to_dict("x"), allow_nan=False))["tests"][0]
    assert (row["nrmse"], row["nrmse_steady"], row["nrmse_ramps"]) == (p.nrmse[d.name], steady, ramps)
    assert row["steady"] == list(d.steady)
    text = p.report()
    assert "steady" in text and "ramps" in text and f"{steady:.2f} %" in text and f"{ramps:.2f} %" in text
    # less than a cycle: no steady part, so neither is given
    short = d.window(d.t[0], d.t[0] + 0.25)
    q = predict("sine-tests-modified-bouc-wen-saturating", short)
    assert short.steady is None and q.nrmse_steady[short.name] is None and q.nrmse_ramps[short.name] is None
    row = q.to_dict()["tests"][0]
    assert row["nrmse_steady"] is None and row["nrmse_ramps"] is None and row["steady"] is None
    assert "-" in q.report().splitlines()[1]


def test_a_preset_in_another_command_unit_is_refused(spencer):
    """Spencer's model takes volts; the measured tests are in amperes."""
    measured = sine_tests()[:1]
    with pytest.raises(DatasetError, match="A"):
        predict(spencer, measured)


def test_a_flat_direction_is_held_and_the_fit_converges(spencer, tests_v):
    """Freeing A with beta, gamma and alpha exposes the family's exact
    symmetry (z scaled by s: A s, beta and gamma s^(1-n), alpha / s). The
    fit finds the flat direction, holds the parameter that leads it (not A:
    the user freed A) at its start value, says so, and converges; the
    statistics are those of the parameters left free, none flat."""
    fix = [k for k in SHAPE if k not in ("A", "beta", "gamma")]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no flat direction is left to warn of
        r = fit("modified-bouc-wen", tests_v, start=spencer, fix=fix, free=["A"], max_iter=60, max_step=1e-3)
    assert r.success, r.status
    flat = {k: why for k, why in r.held.items() if "flat direction" in why}
    assert len(flat) == 1, r.held
    (name, why), = flat.items()
    assert name in ("beta", "gamma", "alpha_a", "alpha_b") and "A " in why
    assert name not in r.free and "A" in r.free and not r.flat_directions
    assert r.fixed[name] == spencer.parameters[name].value  # held at its start value
    assert all(np.isfinite(r.stderr[k]) and r.stderr[k] > 0 for k in r.free)
    assert f"{name}:" in r.report() and "flat direction" in r.report()


def test_a_flat_direction_the_user_keeps_free_is_said_and_has_no_standard_error(spencer, tests_v):
    """With every parameter of the Bouc-Wen symmetry freed by name, the fit
    holds none of them: it converges (the stopping test leaves the flat
    direction out), warns, lists the direction, and gives its parameters no
    finite standard error ('unresolved' in the report), not the
    pseudo-inverse's smallest."""
    names = ["A", "beta", "gamma", "alpha_a", "alpha_b"]
    fix = [k for k in SHAPE if k not in names]
    with pytest.warns(RuntimeWarning, match="hardly constrain"):
        r = fit("modified-bouc-wen", tests_v, start=spencer, fix=fix, free=names, max_iter=60, max_step=1e-3)
    assert r.success, r.status
    assert r.flat_directions and not any("flat direction" in why for why in r.held.values())
    flat = set(r.flat_directions[0]["direction"])
    assert "A" in flat and all(r.stderr[k] == math.inf for k in flat)
    assert all(math.isfinite(r.stderr[k]) for k in r.free if k not in flat)
    assert "unresolved" in r.report()


def test_a_settled_cost_with_a_free_flat_direction_ends_the_fit_as_converged(spencer, tests_v, monkeypatch):
    """The stopping test for a fit whose cost has settled while a flat
    direction the user freed is left: with the step test disabled (a step
    tolerance of 0 standard errors, which no step meets), the fit still ends
    as converged, within a few iterations of its cost settling (relative
    change below SETTLED over SETTLED_ITERATIONS), and not at its iteration
    limit. Fails if the settled rule is removed (Ipopt then runs on to its
    own tolerance)."""
    from mrsuspension.identify import solver
    monkeypatch.setattr(solver, "STEP_TOLERANCE", 0.0)
    names = ["A", "beta", "gamma", "alpha_a", "alpha_b"]
    fix = [k for k in SHAPE if k not in names]
    costs = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the flat direction, said as in the test above
        r = fit("modified-bouc-wen", tests_v, start=spencer, fix=fix, free=names, max_iter=80, max_step=1e-3,
                progress=lambda it, cost, seconds: costs.append(cost))
    assert r.success and r.status == solver.SETTLED_STATUS, (r.status, r.iterations)
    assert r.flat_directions  # the direction was left free
    w = solver.SETTLED_ITERATIONS
    settled = next(i for i in range(w, len(costs))
                   if max(costs[i - w:i + 1]) - min(costs[i - w:i + 1]) <= solver.SETTLED * abs(costs[i]))
    # the fit ends at the iterate where the window first settles, or a few later (the step must also
    # be under one standard error there)
    assert len(costs) - 1 - settled <= 3, (len(costs), settled)
    assert len(costs) < 80


def test_default_holds_are_the_models_own_with_reasons(spencer, tests_v):
    """On constant-command tests a default fit of Spencer's model holds A
    (the Bouc-Wen scale), x0 (the offset is fitted as f0) and eta (no
    command changes), each with its reason; free= frees one again."""
    r = fit("modified-bouc-wen", tests_v, start=spencer, max_iter=1)
    assert {"A", "x0", "eta"} <= set(r.held) and {"A", "x0", "eta"} <= set(r.fixed)
    assert "Bouc-Wen scale" in r.held["A"] and "f0" in r.held["x0"] and "command" in r.held["eta"]
    assert "f0" in r.free and "k1" in r.free
    # freed on constant commands, eta is a flat direction the user kept: said, with no standard error
    with pytest.warns(RuntimeWarning, match="hardly constrain the direction eta"):
        again = fit("modified-bouc-wen", tests_v, start=spencer, free=["eta"], max_iter=1)
    assert "eta" in again.free and "eta" not in again.held and again.stderr["eta"] == math.inf


def test_a_random_excitation_test_identifies_eta_and_the_shape_from_spencers_values(spencer):
    """A random stroke and a random command (datasets.random_test: 3 s at
    1 kHz, 5 N of noise) of a Spencer damper with other values (eta 120 1/s
    against the preset's 190). A default fit from the published spencer1997
    values frees eta, as the command changes within the test, converges, and
    lands within four standard errors of every value that made the data,
    eta and the Bouc-Wen shape (gamma, beta, n) included. (Measured: 11
    iterations, 1.2 s; eta 120.01 +- 0.18 1/s; the largest deviation 3.3
    standard errors, along the c0a - c0b pair, correlated -0.94.)"""
    from mrsuspension.identify.synthetic import random_test
    true = spencer.with_values(c0a=2500.0, c1a=25000.0, alpha_a=12000.0, alpha_b=80000.0, eta=120.0, k1=600.0)
    data = random_test(true, duration=3.0, step=1e-3, noise=5.0, seed=3)
    assert data.constant_command is None
    r = fit("modified-bouc-wen", data, start="spencer1997")
    assert r.success, r.status
    assert {"eta", "gamma", "beta", "n", "f0", "k1"} <= set(r.free) and set(r.held) == {"A", "x0"}
    # the fit holds x0 = 0 with the preload in f0: compare with the same force in that form
    want = true.offset_form().parameters.valuesdict()
    for k in r.free:
        assert abs(r.values[k] - want[k]) < 4 * r.stderr[k], (k, r.values[k], want[k], r.stderr[k])
    assert r.values["eta"] == pytest.approx(120.0, rel=0.01)
    assert r.nrmse_overall < 1.0  # at the noise floor


def test_the_result_as_a_dict_is_the_json_the_command_writes(recovered):
    """FitResult.to_dict() and Prediction.to_dict() are JSON as written:
    finite numbers, held parameters with stderr None, one row per test."""
    import json
    d = json.loads(json.dumps(recovered.to_dict(), allow_nan=False))
    assert set(d) == {"model", "parameters", "held", "at_bound", "nrmse", "tests", "status", "success",
                      "iterations", "seconds"}
    assert d["parameters"]["A"] == {"value": recovered.fixed["A"], "stderr": None, "held": True, "fixed": True}
    # "held" the per-parameter word as well as the reasons' key, for the same parameters
    assert {k for k, q in d["parameters"].items() if q.get("held")} == set(d["held"]) == set(recovered.fixed)
    assert d["parameters"]["c0a"] == {"value": recovered.values["c0a"], "stderr": recovered.stderr["c0a"]}
    assert [t["nrmse"] for t in d["tests"]] == [recovered.nrmse[x.name] for x in recovered.datasets]
    # the steady part and the rest of each test, from the fit's own prediction
    assert [t["nrmse_steady"] for t in d["tests"]] == [recovered.nrmse_steady[x.name] for x in recovered.datasets]
    assert [t["nrmse_ramps"] for t in d["tests"]] == [recovered.nrmse_ramps[x.name] for x in recovered.datasets]
    assert all(t["nrmse_steady"] > 0 and t["nrmse_ramps"] > 0 for t in d["tests"])
    assert recovered.nrmse_steady == recovered.prediction.nrmse_steady
    assert "NRMSE steady part / ramps" in recovered.report()
    p = json.loads(json.dumps(recovered.prediction.to_dict("fitted"), allow_nan=False))
    assert p["damper"] == "fitted" and p["nrmse"] == recovered.prediction.median_nrmse


def test_ipopt_options_pass_through_and_bad_ones_are_refused_first(spencer, tests_v):
    """ipopt_options reach Ipopt (an iteration limit of 1 given there stops
    the fit after one iteration), and a misspelt name or a wrong value is
    refused before any simulation."""
    from mrsuspension.checks import BadInput, BadType
    r = fit("modified-bouc-wen", tests_v, start={**spencer.parameters.valuesdict(), "c0a": 30000.0}, fix=SHAPE,
            ipopt_options={"max_iter": 1})
    assert r.iterations == 1 and not r.success and r.status == "Maximum_Iterations_Exceeded"
    for bad, kind, words in [({"max_itr": 5}, BadInput, "No such IPOPT option: max_itr"),
                             ({"mu_strategy": "bogus"}, BadInput, "refuses"),
                             ({"tol": True}, BadType, "tol"), ("tol=1", BadType, "dict")]:
        with pytest.raises(kind, match=words):
            fit("modified-bouc-wen", tests_v, start=spencer, fix=SHAPE, ipopt_options=bad)


def test_standard_errors_grow_with_the_noise(spencer):
    """The same synthetic tests with 5 N and with 20 N of noise (the same
    seeds, so the noise is the same shape four times larger): every standard
    error grows by about four (the residual variance's factor in the
    covariance; without it they would not move)."""
    def tests(noise):
        return [synthetic(spencer, amplitude=0.01, frequency=2.0, command=c, cycles=2, step=1e-3, noise=noise,
                          seed=k) for k, c in enumerate([0.0, 2.0])]
    quiet, loud = (fit("modified-bouc-wen", tests(n), start=spencer, fix=SHAPE) for n in (5.0, 20.0))
    assert quiet.success and loud.success and quiet.free == loud.free
    for k in quiet.free:
        assert loud.stderr[k] / quiet.stderr[k] == pytest.approx(4.0, rel=0.1), k


def test_bad_arguments_are_refused_before_the_fit(spencer, tests_v):
    with pytest.raises(ParameterError, match="not parameters"):
        fit("modified-bouc-wen", tests_v, start=spencer, fix={"nope": 1.0})
    with pytest.raises(ValueError, match="cannot start"):
        fit("bingham", tests_v, start=spencer)
    import mrsuspension.identify.fitting as fit_module
    with pytest.MonkeyPatch.context() as mp:  # a model with no starting preset at all
        mp.setattr(fit_module, "default_start", lambda model: None)
        with pytest.raises(ValueError, match="start="):
            fit("dahl", tests_v)
    with pytest.raises(ParameterError, match="outside"):
        fit("modified-bouc-wen", tests_v, start=spencer, bounds={"c0a": (1.0, 2.0)})
    with pytest.raises(TypeError, match="datasets"):
        fit("modified-bouc-wen", "data.csv", start=spencer)
    with pytest.raises(ValueError, match="max_step"):
        fit("modified-bouc-wen", tests_v, start=spencer, max_step=0.0)
    with pytest.raises(DatasetError, match="skip"):
        fit("modified-bouc-wen", tests_v, start=spencer, skip=100.0)
    with pytest.raises(ValueError, match="unknown model 'foo'; the catalogue has: .*modified-bouc-wen"):
        fit("foo", tests_v)
    with pytest.raises(ParameterError, match="outside its bounds"):
        fit("modified-bouc-wen", tests_v, start=spencer, fix={"c0a": -5.0})
    with pytest.raises(ValueError, match="both in fix= and in free="):
        fit("modified-bouc-wen", tests_v, start=spencer, fix=["c0a"], free=["c0a"])
    with pytest.raises(ParameterError, match="inverted"):
        fit("modified-bouc-wen", tests_v, start=spencer, bounds={"c0a": (1e4, 1.0)})
    for bad in (dict(max_iter=-5), dict(max_iter=0), dict(tol=math.nan), dict(skip="1"), dict(starts=10**9),
                dict(max_step=1e-12)):
        with pytest.raises(ValueError):
            fit("modified-bouc-wen", tests_v, start=spencer, **bad)
    with pytest.raises(TypeError, match="non-empty list"):
        fit("modified-bouc-wen", [], start=spencer)
    still = tests_v[0]
    from mrsuspension.identify.data import Dataset
    for where, arrays in {"does not move": dict(x=np.zeros(still.n), v=np.zeros(still.n)),
                          "beyond any damper": dict(force=still.force * 1e300)}.items():
        bad = Dataset("bad", still.t, arrays.get("x", still.x), arrays.get("v", still.v), arrays.get("force", still.force),
                      still.command, still.command_unit)
        with pytest.raises(DatasetError, match=where):
            fit("modified-bouc-wen", bad, start=spencer)
        with pytest.raises(DatasetError, match=where):
            predict(spencer, bad)
    with pytest.raises(TypeError, match="damper must be"):
        predict(None, tests_v)
    with pytest.raises(TypeError, match="non-empty list"):
        predict(spencer, [])
    with pytest.raises(ValueError, match="skip"):
        predict(spencer, tests_v, skip=-1.0)
    with pytest.raises(DatasetError, match="leaves fewer than 2"):
        predict(spencer, tests_v, skip=100.0)


def test_nrmse_is_the_rms_error_over_the_spread():
    m = np.sin(np.linspace(0, 10, 1000))
    assert nrmse(m, m) == 0.0
    assert nrmse(m + 0.1 * np.std(m), m) == pytest.approx(10.0)
    assert math.isclose(nrmse(np.zeros_like(m), m), 100 * np.sqrt(np.mean(m**2)) / np.std(m))


def test_a_fit_is_written_as_a_preset_that_loads_and_runs(recovered, tmp_path):
    """to_preset writes the models/ format with provenance: load_damper reads
    it back with the fitted values and the data's command unit, simulate
    runs it, and an existing file is not replaced."""
    path = recovered.to_preset(tmp_path / "fitted.toml", description="test fit",
                               held_out=predict(recovered.damper, recovered.datasets[:1]))
    d = ms.load_damper(str(path))
    for k, v in recovered.values.items():
        assert d.parameters[k].value == v
    assert d.command.unit == "V" and d.command.max == 2.0
    import tomllib
    prov = tomllib.loads(path.read_text())["provenance"]
    assert prov["model"] == "modified-bouc-wen" and set(prov["nrmse_percent"]) == set(recovered.nrmse)
    assert set(prov["stderr"]) == set(recovered.free)
    assert prov["held_out_median_percent"] == pytest.approx(recovered.nrmse[recovered.datasets[0].name])
    from mrsuspension.model.presets import read_preset
    assert "held out" in read_preset(path).fit_quality()
    # its loop (the sine rig, integrated by IDAS from rest) is the fitted prediction
    for k, (c, test) in enumerate(zip([0.0, 2.0], recovered.datasets)):
        loop = synthetic(d, amplitude=0.01, frequency=2.0, command=c, cycles=2, step=1e-3)
        assert nrmse(recovered.prediction.force[k], loop.force) < 0.01  # measured 0.0004-0.0013 %
    res = ms.simulate(ms.load_vehicle("thesis"), d, ms.bump(), duration=0.5, command=1.0)
    assert math.isfinite(res.metrics["body_acceleration_rms"])
    with pytest.raises(FileExistsError):
        recovered.to_preset(path)


def test_cli_identify_writes_a_preset_and_predict_scores_it(spencer, tests_v, tmp_path, capsys):
    """`mrsuspension identify` over CSV files writes the preset, the JSON of
    the contract and the loops figure; `predict --damper` reads the preset
    back and prints and writes each test's NRMSE; a preset in volts on
    ampere data is refused with exit 2, naming the file."""
    import json

    from mrsuspension.cli import main
    files = [str(d.to_csv(tmp_path / f"t{k}.csv")) for k, d in enumerate(tests_v)]
    preset, js, fig = tmp_path / "fitted.toml", tmp_path / "fit.json", tmp_path / "loops.png"
    k1 = spencer.parameters["k1"].value
    assert main(["identify", *files, "--model", "modified-bouc-wen", "--start", "spencer1997",
                 "--fix", ",".join(SHAPE[:-1]), "--fix", f"k1={k1!r}", "--out", str(preset), "--json", str(js),
                 "--plot", str(fig)]) == 0
    captured = capsys.readouterr()
    assert preset.exists() and "NRMSE overall" in captured.out and "iteration" in captured.err
    data = json.loads(js.read_text())
    assert data["model"] == "modified-bouc-wen" and data["status"] in SUCCEEDED
    assert data["parameters"]["k1"] == {"value": k1, "stderr": None, "held": True, "fixed": True}
    assert {"value", "stderr"} <= set(data["parameters"]["alpha_a"]) and data["parameters"]["alpha_a"]["stderr"] > 0
    assert [t["file"] for t in data["tests"]] == files
    assert [t["command"] for t in data["tests"]] == [d.constant_command for d in tests_v]
    assert max(t["nrmse"] for t in data["tests"]) < 2.0 and data["seconds"] > 0
    assert fig.stat().st_size > 10_000
    # the outputs exist now: a second run refuses them before any fitting
    assert main(["identify", *files, "--model", "modified-bouc-wen", "--out", str(preset)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    pj = tmp_path / "predict.json"
    assert main(["predict", *files, "--damper", str(preset), "--json", str(pj)]) == 0
    out = capsys.readouterr().out
    assert "t0" in out and "median" in out
    scores = json.loads(pj.read_text())
    assert [t["nrmse"] for t in scores["tests"]] == pytest.approx([t["nrmse"] for t in data["tests"]], rel=1e-9)
    for key in ("nrmse_steady", "nrmse_ramps"):
        assert [t[key] for t in scores["tests"]] == pytest.approx([t[key] for t in data["tests"]], rel=1e-9)
    assert "steady" in out and "ramps" in out
    assert main(["predict", str(sine_tests()[0].source), "--damper", "spencer1997"]) == 2
    assert "current" in capsys.readouterr().err


def test_cli_identify_says_its_holds_and_warnings_in_flags(spencer, tests_v, tmp_path, capsys):
    """One vocabulary: what the fit says through the command (the reasons
    of its holds, in the report, the --json and the preset's provenance,
    and its warnings) names the command's flags (--free, --fix), where the
    library says free= and fix=."""
    import json
    import tomllib

    from mrsuspension.cli import main
    files = [str(d.to_csv(tmp_path / f"t{k}.csv")) for k, d in enumerate(tests_v)]
    fix = [k for k in SHAPE if k not in ("A", "beta", "gamma")]
    common = ["--model", "modified-bouc-wen", "--start", "spencer1997", "--max-step", "1e-3"]
    js, preset = tmp_path / "fit.json", tmp_path / "fit.toml"
    # a flat direction held: its reason says how to free it
    assert main(["identify", *files, *common, "--fix", ",".join(fix), "--free", "A", "--max-iter", "60",
                 "--json", str(js), "--out", str(preset)]) == 0
    out = capsys.readouterr().out
    flat = {k: why for k, why in json.loads(js.read_text())["held"].items() if "flat direction" in why}
    assert len(flat) == 1 and all(why.endswith("free it with --free") for why in flat.values()), flat
    assert "free it with --free" in out and "free=" not in out
    provenance = tomllib.loads(preset.read_text())["provenance"]["held"]
    assert {k: provenance[k] for k in flat} == flat
    # the library's own words for the same hold
    r = fit("modified-bouc-wen", tests_v, start=spencer, fix=fix, free=["A"], max_iter=60, max_step=1e-3)
    assert all(r.held[k].endswith("free it with free=") for k in flat)
    # a flat direction the user freed: the warning says how to hold it
    assert main(["identify", *files, *common, "--free", "eta", "--max-iter", "1"]) == 1
    err = capsys.readouterr().err
    assert "hardly constrain the direction eta" in err and "hold one of them (--fix)" in err and "fix=" not in err


def test_cli_identify_that_does_not_converge_exits_non_zero_and_writes_no_preset(tests_v, tmp_path, capsys):
    from mrsuspension.cli import main
    files = [str(d.to_csv(tmp_path / f"t{k}.csv")) for k, d in enumerate(tests_v)]
    preset = tmp_path / "fitted.toml"
    assert main(["identify", *files, "--model", "modified-bouc-wen", "--fix", ",".join(SHAPE), "--max-iter", "1",
                 "--out", str(preset)]) == 1
    err = capsys.readouterr().err
    assert "did not converge" in err and "Maximum_Iterations_Exceeded" in err
    assert not preset.exists()


def test_an_unconverged_fit_is_not_written_as_a_preset(tests_v, tmp_path):
    r = fit("modified-bouc-wen", tests_v, fix=SHAPE, max_iter=1)
    assert not r.success and r.status == "Maximum_Iterations_Exceeded"
    with pytest.raises(FitError, match="did not converge"):
        r.to_preset(tmp_path / "x.toml")
    assert not (tmp_path / "x.toml").exists()


def test_the_loops_plot_shows_each_test(recovered, tmp_path):
    fig = recovered.plot()
    assert len(fig.axes) == 2 * len(recovered.datasets)
    titles = " ".join(ax.get_title(loc="left") for ax in fig.axes)
    for d in recovered.datasets:
        assert d.name in titles
    fig.savefig(tmp_path / "loops.png")
    assert (tmp_path / "loops.png").stat().st_size > 10_000


def test_multistart_on_local_processes_equals_the_serial_run(spencer, tests_v):
    """Three seeded starts, serially and on two processes: the same costs per
    start and the same fitted values, bit for bit."""
    kw = dict(start=spencer, fix=SHAPE, starts=3, seed=4, max_iter=15)
    serial = fit("modified-bouc-wen", tests_v, **kw)
    spread = fit("modified-bouc-wen", tests_v, workers=2, **kw)
    assert len(serial.starts) == 3
    assert [s["cost"] for s in spread.starts] == [s["cost"] for s in serial.starts]
    assert spread.values == serial.values
    with pytest.raises(ValueError, match="not both"):
        fit("modified-bouc-wen", tests_v, workers=2, scheduler="tcp://127.0.0.1:1", **kw)


def _noise_floor(tests) -> float:
    """The NRMSE [%] of the true model on its own noisy data: 100 noise / std(force)."""
    return float(np.sqrt(np.mean([(100 * 5.0 / np.std(d.force)) ** 2 for d in tests])))


@pytest.mark.parametrize("model, true, free", [
    ("bingham", {"c0": 5000.0, "fc": 300.0, "fc_b": 200.0, "f0": 20.0}, ["c0", "fc", "fc_b", "f0"]),
    ("modified-dahl", {"c0a": 2000.0, "c0b": 1500.0, "fc_a": 150.0, "fc_b": 250.0, "k0": 2000.0,
                       "sigma": 400.0, "f0": 10.0, "eta": 100.0}, ["c0a", "c0b", "fc_a", "fc_b", "k0", "sigma", "f0"]),
])
def test_bingham_and_dahl_parameters_are_recovered_from_their_own_noisy_data(model, true, free):
    """Synthetic tests of each model at 0 and 2 V with 5 N of noise; a fit
    from 30 % off every free parameter lands within four standard errors of
    the truth, at the noise floor."""
    from mrsuspension.dampers import CommandSpec, damper
    d = damper(model, true, command=CommandSpec("voltage", 0.0, 2.0), name=f"true-{model}")
    tests = [synthetic(d, amplitude=0.01, frequency=1.5, command=c, cycles=2, noise=5.0, seed=11 + k)
             for k, c in enumerate((0.0, 2.0))]
    start = {k: v * (1.3 if k in free else 1.0) for k, v in true.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no flat direction, no unconverged Newton step
        r = fit(model, tests, start=start, free=free, fix=[k for k in true if k not in free])
    assert r.success and set(r.free) == set(free)
    for k in free:
        assert abs(r.values[k] - true[k]) < 4 * r.stderr[k], (k, r.values[k], true[k], r.stderr[k])
    assert r.nrmse_overall == pytest.approx(_noise_floor(tests), rel=0.05)


def test_modified_bouc_wen_on_the_measured_tests_predicts_the_other_group(recwarn):
    """Fitted to three seconds of each measured 5 mm / 3 Hz test (all five
    currents), Spencer's model reaches about 7.3 % NRMSE on them and predicts
    four seconds of each 10 mm / 1 Hz test with a median of about 13.7 %
    (measured when this test was written; the bounds leave a little room, so
    a regression of the model, the data reading or the fit breaks it)."""
    tests = sine_tests()
    small = [d.window(0.5, 3.5) for d in tests if d.name.startswith("5mm")]
    large = [d.window(1.0, 5.0) for d in tests if d.name.startswith("10mm")]
    r = fit("modified-bouc-wen", small, fix=["A", "n", "x0", "eta"], skip=0.2, max_iter=100)
    assert r.success
    assert 6.5 < r.nrmse_overall < 8.0
    held = predict(r.damper, large, skip=0.5)
    assert 12.0 < held.median_nrmse < 15.0


def test_cli_identify_split_fits_the_start_and_predicts_the_rest(tmp_path, capsys):
    """identify --split 0.7 on one random-excitation test: exit 0, the
    held-out NRMSE of the last 30 % is printed, in the JSON and in the
    preset's provenance; a split that leaves nothing is refused (exit 2)
    before any fitting, writing nothing."""
    import json
    import tomllib

    from mrsuspension.cli import main
    from mrsuspension.identify.synthetic import random_test
    true = ms.load_damper("spencer1997").with_values(eta=120.0)
    csv = str(random_test(true, duration=3.0, step=1e-3, noise=5.0, seed=7).to_csv(tmp_path / "random.csv"))
    js, preset = tmp_path / "fit.json", tmp_path / "fit.toml"
    assert main(["identify", csv, "--model", "modified-bouc-wen", "--start", "spencer1997", "--split", "0.7",
                 "--json", str(js), "--out", str(preset)]) == 0
    out = capsys.readouterr().out
    assert "held out (the last 30 %" in out
    data = json.loads(js.read_text())
    assert data["split"]["fraction"] == 0.7 and data["split"]["held_out_median_nrmse"] < 2.0
    assert set(data["held"]) == {"A", "x0"} and "eta" in data["parameters"]
    prov = tomllib.loads(preset.read_text())["provenance"]
    assert prov["held_out_median_percent"] == pytest.approx(data["split"]["held_out_median_nrmse"])
    assert "A" in prov["held"]
    other = tmp_path / "other.json"
    with pytest.raises(SystemExit) as exit_:
        main(["identify", csv, "--model", "modified-bouc-wen", "--split", "1.5", "--json", str(other)])
    assert exit_.value.code == 2 and "fraction" in capsys.readouterr().err and not other.exists()


@pytest.fixture(scope="module")
def ramp_and_a_cycle():
    """Each of the ten shipped tests from its start (at rest) to the end of
    its first steady cycle: the ramp and one cycle, a quarter of the data."""
    return [d.window(float(d.t[0]), d.steady[0] + 1.0 / d.frequency) for d in sine_tests()]


@pytest.mark.parametrize("model", [m for m in __import__("mrsuspension.dampers", fromlist=["catalogue"]).catalogue()
                                   if m != "passive"])  # passive takes no command: not a model of an MR damper
def test_every_catalogue_model_converges_on_its_defaults_on_the_shipped_tests(model, ramp_and_a_cycle):
    """fit(model, tests) with nothing else, as a user calls it first: it
    starts from the model's default preset, holds what the model says, and
    converges, with finite values and standard errors and no flat direction
    left (any it met is held and said)."""
    r = fit(model, ramp_and_a_cycle)
    assert r.success, (model, r.status, r.iterations)
    assert not r.flat_directions, r.flat_directions
    assert all(math.isfinite(v) for v in r.values.values()) and math.isfinite(r.nrmse_overall)
    assert all(math.isfinite(e) and e >= 0 for e in r.stderr.values())
    assert r.nrmse_overall < 50.0


@pytest.fixture(scope="module")
def all_ten():
    """The ten shipped sine tests, whole."""
    return sine_tests()


@pytest.mark.parametrize("model", [m for m in __import__("mrsuspension.dampers", fromlist=["catalogue"]).catalogue()
                                   if m != "passive"])
def test_every_catalogue_model_converges_on_its_defaults_on_all_ten_shipped_tests(model, all_ten):
    """fit(model, sine_tests()) with nothing else: all ten tests whole, the
    default start, skip and iteration limit, as the README's first fit. It
    converges before its iteration limit, with finite values and standard
    errors and no flat direction left; it lowers the start's cost on the ten
    tests (what the fit minimises: half the sum over the tests of samples
    times NRMSE squared) and the start's median NRMSE on the 5 mm tests.
    The default starts are Spencer's and the thesis's values, or a preset
    fitted to the 10 mm tests alone from 1.5 s on, so none is the optimum of
    all ten: a fit that did not move, or moved away from the data, fails.
    (On the 10 mm tests alone a fit of all ten is mostly a little worse than
    its sine-tests preset: it trades them for the 5 mm ones.)
    Measured one fit at a time at load 1.2-4.1 on two cores: every model
    Converged_Step_Below_Stderr in 6-40 iterations, 0.6-45 s a fit
    (modified-bouc-wen-saturating and -dahl the slowest), 3 min for the
    thirteen; as this test with -n 0, 2 min 31 s at load 1.9-3.0. The cost
    fell 1 % (dahl) to 99 % (bingham, from the thesis's values)."""
    r = fit(model, all_ten)
    assert r.success and r.iterations < 200, (model, r.status, r.iterations)
    assert not r.flat_directions, r.flat_directions
    assert all(math.isfinite(v) for v in r.values.values()) and math.isfinite(r.nrmse_overall)
    assert all(math.isfinite(e) and e >= 0 for e in r.stderr.values())
    start = predict(fit_start(model, all_ten), all_ten)
    n = {d.name: len(d.t) for d in all_ten}

    def cost(scores):
        return 0.5 * sum(n[k] * (e / 100.0) ** 2 for k, e in scores.items())
    assert cost(r.nrmse) < cost(start.nrmse), (cost(r.nrmse), cost(start.nrmse))
    five = [d.name for d in all_ten if d.name.startswith("5mm")]
    assert np.median([r.nrmse[k] for k in five]) < np.median([start.nrmse[k] for k in five])


@pytest.mark.parametrize("model", [m for m in __import__("mrsuspension.dampers", fromlist=["catalogue"]).catalogue()
                                   if m != "passive"])
def test_every_catalogue_model_converges_on_its_defaults_on_a_random_excitation_test(model):
    """A synthetic random-excitation test (datasets.random_test: 3 s at
    1 kHz, random stroke and command, 5 N of noise) of the model itself,
    made with every parameter a default fit frees moved 25 % from the
    model's default start (20 % down where up would leave the bounds or
    make an invalid damper).
    fit(model, data) from that start converges to the noise floor and
    lands within four standard errors of every value that made the data
    (a local minimum, or a wrong covariance, fails one of the two).
    Measured: 2-16 iterations, 0.1-3 s a model, except modified-bouc-wen
    (about 140 iterations, 7 s); worst deviation 2.3 standard errors."""
    from mrsuspension.identify.synthetic import random_test
    start = ms.load_damper(default_start(model))
    free = fit(model, random_test(start, duration=1.0, step=1e-3, seed=1), max_iter=1).free
    moved = {}
    for k in free:
        p = start.parameters[k]
        # 25 % up, else 20 % down: within the bounds and leaving a valid damper (the saturating
        # model's quadratic laws in its field have large coefficients of opposite signs, where
        # 25 % more of c1c makes c1 negative at 1 A)
        for factor in (1.25, 0.8):
            trial = {**moved, k: p.value * factor}
            if p.max is not None and trial[k] > p.max:
                continue
            try:
                start.with_values(**trial)
            except ParameterError:
                continue
            moved = trial
            break
        assert k in moved, (model, k)
    true = start.with_values(**moved)
    data = random_test(true, duration=3.0, step=1e-3, noise=5.0, seed=2)
    assert data.constant_command is None or not data.command_unit  # thesis-bingham takes no command
    r = fit(model, data)
    assert r.success, (model, r.status, r.iterations)
    assert r.free == free
    assert r.nrmse_overall < 1.0, r.nrmse_overall  # the noise floor: 0.35-0.6 % measured
    want = (true.offset_form() if hasattr(true, "offset_form") else true).parameters.valuesdict()
    for k in r.free:
        assert abs(r.values[k] - want[k]) < 4 * r.stderr[k], (k, r.values[k], want[k], r.stderr[k])


def test_a_default_fit_with_the_offset_round_trips_through_its_preset(spencer, tests_v, tmp_path):
    """A default fit (x0 held at 0, the preload moved into the free f0)
    written as a preset loads with x0 = 0 and the fitted f0, records its
    holds, and its loops, integrated by IDAS from rest, are the fit's
    prediction."""
    import tomllib
    r = fit("modified-bouc-wen", tests_v, start=spencer, fix=["c1a", "c1b", "k0", "gamma", "beta"])
    assert r.success and "f0" in r.free and r.fixed["x0"] == 0.0
    path = r.to_preset(tmp_path / "offset.toml")
    d = ms.load_damper(str(path))
    assert d.parameters["x0"].value == 0.0 and d.parameters["f0"].value == r.values["f0"]
    prov = tomllib.loads(path.read_text())["provenance"]
    assert set(prov["held"]) >= {"A", "x0", "eta"}
    # the range it was identified over: 10 mm at 2 Hz peaks at 2 pi 2 Hz 10 mm = 0.126 m/s
    v = np.concatenate([t.v for t in r.datasets])
    assert prov["velocity_range"] == [float(v.min()), float(v.max())] and 0.12 < max(prov["velocity_range"]) < 0.13
    for k, (c, test) in enumerate(zip([0.0, 2.0], r.datasets)):
        again = synthetic(d, amplitude=0.01, frequency=2.0, command=c, cycles=2, step=1e-3)
        assert nrmse(r.prediction.force[k], again.force) < 0.01
