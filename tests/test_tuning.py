"""Tuning by exact gradients through the closed loop (mrsuspension.control.tuning)."""

import json

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control import tuning
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import controller, direct, lqr_law
from mrsuspension.control.registry import controller_by_name
from mrsuspension.control.tuning import TUNABLE_METRICS, loop_gradient, tune


def test_gradient_equals_central_differences_on_a_smooth_law(setting):
    # hybrid on the ideal active device: no switch anywhere, so the discrete
    # loop is a smooth function of (c_hyb, alpha)
    car, mr = setting
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller("hybrid", "active", c_hyb=3000.0, alpha=0.6)
    g = loop_gradient(car, mr, c, road, duration=1.5)
    exact = closed_loop(car, mr, c, road, duration=1.5).metrics
    for k in TUNABLE_METRICS:  # the same loop closed_loop runs
        assert g[k][0] == pytest.approx(exact[k], rel=1e-12)
    for j, (name, theta) in enumerate((("c_hyb", 3000.0), ("alpha", 0.6))):
        fd = []
        for h in (1e-4 * theta, 1e-5 * theta):
            up = closed_loop(car, mr, c.with_values(**{name: theta + h}), road, duration=1.5).metrics
            down = closed_loop(car, mr, c.with_values(**{name: theta - h}), road, duration=1.5).metrics
            fd.append({k: (up[k] - down[k]) / (2 * h) for k in TUNABLE_METRICS})
        for k in TUNABLE_METRICS:
            ad = g[k][1][j]
            assert ad != 0.0
            assert abs(fd[0][k] - ad) <= 1e-5 * abs(ad), (name, k, fd[0][k], ad)
            assert abs(fd[1][k] - ad) <= 1e-5 * abs(ad), (name, k, fd[1][k], ad)


def test_smoothed_switching_law_follows_the_exact_laws_slope(setting):
    # SFM switches: the exact law's command does not move with c_sky between
    # switches, so its AD derivative is zero, while the metric does move (a
    # switch moves from sample to sample). The smoothed law's derivative
    # is the slope of the exact law over a few hundred N s/m.
    car, mr = setting
    road = ms.iso8608("C", 20.0, seed=0)
    c0, h = 2500.0, 500.0
    c = controller("skyhook", "sfm", c_sky=c0)
    key = "suspension_travel_rms"
    zero = loop_gradient(car, mr, c, road, duration=2.0, parameters=["c_sky"])[key][1][0]
    smooth = loop_gradient(car, mr, c, road, duration=2.0, parameters=["c_sky"], smoothing=30.0)[key][1][0]
    up = closed_loop(car, mr, c.with_values(c_sky=c0 + h), road, duration=2.0).metrics[key]
    down = closed_loop(car, mr, c.with_values(c_sky=c0 - h), road, duration=2.0).metrics[key]
    slope = (up - down) / (2 * h)
    assert slope < 0
    assert zero == 0.0  # the exact law's derivative misses the slope altogether
    assert smooth == pytest.approx(slope, rel=0.25)


def test_one_parameter_skyhook_reaches_the_grid_minimum(setting):
    # Two seeds: a sampled semi-active loop's metric is rough at the scale
    # of 1e-4 (a switch a sample earlier or later), which on one seed of 2 s
    # moves the location of a flat minimum by some 200 N s/m
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(2)]
    c = controller("skyhook", "ideal", c_sky=8000.0)
    r = tune(car, mr, c, roads, "comfort", duration=2.0)
    assert r.success, r.message
    spacing = 250.0
    grid = np.arange(2000.0, 6000.0 + 1, spacing)
    values = [np.mean([closed_loop(car, mr, c.with_values(c_sky=v), road, duration=2.0)
                       .metrics["body_acceleration_wk_rms"] for road in roads]) for v in grid]
    best = grid[int(np.argmin(values))]
    assert 2000.0 < best < 6000.0  # an interior minimum
    tuned = r.parameters["c_sky"]["tuned"]
    assert abs(tuned - best) <= spacing, (tuned, best)
    assert r.objective["tuned_exact"] <= min(values) * (1 + 5e-4)
    assert r.objective["tuned_exact"] < r.objective["initial"]
    # a law without a switch: the optimiser's value is the exact one
    assert r.objective["tuned"] == r.objective["tuned_exact"]
    assert r.gradient_evaluations >= r.iterations > 0
    assert r.evaluations < 60
    d = r.to_dict()
    assert set(d["objective"]) >= {"metric", "initial", "tuned", "tuned_exact"}
    assert d["parameters"]["c_sky"]["tuned"] == tuned
    json.dumps(d, allow_nan=False)


def test_constraint_is_met_on_the_exact_law(setting):
    # comfort under a tyre-load limit: on the ideal device the tyre load
    # falls as c_sky grows past the comfort optimum (about 3400 N s/m on this
    # road), so a limit at the value of c_sky = 4500 binds there
    car, mr = setting
    road = ms.iso8608("C", 20.0, seed=0)
    c = controller("skyhook", "ideal", c_sky=3000.0)
    key = "tyre_load_rms_ratio"
    limit = closed_loop(car, mr, c.with_values(c_sky=4500.0), road, duration=2.0).metrics[key]
    r = tune(car, mr, c, [road], "comfort", constraints=[f"{key}<={limit!r}"], duration=2.0)
    assert r.success, r.message
    (con,) = r.constraints
    assert con["limit"] == limit and con["limit_from"] == "value"
    assert con["tuned_exact"] <= limit * (1 + 1e-3)
    assert con["tuned_exact"] >= limit * (1 - 1e-2)  # active: the optimum sits on it
    assert 4200.0 <= r.parameters["c_sky"]["tuned"] <= 4800.0


@pytest.mark.parametrize("kwargs, words", [
    ({"objective": "speed"}, "objective must be"),
    ({"objective": {"body_acceleration_wk_rms": -1.0}}, "weight >= 0"),
    ({"constraints": ["suspension_travel_rms<0.01"]}, "METRIC<=VALUE"),
    ({"constraints": ["suspension_travel_rms<=-1"]}, "positive number"),
    ({"constraints": ["body_acceleration_peak<=1"]}, "is not one of"),
    ({"constraints": ["body_acceleration_wk_rms<=1"]}, "also in the objective"),
    ({"parameters": ["c_gnd"]}, r"not a parameter of skyhook\+sfm"),
    ({"parameters": {"c_sky": (1000.0, 100.0)}}, "min < max"),
    ({"parameters": {"c_sky": (6000.0, 9000.0)}}, "outside its range"),
    ({"smoothing": [10.0, 30.0]}, "shrink"),
    ({"duration": -1.0}, "duration"),
    ({"roads": []}, "non-empty list of Roads"),
    ({"roads": [ms.bump()]}, "without breakpoints"),
    ({"ipopt_options": {"max_itr": 5}}, "Ipopt refuses"),
    ({"ipopt_options": {"max_iter": True}}, "number or a string"),
    ({"ipopt_options": ["max_iter", 5]}, "dict"),
])
def test_bad_input_is_refused_before_any_run(setting, monkeypatch, kwargs, words):
    car, mr = setting

    def no_run(*a, **k):
        raise AssertionError("a run started before the input was checked")
    monkeypatch.setattr(tuning, "closed_loop", no_run)
    monkeypatch.setattr(tuning, "_Case", no_run)
    args = {"roads": [ms.iso8608("C", 20.0, seed=0)], "objective": "comfort"}
    args.update(kwargs)
    with pytest.raises((ValueError, TypeError), match=words):
        tune(car, mr, controller("skyhook", "sfm"), args.pop("roads"), args.pop("objective"), **args)


def test_parameters_without_a_range_are_refused(setting, monkeypatch):
    car, mr = setting
    monkeypatch.setattr(tuning, "_Case", lambda *a, **k: pytest.fail("ran"))
    road = ms.iso8608("C", 20.0, seed=0)
    c = controller(lqr_law([1e3, 1e3, 1e3, 1e3], clip=True), direct())
    with pytest.raises(ValueError, match="has no parameter tuned by default"):
        tune(car, mr, c, [road])
    with pytest.raises(ValueError, match="no finite range"):
        tune(car, mr, c, [road], parameters=["k_body_velocity"])
    with pytest.raises(ValueError, match="preview.*not tuned"):
        tune(car, mr, "mpc-preview+sfm", [road])


def test_command_line_writes_the_contract(tmp_path, capsys):
    from mrsuspension.cli import main
    out = tmp_path / "tune.json"
    code = main(["tune", "--controller", "skyhook+ideal", "--seeds", "1", "--duration", "1",
                 "--constraint", "suspension_travel_rms<=passive", "--json", str(out)])
    d = json.loads(out.read_text())
    assert code == (0 if d["success"] else 1)
    for key in ("controller", "objective", "parameters", "constraints", "evaluations", "gradient_evaluations",
                "seconds"):
        assert key in d
    assert d["controller"] == "skyhook+ideal"
    assert set(d["objective"]) >= {"metric", "initial", "tuned", "tuned_exact"}
    assert set(d["parameters"]["c_sky"]) >= {"initial", "tuned"}
    assert d["constraints"][0]["limit_from"] == "passive"
    assert "c_sky" in capsys.readouterr().out
    capsys.readouterr()
    assert main(["tune", "--controller", "skyhook+ideal", "--constraint", "travel<<1"]) == 2
    assert "METRIC<=VALUE" in capsys.readouterr().err


@pytest.mark.parametrize("layers", [("skyhook", "sfm"), ("skyhook", "hsf"), ("hybrid", "sfm"), ("lqr", "ideal")])
def test_smoothed_laws_tend_to_the_exact_laws(layers):
    # the smooth forms of laws.py, evaluated on their own: at a width far
    # below the arguments' scale they give the exact law's command, at a
    # wide one they differ (so the width acts)
    from mrsuspension.control.laws import LawContext
    system, layer = layers
    c = (controller(lqr_law([2e4, -3e3, 1e4, 500.0], clip=True), direct()) if system == "lqr"
         else controller(system, layer, **({"k": 0.5} if layer == "sfm" else {})))
    rng = np.random.default_rng(7)
    scale = {"body_velocity": 0.2, "wheel_velocity": 0.5, "damper_force": 800.0, "suspension_velocity": 0.3,
             "suspension_deflection": 0.01, "tyre_deflection": 0.002, "body_acceleration": 2.0}
    theta = np.array([p.value for p in c.parameters])
    out = {}
    for w in (None, 1e-7, 300.0):
        ctx = LawContext(1e-3, 0.0, 2.25, smoothing=w)
        step, _ = c.function(ctx)
        vals = []
        for _ in range(200):
            m = np.array([scale[n] * rng.standard_normal() for n in c.needs])
            s = 800.0 * rng.standard_normal(c.n_state)
            vals.append(float(step(m, s, theta)[0]))
        out[w] = np.array(vals)
        rng = np.random.default_rng(7)
    assert np.allclose(out[1e-7], out[None], rtol=0, atol=1e-9)
    assert np.max(np.abs(out[300.0] - out[None])) > 1e-3


def test_a_failed_solve_is_reported_with_its_status(setting):
    car, mr = setting
    r = tune(car, mr, controller("skyhook", "ideal", c_sky=8000.0), [ms.iso8608("C", 20.0, seed=0)],
             duration=1.0, max_iter=1)
    assert not r.success
    assert r.status == "Maximum_Iterations_Exceeded"
    assert "max_iter" in r.message and "Maximum_Iterations_Exceeded" in r.message
    assert r.to_dict()["success"] is False


def test_a_damper_without_a_command_or_a_parameter_given_twice_is_refused(capsys):
    """Nothing to tune on a damper the command does not change; a flag
    given twice is a mistake, not a choice: both refused before any run."""
    import mrsuspension as ms
    from mrsuspension.cli import main
    car = ms.load_vehicle("passenger-car")
    with pytest.raises(ms.BadInput, match="takes no command"):
        ms.tune(car, ms.load_damper("thesis-bingham"), "skyhook+sfm", [ms.iso8608("C", 20.0, seed=0)])
    assert main(["tune", "--controller", "skyhook+sfm", "--damper", "passive"]) == 2
    assert "takes no command" in capsys.readouterr().err
    assert main(["tune", "--controller", "skyhook+sfm", "--parameter", "c_sky", "--parameter", "c_sky=1:2"]) == 2
    assert "--parameter c_sky is given twice" in capsys.readouterr().err


def test_a_nan_trial_point_is_refused_quietly(setting, capfd):
    """hybrid+SFM at the 10 N width with k near 0: the smoothed loop is
    unstable in its derivatives (sensitivities of 1e63 and more after 3 s,
    the metrics ordinary), and L-BFGS, handed such a gradient, steps to NaN
    points, which the loop failed on, printing a traceback for each (25
    here). They are refused as failed evaluations instead: the stage counts
    them, the message says so, nothing is printed, and the tuning ends where
    it did (0.7265 m/s2, Solved_To_Acceptable_Level)."""
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(3)]
    c = controller("hybrid", "sfm", c_hyb=5000.0, alpha=0.5, k=1.0)
    r = tune(car, mr, c, roads, "comfort", duration=3.0)
    assert r.stages[-1]["rejected"] > 0, r.stages
    assert "refused as not finite" in r.message
    assert r.success and np.isfinite(r.objective["tuned_exact"])
    assert r.objective["tuned_exact"] < r.objective["initial"]
    err = capfd.readouterr().err
    assert "Traceback" not in err and "NaN detected" not in err, err[:2000]


def test_ipopt_options_reach_the_tuning(setting):
    """An Ipopt option given to tune is applied: a 2-iteration limit over
    the argument's 50 ends the one-parameter tuning at that limit."""
    car, mr = setting
    c = controller("skyhook", "ideal", c_sky=8000.0)
    roads = [ms.iso8608("C", 20.0, seed=0)]
    r = tune(car, mr, c, roads, "comfort", duration=1.0, ipopt_options={"max_iter": 2})
    assert r.status == "Maximum_Iterations_Exceeded" and not r.success, (r.status, r.iterations)
    assert r.iterations == 2
    assert tune(car, mr, c, roads, "comfort", duration=1.0).iterations > 2


def test_sfm_v_max_gradient_equals_central_differences(setting):
    # SFM's command is V_max times its level's fraction: between switches the
    # exact law is linear in v_max, so its AD derivative is the loop's slope
    car, mr = setting
    road = ms.iso8608("C", 20.0, seed=1)
    from mrsuspension.control.registry import controller_by_name
    c, _ = controller_by_name("skyhook+sfm", car, mr)
    v = 1.8
    c = c.with_values(v_max=v)
    g = loop_gradient(car, mr, c, road, duration=1.0, parameters=["v_max"])
    exact = closed_loop(car, mr, c, road, duration=1.0).metrics
    for h in (1e-4 * v, 1e-5 * v):
        up = closed_loop(car, mr, c.with_values(v_max=v + h), road, duration=1.0).metrics
        down = closed_loop(car, mr, c.with_values(v_max=v - h), road, duration=1.0).metrics
        for k in TUNABLE_METRICS:
            assert g[k][0] == pytest.approx(exact[k], rel=1e-12)
            ad, fd = g[k][1][0], (up[k] - down[k]) / (2 * h)
            assert ad != 0.0
            assert abs(fd - ad) <= 1e-5 * abs(ad), (k, h, fd, ad)


def test_tuning_sfm_v_max_for_comfort_runs_end_to_end(tmp_path, capsys):
    from mrsuspension.cli import main
    out = tmp_path / "tune.json"
    code = main(["tune", "--controller", "skyhook+sfm", "--parameter", "v_max", "--objective", "comfort",
                 "--seeds", "1", "--duration", "1", "--json", str(out)])
    printed = " ".join(capsys.readouterr().out.split())
    d = json.loads(out.read_text())
    assert code == 0 and d["success"], d["message"]
    (name,) = d["parameters"]
    p = d["parameters"]["v_max"]
    assert name == "v_max"
    assert (p["initial"], p["min"], p["max"]) == (2.25, 0.0, 2.25)  # the damper's identified range
    assert 0.0 <= p["tuned"] <= 2.25
    # the result is the exact law's: never worse than the start (measured here: the homotopy's
    # point was worse on the exact law, and the start is kept, and said)
    assert d["objective"]["tuned_exact"] <= d["objective"]["initial"]
    if p["tuned"] == p["initial"]:
        assert "the start is kept" in d["message"], d["message"]
        assert "the start is kept" in printed  # the summary the command prints says so too
    assert d["gradient_evaluations"] > 0
    (road,) = d["per_road"]
    # the exact run at the tuned point commands up to the tuned v_max, not the damper's top
    assert road["tuned_exact"]["command_max"] == pytest.approx(p["tuned"], rel=1e-12)
    assert road["initial"]["command_max"] == 2.25
    assert d["objective"]["tuned_exact"] == pytest.approx(road["tuned_exact"]["body_acceleration_wk_rms"],
                                                          rel=1e-12)


def test_sfm_n_is_refused_as_an_integer(setting, monkeypatch):
    car, mr = setting
    monkeypatch.setattr(tuning, "_Case", lambda *a, **k: pytest.fail("ran"))
    with pytest.raises(ValueError, match="an integer: gradients cannot tune it; tune it by running tune for each N"):
        tune(car, mr, "skyhook+sfm", [ms.iso8608("C", 20.0, seed=0)], parameters=["n"])


def test_sensitivity_growth_measures_the_runs_last_tenth_against_its_second():
    """Signals x parameters x samples: a bounded response is not growth, an
    exponential one is (by its factor from the second tenth to the last), a
    parameter whose sensitivity is zero early says nothing, an overflow is
    infinite growth."""
    t = np.linspace(0.0, 3.0, 3001)
    bounded = np.sin(40 * t)[None, None, :] * np.ones((3, 1, 1))
    assert tuning.sensitivity_growth(bounded) == pytest.approx(1.0, rel=1e-3)
    growing = np.exp(10 * t)[None, None, :] * np.ones((3, 1, 1))  # e^(10 t)
    q = t.size // 10  # the second tenth's largest at its last sample, the last tenth's at the run's end
    assert tuning.sensitivity_growth(growing) == pytest.approx(np.exp(10 * (t[-1] - t[2 * q - 1])), rel=1e-12)
    both = np.concatenate([bounded, growing], axis=1)
    assert tuning.sensitivity_growth(both) == tuning.sensitivity_growth(growing)
    late_only = np.zeros((3, 1, t.size))
    late_only[:, :, -10:] = 5.0
    assert tuning.sensitivity_growth(late_only) == 1.0
    over = growing.copy()
    over[:, :, -5:] = np.inf
    assert tuning.sensitivity_growth(over) == np.inf
    assert tuning.sensitivity_growth(np.ones((3, 2, 5))) == 1.0  # no tenths


def test_an_optimum_near_a_bound_ends_where_the_objective_settles(setting):
    """Groundhook on the ideal device, on its defaults: its optimum (about
    200 N s/m) lies 0.7 % of c_gnd's range from the bound at 0. Ipopt's
    barrier stayed at 8e-5, the complementarity with it, and the solve
    cycled at the answer to its iteration limit (Maximum_Iterations_Exceeded,
    178 evaluations, exit 1 from the command line); with a settled objective
    accepted up to ACCEPTABLE_COMPLEMENTARITY it stops there, as good as a
    grid's best."""
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(3)]
    r = tune(car, mr, "groundhook+ideal", roads)
    assert r.success, r.message
    assert r.evaluations < 60
    base, plant = controller_by_name("groundhook+ideal", car, mr)
    grid = [np.mean([closed_loop(car, plant, base.with_values(c_gnd=c), road, duration=3.0)
                     .metrics["body_acceleration_wk_rms"] for road in roads]) for c in (150.0, 200.0, 250.0, 300.0)]
    assert r.objective["tuned_exact"] <= min(grid) * (1 + 1e-4)
    assert 150.0 < r.parameters["c_gnd"]["tuned"] < 300.0


def test_a_stage_failing_on_unstable_derivatives_ends_the_homotopy_at_the_width_before(setting, capsys):
    """modified-skyhook+HSF on one seed of 2 s: at 10 N the smoothed loop is
    unstable in its derivatives (sensitivities grown 1e19-fold over a run)
    and Ipopt, handed such gradients, ended at max_iter, so the tuning
    failed (exit 1) where the 30 N stage had converged. The homotopy ends
    there instead: success with the 30 N stage's status, the result the
    better on the exact law of its answer and the 10 N stage's best point;
    the stages say why."""
    from mrsuspension.cli import main
    car, mr = setting
    roads = [ms.iso8608("C", 20.0, seed=0)]
    r = tune(car, mr, "modified-skyhook+hsf", roads, "comfort", duration=2.0)
    assert r.success, r.message
    *before, last = r.stages
    assert [s["smoothing"] for s in r.stages] == list(tuning.DEFAULT_SMOOTHING)
    assert last["status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert last["unstable_derivatives"] and last["sensitivity_growth"] > tuning.UNSTABLE_GROWTH
    assert all(s["sensitivity_growth"] < 100 and not s["unstable_derivatives"] for s in before)
    assert r.status == before[-1]["status"]
    assert "unstable in its derivatives" in r.message and "unstable in its derivatives" in r.summary()

    def exact(values):
        c = r.controller.with_values(**values)
        return np.mean([closed_loop(car, mr, c, road, duration=2.0).metrics["body_acceleration_wk_rms"]
                        for road in roads])
    tuned = {n: p["tuned"] for n, p in r.parameters.items()}
    candidates = [exact(before[-1]["parameters"]), exact(last["parameters"])]
    assert r.objective["tuned_exact"] == pytest.approx(exact(tuned), rel=1e-12)
    assert r.objective["tuned_exact"] == pytest.approx(min(candidates), rel=1e-12)
    assert r.objective["tuned_exact"] < r.objective["initial"]
    assert last["point_kept"] == (candidates[1] < candidates[0])
    capsys.readouterr()
    assert main(["tune", "--controller", "modified-skyhook+hsf", "--seeds", "1", "--duration", "2"]) == 0
    assert "unstable in its derivatives" in capsys.readouterr().out


@pytest.mark.parametrize("name, words", [
    ("passive", "passive damper .* nothing to tune"),
    ("lqr+hsf", "no parameter tuned by default .*--parameter w_body_acceleration .*--parameter v_max"),
    ("mr-constant", "controller mr-constant has .*--parameter command=MIN:MAX"),
    ("active-lqr", "controller active-lqr has no parameter tuned by default"),
    ("mpc+sfm+kalman", "Kalman filter's estimates it is not tuned: tune mpc\\+sfm instead"),
])
def test_a_controller_with_nothing_tuned_by_default_is_refused_in_the_commands_words(monkeypatch, capsys, name,
                                                                                    words):
    """On its defaults each is refused, exit 2, before any run, saying what
    could be tuned by the command's own flags (mpc+sfm+kalman ended in a
    KeyError traceback: the MPC's QP derivative read true states the
    estimated controller does not measure)."""
    import re
    from mrsuspension.cli import main
    monkeypatch.setattr(tuning, "_Case", lambda *a, **k: pytest.fail("ran"))
    monkeypatch.setattr(tuning, "closed_loop", lambda *a, **k: pytest.fail("ran"))
    assert main(["tune", "--controller", name]) == 2
    err = capsys.readouterr().err
    assert re.search(words, err) and "parameters=" not in err and "Traceback" not in err, err


def test_a_default_parameter_without_a_finite_range_is_held(setting):
    """The thesis SFM's v_max (12 V, above the damper's identified 2.25 V)
    has no range to tune in: on the defaults it is held, and said, while
    c_sky and k are tuned; named without a range it is refused."""
    car, mr = setting
    road = [ms.iso8608("C", 20.0, seed=0)]
    r = tune(car, mr, "skyhook+sfm-thesis", road, duration=0.5, smoothing=[100.0], max_iter=1)
    assert list(r.parameters) == ["c_sky", "k"]
    assert r.settings["held"] == {"v_max": 12.0}
    assert "v_max = 12 held" in r.summary()
    assert r.controller.parameter_values()["v_max"] == 12.0
    with pytest.raises(ValueError, match="no finite range"):
        tune(car, mr, "skyhook+sfm-thesis", road, parameters=["v_max"])
