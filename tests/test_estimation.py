"""Sensors and the steady-state Kalman filter in the closed loop."""

import math

import control
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.comparison import compare
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.estimation import (CAR_STATES, PRODUCTION, Sensor, estimated, kalman, noise_function, replay,
                                             road_velocity_intensity, road_velocity_rms, sensor_set)
from mrsuspension.control.laws import controller


@pytest.fixture(scope="module")
def car():
    return ms.load_vehicle("passenger-car")


def test_gain_is_python_control_steady_state_gain(car):
    # without cross-covariance (force sensor noiseless, wheel sensor unfiltered) dlqe applies
    plain = [Sensor("body_acceleration", 0.02, bandwidth=100.0), Sensor("wheel_acceleration", 0.2),
             Sensor("suspension_deflection", 2e-4, bandwidth=100.0), Sensor("damper_force", 0.0)]
    d = kalman(car, plain)
    assert np.abs(d.S).max() == 0.0
    L, P, E = control.dlqe(d.Phi, np.eye(d.Phi.shape[0]), d.H, d.Q, d.R)
    np.testing.assert_allclose(d.L, L, rtol=1e-7, atol=1e-9 * np.abs(L).max())
    np.testing.assert_allclose(d.P, P, rtol=1e-7, atol=1e-9 * np.abs(P).max())
    assert np.all(np.abs(d.poles) < 1)
    # the compiled step is that recursion: x+ = Phi x + Gamma F + L e, x_now = x + M e
    step = d.step_function()
    rng = np.random.default_rng(3)
    xi = np.zeros(d.Phi.shape[0])
    for _ in range(50):
        y, f = rng.normal(size=d.H.shape[0]) * np.sqrt(np.diag(d.R)), rng.normal() * 300.0
        now, nxt = (np.asarray(v).ravel() for v in step(xi, y, f))
        e = y - d.H @ xi - d.J * f
        np.testing.assert_allclose(nxt, d.Phi @ xi + d.Gamma * f + L @ e, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(now, xi + P @ d.H.T @ np.linalg.solve(d.H @ P @ d.H.T + d.R, e), rtol=1e-9,
                                   atol=1e-12)
        xi = nxt


def test_gain_with_cross_covariance_is_dlqe_of_the_decorrelated_model(car):
    """With correlated noises, against dlqe on the textbook decorrelated model
    (``Phi - S R^-1 H``, ``Q - S R^-1 S'``), which has the same covariance."""
    d = kalman(car)  # production sensors: the force noise and the road reach process and readings both
    assert np.abs(d.S).max() > 0
    SRi = d.S @ np.linalg.inv(d.R)
    _, P, _ = control.dlqe(d.Phi - SRi @ d.H, np.eye(d.Phi.shape[0]), d.H, d.Q - SRi @ d.S.T, d.R)
    np.testing.assert_allclose(d.P, P, rtol=1e-6, atol=1e-9 * np.abs(P).max())
    K = (d.Phi @ P @ d.H.T + d.S) @ np.linalg.inv(d.H @ P @ d.H.T + d.R)
    np.testing.assert_allclose(d.L, K, rtol=1e-6, atol=1e-9 * np.abs(K).max())


def test_linear_model_is_the_cars_equations(car):
    """The filter's car, against Newton's law written out (c_b replaced by the damper on this car)."""
    d = kalman(car)
    mb, mw, kb, kw, cw = car.m_b, car.m_w, car.k_b, car.k_w, car.c_w
    assert not car.parallel_damping
    alpha = 2 * np.pi * 0.011 * 20.0  # the road's corner: z_r' = -alpha z_r + w, seen by the tyre's damping
    C_expected = np.array([[-kb / mb, 0, 0, 0, 0], [kb / mw, 0, -kw / mw, -cw / mw, -alpha * cw / mw],
                           [1, 0, 0, 0, 0]])
    np.testing.assert_allclose(d.C, C_expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d.D_force, [-1 / mb, 1 / mw, 0], rtol=1e-12)


def _errors(d, filt, chains, steps, seed):
    """Estimation errors of ``filt`` (a design's gains, the recursion its
    step function is: see the test above) on ``d``'s
    own model, simulated with seeded noises in ``chains`` independent
    chains started in the stationary state (true state drawn from ``P``
    about a zero prediction): ``(now, pred)``, each ``n x chains x steps``."""
    nm = d.noise_model
    n, W = d.Phi.shape[0], nm["W"]
    nq = len(CAR_STATES)
    rng = np.random.default_rng(seed)

    def factor(cov):  # a square root of a covariance that may be singular
        w, v = np.linalg.eigh(cov)
        return v * np.sqrt(np.clip(w, 0, None))

    xi = factor(d.P) @ rng.normal(size=(n, chains))
    car_noise = factor(W[:nq, :nq])
    scale = np.sqrt(np.diag(W)[nq:])[:, None]
    est = np.zeros((n, chains))
    now_err, pred_err = np.empty((n, chains, steps)), np.empty((n, chains, steps))
    t = 1e-3 * np.arange(steps)
    phase = rng.uniform(0, 2 * np.pi, chains)
    for k in range(steps):
        # W is block diagonal: the car's process noise, then independent scalars
        nu = np.vstack([car_noise @ rng.normal(size=(nq, chains)), rng.normal(size=(W.shape[0] - nq, chains)) * scale])
        reading = 400.0 * np.sin(2 * np.pi * 1.3 * t[k] + phase) + nu[nq]  # any force: it is measured
        y = d.H @ xi + d.J[:, None] * reading + nm["J"] @ nu
        e = y - filt.H @ est - filt.J[:, None] * reading
        now, nxt = est + filt.M @ e, filt.Phi @ est + filt.Gamma[:, None] * reading + filt.L @ e
        now_err[:, :, k], pred_err[:, :, k] = xi - now, xi - est
        xi = d.Phi @ xi + d.Gamma[:, None] * reading + nm["G"] @ nu
        est = nxt
    return now_err, pred_err


def test_error_covariance_matches_simulated_errors(car):
    """The filter on its own model, simulated with seeded noise: the error
    covariances are P (prediction) and P_filtered (the estimate the law
    reads), within four standard errors of the simulated statistics (the
    chains are independent: the errors' standard errors follow from them)."""
    d = kalman(car)
    k = len(CAR_STATES) + len(d.channels)  # the car and the offsets
    chains = 1500
    now, pred = _errors(d, d, chains, 600, seed=11)
    for err, P in ((now, d.P_filtered), (pred, d.P)):
        per_chain = np.mean(err[:k] ** 2, axis=2)  # k x chains
        var = per_chain.mean(axis=1)
        se = per_chain.std(axis=1, ddof=1) / np.sqrt(chains)
        assert np.all(se < 0.06 * var)  # enough chains to mean something
        assert np.all(np.abs(var - np.diag(P)[:k]) < 4 * se), (var / np.diag(P)[:k], se / var)
    # the test tells a wrong gain: the filter designed for a 30x noisier ride-height sensor
    wrong = kalman(car, [*PRODUCTION[:2], Sensor("suspension_deflection", 6e-3, 5e-4, 100.0), PRODUCTION[3]])
    now_w, _ = _errors(d, wrong, chains, 600, seed=11)
    per_chain = np.mean(now_w[0, :, 100:] ** 2, axis=1)
    assert per_chain.mean() - d.P_filtered[0, 0] > 4 * per_chain.std(ddof=1) / np.sqrt(chains)


def _mrg32k3a_reference(state, count):
    """MRG32k3a in Python integers (L'Ecuyer 1999)."""
    m1, m2 = 4294967087, 4294944443
    s1, s2 = [int(v) for v in state[:3]], [int(v) for v in state[3:]]
    out = []
    for _ in range(count):
        p1 = (1403580 * s1[1] - 810728 * s1[0]) % m1
        p2 = (527612 * s2[2] - 1370589 * s2[0]) % m2
        s1, s2 = [s1[1], s1[2], p1], [s2[1], s2[2], p2]
        out.append(((p1 - p2) % m1 if p1 != p2 else m1) / (m1 + 1.0))
    return out, s1 + s2


def test_sensor_noise_is_mrg32k3a_and_normal():
    seed_fn, noise_fn = noise_function(4)
    g = np.asarray(seed_fn(7)).ravel()
    many = noise_fn.mapaccum("noise", 20_000, [0], [1])
    z, _ = many(g)
    z = np.asarray(z)
    # the graph's generator is the reference sequence, through Box-Muller
    u, _ = _mrg32k3a_reference(g, 4)
    r = math.sqrt(-2 * math.log(u[0]))
    assert z[0, 0] == pytest.approx(r * math.cos(2 * math.pi * u[1]), rel=1e-12)
    assert z[1, 0] == pytest.approx(r * math.sin(2 * math.pi * u[1]), rel=1e-12)
    assert np.abs(z.mean(axis=1)).max() < 0.03
    np.testing.assert_allclose(z.std(axis=1), 1.0, rtol=0.02)
    assert np.abs(np.corrcoef(z)[np.triu_indices(4, 1)]).max() < 0.03
    other = np.asarray(many(np.asarray(seed_fn(8)).ravel())[0])
    assert abs(np.corrcoef(z[0], other[0])[0, 1]) < 0.03  # a neighbouring seed is another sequence


def test_road_intensity_is_iso_spectrum():
    """White-noise intensity against the ISO road's own lines: one-sided PSD 2q over the band."""
    road = ms.iso8608("C", 20.0, seed=0)
    a, w = np.asarray(road.amplitudes), np.asarray(road.frequencies)
    var = float(np.sum((a * w) ** 2) / 2)  # the road velocity's variance
    q = road_velocity_intensity("C", 20.0)
    assert var == pytest.approx(2 * q * (2.83 - 0.011) * 20.0, rel=0.02)
    assert math.sqrt(var) == pytest.approx(road_velocity_rms("C", 20.0), rel=0.02)


def test_closed_loop_estimates_and_cost(car):
    mr = ms.load_damper("spencer1997-passenger-car")
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller("skyhook+sfm")
    # without offsets (the filter's offset states start at zero, the truth):
    # the nonlinear loop's estimates, near the filter's own figure
    calibrated = [Sensor(s.measurement, s.noise, 0.0, s.bandwidth) for s in PRODUCTION]
    ce0 = estimated(c, car, calibrated)
    rp = replay(closed_loop(car, mr, ce0, road, duration=8.0))
    sd = np.sqrt(np.diag(ce0.design.P_filtered))
    for k, name in enumerate(("suspension_deflection", "body_velocity", "tyre_deflection", "wheel_velocity")):
        # after the start's transient (the road moves at t = 0, the filter starts at rest); measured 0.98-1.36
        err = rp["estimate"][name][3000:] - rp["true"][name][3000:]
        assert 0.8 * sd[k] < np.sqrt(np.mean(err ** 2)) < 1.6 * sd[k], name
    ce = estimated(c, car)
    r = closed_loop(car, mr, ce, road, duration=3.0)
    assert r.controller.name == "skyhook+sfm+kalman"
    rp = replay(r)
    # the readings are the sensors' (noise and offset on the deflection)
    dev = rp["readings"]["suspension_deflection"] - r["suspension_deflection"][:-1]
    assert abs(dev.mean() - 5e-4) < 1e-4 and 1e-4 < dev.std() < 5e-4
    # another seed, other noise; same seed, same run
    r2 = closed_loop(car, mr, ce.with_values(sensor_seed=5), road, duration=3.0)
    assert r2.metrics["body_acceleration_wk_rms"] != r.metrics["body_acceleration_wk_rms"]
    r3 = closed_loop(car, mr, ce, road, duration=3.0)
    assert r3.metrics == r.metrics


def test_compare_runs_estimated_rows(car):
    mr = ms.load_damper("spencer1997-passenger-car")
    table = compare(car, mr, "iso-C", duration=1.0, seeds=1, controllers=["skyhook+sfm", "skyhook+sfm+kalman"])
    runs = {r.controller: r for r in table.runs}
    assert runs["skyhook+sfm+kalman"].error is None
    assert runs["skyhook+sfm+kalman"].metrics["body_acceleration_wk_rms"] != \
        runs["skyhook+sfm"].metrics["body_acceleration_wk_rms"]


def test_with_estimated_pairs_each_mr_controller():
    from mrsuspension.control.registry import is_mr, with_estimated
    names = with_estimated(["passive", "skyhook+sfm", "skyhook+ideal", "mpc+sfm"])
    assert names == ["passive", "skyhook+sfm", "skyhook+sfm+kalman", "skyhook+ideal", "mpc+sfm", "mpc+sfm+kalman"]
    assert is_mr("skyhook+sfm+kalman") and not is_mr("skyhook+ideal+kalman")


def test_tuning_with_estimated_states_runs(car):
    mr = ms.load_damper("spencer1997-passenger-car")
    ce = estimated(controller("skyhook", "sfm"), car)
    res = ms.tune(car, mr, ce, [ms.iso8608("C", 20.0, seed=0)], "comfort", parameters=["c_sky"], duration=0.5,
                  max_iter=3, smoothing=[30.0])
    assert res.gradient_evaluations > 0
    tuned = res.parameters["c_sky"]["tuned"]
    assert math.isfinite(tuned) and tuned != 5000.0
    assert math.isfinite(res.objective["tuned_exact"])


def test_bad_sensor_input_is_refused(car):
    with pytest.raises(ValueError, match="one of.*body_velocity"):
        Sensor("body_velocity", 0.1)
    with pytest.raises(ValueError, match="noise must be a standard deviation >= 0 in m/s\\^2"):
        Sensor("body_acceleration", -1.0)
    with pytest.raises(ValueError, match="bandwidth must be a corner frequency > 0 in Hz"):
        Sensor("wheel_acceleration", 0.1, bandwidth=0.0)
    with pytest.raises(ValueError, match="bias must be a finite offset in m"):
        Sensor("suspension_deflection", 1e-4, bias=float("nan"))
    with pytest.raises(ValueError, match="damper force sensor is needed"):
        sensor_set([Sensor("body_acceleration", 0.02)])
    with pytest.raises(ValueError, match="more than once"):
        sensor_set([Sensor("damper_force", 1.0), Sensor("damper_force", 2.0), Sensor("body_acceleration", 0.1)])
    with pytest.raises(ValueError, match="'noise'"):
        sensor_set({"damper_force": {"noise": 1.0}, "body_acceleration": {"sigma": 0.1}})
    with pytest.raises(TypeError, match="Sensor or a dict"):
        sensor_set({"damper_force": 20.0})
    with pytest.raises(ValueError, match="suspension_deflection has none"):
        kalman(car, [Sensor("suspension_deflection", 0.0), Sensor("damper_force", 20.0)])
    with pytest.raises(ValueError, match="road_class"):
        kalman(car, road_class="Z")
    with pytest.raises(ValueError, match="follows a SYSTEM\\+DAMPER name"):
        compare(car, ms.load_damper("spencer1997-passenger-car"), "bump", controllers=["passive+kalman"])


def test_gradient_through_the_filter_is_the_finite_difference(car):
    """Exact derivative of the Wk acceleration by c_sky through sensors, filter
    and a smoothed SFM, against central differences (their error falls as h^2)."""
    from mrsuspension.control.tuning import loop_gradient
    mr = ms.load_damper("spencer1997-passenger-car")
    road = ms.iso8608("C", 20.0, seed=0)
    ce = estimated(controller("skyhook+sfm"), car)
    m = "body_acceleration_wk_rms"

    def value(c):
        return loop_gradient(car, mr, ce.with_values(c_sky=c), road, duration=0.3, parameters=["c_sky"],
                             smoothing=100.0)[m]

    exact = value(5000.0)[1][0]
    errors = [abs((value(5000.0 + h)[0] - value(5000.0 - h)[0]) / (2 * h) / exact - 1) for h in (10.0, 2.0)]
    assert errors[1] < 1e-5  # measured 2.6e-8
    assert errors[1] < errors[0]


def test_docstring_examples_run():
    import doctest

    import mrsuspension.control.estimation as module
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
