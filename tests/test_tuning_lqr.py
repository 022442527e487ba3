"""LQR weights as tuning parameters: the gain's derivative by the Riccati
equation, chained with the loop's derivative by the gain."""

import math

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import controller, direct, lqr_law, sfm
from mrsuspension.control.linear import DEFAULT_OUTPUTS, DEFAULT_WEIGHTS, lqr
from mrsuspension.control.tuning import LQR_WEIGHTS, TUNABLE_METRICS, lqr_gain, loop_gradient, tune

WEIGHTS = list(LQR_WEIGHTS)


def _scaled(name, factor):
    out = LQR_WEIGHTS[name][0]
    return {out: DEFAULT_WEIGHTS[out] * factor}


@pytest.mark.parametrize("weights", [None, {"body_acceleration": 3.0, "tyre_deflection": 2e3}])
def test_gain_derivative_equals_central_differences_of_python_controls_lqr(setting, weights):
    # implicit differentiation of the Riccati equation against central
    # differences of the design itself (linear.lqr: python-control's lqr)
    car, _ = setting
    w = dict(DEFAULT_WEIGHTS, **(weights or {}))
    K, dK = lqr_gain(car, w)
    assert np.allclose(K, lqr(car, w).K.ravel(), rtol=1e-10, atol=0)
    for i, out in enumerate(DEFAULT_OUTPUTS):
        for h in (1e-4, 1e-5):
            up = lqr(car, dict(w, **{out: w[out] * math.exp(h)})).K.ravel()
            down = lqr(car, dict(w, **{out: w[out] * math.exp(-h)})).K.ravel()
            fd = (up - down) / (2 * h)
            assert np.all(np.abs(fd - dK[:, i]) <= 1e-6 * np.abs(dK[:, i]).max()), (out, h, fd, dK[:, i])
        assert np.abs(dK[:, i]).max() > 1.0  # every weight moves the gain


def test_chained_gradient_equals_central_differences_of_the_metric(setting):
    # the active LQR on the ideal actuator: a linear law on a linear plant,
    # no switch, so the metric is smooth in the weights
    car, mr = setting
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller(lqr_law(lqr(car).K), direct("ideal-active"))
    g = loop_gradient(car, mr, c, road, duration=1.5, parameters=WEIGHTS)
    base = closed_loop(car, mr, c, road, duration=1.5).metrics
    for k in TUNABLE_METRICS:
        assert g[k][0] == pytest.approx(base[k], rel=1e-12)
    for j, name in enumerate(WEIGHTS):
        w = DEFAULT_WEIGHTS[LQR_WEIGHTS[name][0]]
        for h in (1e-4, 1e-5):  # in log w
            up = closed_loop(car, mr, controller(lqr_law(lqr(car, _scaled(name, math.exp(h))).K),
                                                 direct("ideal-active")), road, duration=1.5).metrics
            down = closed_loop(car, mr, controller(lqr_law(lqr(car, _scaled(name, math.exp(-h))).K),
                                                   direct("ideal-active")), road, duration=1.5).metrics
            for k in TUNABLE_METRICS:
                fd = (up[k] - down[k]) / (2 * h)  # per unit of log w
                ad = g[k][1][j] * w
                assert ad != 0.0
                assert abs(fd - ad) <= 1e-5 * abs(ad), (name, k, h, fd, ad)


def test_lqr_sfm_weights_and_k_tune_and_the_result_is_their_design(setting):
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(2)]
    names = [*WEIGHTS, "k"]
    r = tune(car, mr, "lqr+sfm", roads, "comfort", parameters=names, duration=1.5, smoothing=[30.0],
             max_iter=15)
    assert r.objective["tuned_exact"] < r.objective["initial"]
    tuned = {n: r.parameters[n]["tuned"] for n in WEIGHTS}
    assert any(abs(math.log(tuned[n] / r.parameters[n]["initial"])) > 0.05 for n in WEIGHTS)
    for n in WEIGHTS:
        p = r.parameters[n]
        assert p["min"] <= p["tuned"] <= p["max"] and p["unit"] == LQR_WEIGHTS[n][1]
        assert p["initial"] == DEFAULT_WEIGHTS[LQR_WEIGHTS[n][0]]
    K = lqr(car, {LQR_WEIGHTS[n][0]: v for n, v in tuned.items()}).K.ravel()
    gains = r.controller.parameter_values()
    got = [gains[g] for g in ("k_suspension_deflection", "k_body_velocity", "k_tyre_deflection", "k_wheel_velocity")]
    assert np.allclose(got, K, rtol=1e-9, atol=0)
    assert r.settings["lqr_gain"]["k_body_velocity"] == pytest.approx(K[1], rel=1e-12)
    # the result is the exact law's at those gains
    again = np.mean([closed_loop(car, mr, r.controller, road, duration=1.5).metrics["body_acceleration_wk_rms"]
                     for road in roads])
    assert r.objective["tuned_exact"] == pytest.approx(again, rel=1e-12)


def test_bad_weight_input_is_refused(setting):
    car, mr = setting
    road = [ms.iso8608("C", 20.0, seed=0)]
    with pytest.raises(ValueError, match="not a parameter of skyhook"):
        tune(car, mr, "skyhook+sfm", road, parameters=["w_body_acceleration"])
    with pytest.raises(ValueError, match="0 < min < max"):
        tune(car, mr, "lqr+sfm", road, parameters={"w_body_acceleration": (-1.0, 10.0)})
    with pytest.raises(ValueError, match="outside its range"):
        tune(car, mr, "lqr+sfm", road, parameters={"w_body_acceleration": (2.0, 10.0)})
    with pytest.raises(ValueError, match="weights or its gains, not both"):
        tune(car, mr, "lqr+sfm", road, parameters=["w_body_acceleration", "k_body_velocity"])
    other = controller(lqr_law(lqr(car, {"body_acceleration": 5.0}).K, clip=True), sfm())
    with pytest.raises(ValueError, match="not their design"):
        tune(car, mr, other, road, parameters=["w_tyre_deflection"])
    with pytest.raises(ValueError, match="positive number"):
        lqr_gain(car, {"body_acceleration": 0.0})
