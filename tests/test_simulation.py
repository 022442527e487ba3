"""Tests of mrsuspension.simulation.simulator: IDAS/CVODES runs, commands, errors, results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.dampers.base import CommandSpec
from mrsuspension.simulation.simulator import command_samples, time_grid
from mrsuspension.model.vehicle import SIGNALS, QuarterCarModel

from mrsuspension.simulation import simulator as sim_module


@pytest.fixture(scope="module")
def spencer_bump(car, spencer):
    return QuarterCarModel(car, spencer, ms.bump(start=0.1))


# -- the result ---------------------------------------------------------------------

def test_result_holds_every_state_and_signal_with_units(spencer_bump):
    r = ms.simulate(spencer_bump, duration=1.0, dt=1e-3, command=1.0)
    assert list(r.states) == ["z_b", "v_b", "z_w", "v_w", "z", "y", "u_filtered"]
    assert set(r.signals) == {v.name for v in SIGNALS} | {"command", "command_applied"}
    expected_units = {"z_b": "m", "v_b": "m/s", "z_w": "m", "v_w": "m/s", "z": "m", "y": "m",
                      "u_filtered": "V", "damper_force": "N", "mr_force": "N",
                      "body_acceleration": "m/s^2", "wheel_acceleration": "m/s^2",
                      "suspension_deflection": "m", "suspension_velocity": "m/s", "tyre_force": "N",
                      "road_displacement": "m", "road_velocity": "m/s", "command": "V"}
    for name, unit in expected_units.items():
        assert r.units[name] == unit, name
        assert r[name].shape == r.t.shape, name
        assert np.all(np.isfinite(r[name])), name
    np.testing.assert_allclose(r.t, np.arange(1001) * 1e-3, rtol=0, atol=1e-15)
    assert r["t"] is r.t
    with pytest.raises(KeyError, match="body_acceleration"):  # lists what is available
        r["no_such_signal"]
    assert r.status == "success"
    assert r.stats["solver"] == "idas" and r.stats["segments"] == 3  # before, on, after the bump
    assert r.stats["nsteps"] > 0
    assert r.equilibrium["states"]["z_b"] == pytest.approx(r["z_b"][0])


def test_passive_units_have_no_command_unit(car, passive):
    r = ms.simulate(car, passive, ms.flat(), duration=0.1)
    assert r.units["command"] == ""
    assert r.units["damper_force"] == "N"


def test_to_dict_is_json(spencer_bump):
    r = ms.simulate(spencer_bump, duration=0.5, dt=1e-3, command=1.0)
    d = r.to_dict()
    assert {"metrics", "t", "signals"} <= set(d)
    text = json.dumps(d, allow_nan=False)  # strict JSON: no NaN or Infinity
    back = json.loads(text)
    assert back["t"] == r.t.tolist()
    for name in [*r.states, *r.signals]:
        assert back["signals"][name] == pytest.approx(r[name].tolist()), name
    assert isinstance(back["metrics"], dict) and back["metrics"]
    for k, v in back["metrics"].items():
        assert v is None or isinstance(v, (int, float)), k


# -- commands ------------------------------------------------------------------------

def test_command_constant_array_callable_agree(spencer_bump):
    t = time_grid(1.0, 1e-3)
    law = lambda tk: 0.5 + 0.4 * math.sin(2 * math.pi * 3 * tk)  # noqa: E731
    r_call = ms.simulate(spencer_bump, t=t, command=law)
    r_arr = ms.simulate(spencer_bump, t=t, command=np.array([law(tk) for tk in t]))
    np.testing.assert_array_equal(r_call["command"], r_arr["command"])
    np.testing.assert_allclose(r_call["mr_force"], r_arr["mr_force"], rtol=0, atol=1e-9)
    r_const = ms.simulate(spencer_bump, t=t, command=1.5)
    r_const_arr = ms.simulate(spencer_bump, t=t, command=np.full(t.size, 1.5))
    np.testing.assert_array_equal(r_const["command"], 1.5)
    np.testing.assert_allclose(r_const["mr_force"], r_const_arr["mr_force"], rtol=0, atol=1e-9)
    assert np.max(np.abs(r_const["mr_force"] - r_call["mr_force"])) > 10  # the command matters


def test_command_step_acts_only_after_its_time(spencer_bump):
    """Zero-order hold: the value at t[k] holds over (t[k], t[k+1]]. A step to
    2 V sampled at t = 1 s changes nothing up to and including t = 1 s."""
    base = ms.simulate(spencer_bump, duration=1.5, dt=1e-3, command=0.0, rtol=1e-8, atol=1e-11)
    step = ms.simulate(spencer_bump, duration=1.5, dt=1e-3, command=lambda t: 2.0 if t >= 1.0 else 0.0,
                       rtol=1e-8, atol=1e-11)
    t = base.t
    k1 = int(np.argmin(np.abs(t - 1.0)))
    assert t[k1] == 1.0 and step["command"][k1] == 2.0 and step["command"][k1 - 1] == 0.0
    upto = t <= 1.0
    assert np.max(np.abs(step["mr_force"][upto] - base["mr_force"][upto])) < 1e-6
    # numerically zero: the Newton solve of the coupled system leaves rounding
    # of order 1e-26 V, twenty orders below any command
    assert np.max(np.abs(step["u_filtered"][upto])) < 1e-20
    assert abs(step["mr_force"][k1 + 1] - base["mr_force"][k1 + 1]) > 10.0


def test_zero_order_hold_is_exact_for_the_command_filter(spencer_bump):
    """A one-sample pulse c at t[k]: Spencer's filter u' = -eta (u - c) sees c only
    on (t[k], t[k+1]], so u(t[k+1]) = c (1 - exp(-eta dt)), then decays by
    exp(-eta dt) per sample."""
    dt, k, c = 1e-3, 300, 2.0
    t = time_grid(0.4, dt)
    cmd = np.zeros(t.size)
    cmd[k] = c
    r = ms.simulate(spencer_bump, t=t, command=cmd, rtol=1e-10, atol=1e-12)
    eta = spencer_bump.damper.parameters["eta"].value
    u = r["u_filtered"]
    assert np.max(np.abs(u[:k + 1])) < 1e-20  # numerically zero (rounding of the coupled Newton solve)
    assert u[k + 1] == pytest.approx(c * (1 - math.exp(-eta * dt)), rel=1e-6)
    np.testing.assert_allclose(u[k + 2:k + 20], u[k + 1] * np.exp(-eta * dt * np.arange(1, 19)), rtol=1e-5)


def test_command_samples():
    t = np.linspace(0, 1, 11)
    np.testing.assert_array_equal(command_samples(2.0, t), np.full(11, 2.0))
    np.testing.assert_array_equal(command_samples(lambda s: 3 * s, t), 3 * t)
    with pytest.raises(ValueError, match="11 values"):
        command_samples(np.zeros(10), t)
    with pytest.raises(ValueError, match="NaN"):
        command_samples(lambda s: math.nan, t)


def test_time_grid():
    t = time_grid(2.0, 0.01)
    assert t.size == 201 and t[0] == 0.0 and t[-1] == pytest.approx(2.0, abs=1e-15)
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        time_grid(1.0, 0.0)
    with pytest.raises(ValueError, match="at least one dt"):
        time_grid(1e-4, 1e-3)


# -- solvers and tolerances ------------------------------------------------------------------

def _breakpoint_samples(r):
    return np.isin(r.t, np.asarray(r.model.road.breakpoints))


@pytest.mark.parametrize("which", ["passive", "spencer"])
def test_idas_and_cvodes_agree(car, passive, spencer, which):
    d = passive if which == "passive" else spencer
    model = QuarterCarModel(car, d, ms.bump(start=0.1))
    kw = dict(duration=1.5, dt=1e-3, command=0.0 if which == "passive" else 1.0, rtol=1e-9, atol=1e-12)
    ra = ms.simulate(model, solver="idas", **kw)
    rc = ms.simulate(model, solver="cvodes", **kw)
    assert rc.stats["solver"] == "cvodes"
    off = ~_breakpoint_samples(ra)
    for name in [*ra.states, *ra.signals]:
        scale = max(np.max(np.abs(ra[name])), 1e-12)
        err = np.max(np.abs(ra[name][off] - rc[name][off])) / scale
        assert err < 1e-5, (name, err)  # measured below 1e-6


def test_idas_and_cvodes_agree_at_breakpoints(car, passive):
    """At a breakpoint sample (bump start and end, step instant) both solvers must
    report the same side of the discontinuity. IDAS reports the left limit
    (the segment that ends there); signals from CVODES must match."""
    for road in (ms.bump(start=0.1), ms.step()):
        model = QuarterCarModel(car, passive, road)
        kw = dict(duration=1.0, dt=1e-3, rtol=1e-9, atol=1e-12)
        ra = ms.simulate(model, solver="idas", **kw)
        rc = ms.simulate(model, solver="cvodes", **kw)
        at = _breakpoint_samples(ra)
        assert at.sum() == len(road.breakpoints)
        for name in ("road_displacement", "road_velocity", "tyre_force", "wheel_acceleration"):
            scale = max(np.max(np.abs(ra[name])), 1e-12)
            err = np.max(np.abs(ra[name][at] - rc[name][at])) / scale
            assert err < 1e-5, (road.name, name, ra.t[at], ra[name][at], rc[name][at])


def test_tolerance_convergence(spencer_bump):
    kw = dict(duration=1.5, dt=1e-3, command=1.0)
    ref = ms.simulate(spencer_bump, rtol=1e-10, atol=1e-12, **kw)
    errs = []
    for rtol in (1e-4, 1e-6, 1e-8):
        r = ms.simulate(spencer_bump, rtol=rtol, atol=rtol * 1e-3, **kw)
        errs.append(max(np.max(np.abs(r["z_b"] - ref["z_b"])) / np.max(np.abs(ref["z_b"])),
                        np.max(np.abs(r["body_acceleration"] - ref["body_acceleration"]))
                        / np.max(np.abs(ref["body_acceleration"]))))
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 1e-5, errs
    assert errs[0] < 1e-2, errs  # even a loose tolerance is not wildly off


@pytest.mark.parametrize("road", [ms.step(), ms.bump()], ids=["step", "bump-at-t0"])
def test_tight_tolerance_from_a_non_rest_start(car, passive, road):
    """IDAS at rtol 1e-10, atol 1e-13 must not fail where the state derivative is
    non-zero at a segment start (right after the step's jump; at t = 0 on a bump
    that starts rising at once). CVODES manages these tolerances."""
    model = QuarterCarModel(car, passive, road)
    kw = dict(duration=1.0, dt=1e-3, rtol=1e-10, atol=1e-13)
    rc = ms.simulate(model, solver="cvodes", **kw)
    ra = ms.simulate(model, solver="idas", **kw)
    assert np.max(np.abs(ra["z_b"] - rc["z_b"])) < 1e-8


def test_forced_failure_reports_status_and_advice(spencer_bump):
    with pytest.raises(ms.SimulationError) as info:
        ms.simulate(spencer_bump, duration=1.0, max_steps=5)
    err = info.value
    assert err.status == "IDA_TOO_MUCH_WORK"
    assert "IDA_TOO_MUCH_WORK" in str(err)
    assert "max_steps" in str(err) and err.advice in str(err)
    # the time the solver stopped at, in the run's time: five steps from rest
    assert 0.0 < err.t_failed < 1e-3 and f"t = {err.t_failed:.6g} s" in str(err)
    with pytest.raises(ms.SimulationError, match="CV_TOO_MUCH_WORK"):
        ms.simulate(spencer_bump, duration=1.0, max_steps=5, solver="cvodes")


# -- initial state ------------------------------------------------------------------------

def test_initial_override_sets_states(car, passive):
    r = ms.simulate(car, passive, ms.flat(), duration=0.2, dt=1e-3, initial={"v_b": 0.1, "z_w": 0.01})
    assert r["v_b"][0] == 0.1 and r["z_w"][0] == 0.01
    assert r["z_b"][0] == 0.0
    with pytest.raises(ValueError, match="unknown state"):
        ms.simulate(car, passive, ms.flat(), duration=0.2, initial={"v_x": 1.0})


def test_initial_override_signals_at_t0(car, passive):
    """The signals at t[0] must be those of the initial state actually used."""
    r = ms.simulate(car, passive, ms.flat(), duration=0.01, dt=1e-3, initial={"v_b": 0.1})
    c = passive.parameters["c"].value
    assert r["suspension_velocity"][0] == pytest.approx(0.1, rel=1e-12)
    assert r["damper_force"][0] == pytest.approx(c * 0.1, rel=1e-12)
    assert r["body_acceleration"][0] == pytest.approx(-c * 0.1 / car.m_b, rel=1e-12)


# -- bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    (dict(duration=-1.0), "duration"),
    (dict(duration=0.0), "duration"),
    (dict(duration=1.0, dt=-1e-3), "dt"),
    (dict(t=[0.0, 0.2, 0.1]), "increasing"),
    (dict(t=[0.0, 0.1, 0.1, 0.2]), "increasing"),
    (dict(t=[0.0]), "at least two"),
    (dict(t=[0.0, math.nan]), "finite"),
    (dict(t=[0.0, 0.1], duration=1.0), "either duration or t"),
    (dict(duration=1.0, dt=0.1, command=np.zeros(5)), "11 values"),
    (dict(duration=1.0, dt=0.1, command=lambda t: math.inf), "NaN or Inf"),
    (dict(duration=1.0, rtol=0.0), "rtol"),
    (dict(duration=1.0, atol=-1.0), "atol"),
    (dict(duration=1.0, rtol=1.0), "rtol"),
    (dict(duration=1.0, solver="lsoda"), "solver"),
    (dict(duration=1.0, max_steps=0), "max_steps"),
])
def test_bad_input_raises_before_any_work(spencer_bump, no_work, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ms.simulate(spencer_bump, **kwargs)


def test_bad_model_arguments(car, passive, spencer_bump):
    with pytest.raises(ValueError, match="damper and a road"):
        ms.simulate(car, passive)
    with pytest.raises(ValueError, match="only with a QuarterCar"):
        ms.simulate(spencer_bump, passive, ms.flat())
    with pytest.raises(ValueError, match="damper and a road"):
        ms.simulate("thesis")  # a vehicle preset's name is a car: it still needs a damper and a road
    with pytest.raises(TypeError, match="QuarterCarModel"):
        ms.simulate(3.0)
    with pytest.raises(ms.ParameterError, match="no_such"):
        ms.simulate(spencer_bump, duration=0.1, parameters={"no_such": 1.0})


def test_parameter_override(car, passive):
    base = ms.simulate(car, passive, ms.bump(), duration=1.0)
    stiff = ms.simulate(car, passive, ms.bump(), duration=1.0, parameters={"c": 3000.0})
    same = ms.simulate(car, ms.damper("passive", {"c": 3000.0}), ms.bump(), duration=1.0)
    np.testing.assert_allclose(stiff["z_b"], same["z_b"], rtol=0, atol=1e-12)
    assert np.max(np.abs(stiff["z_b"] - base["z_b"])) > 1e-3


def test_bad_input_with_a_car_raises_before_tabulating(car, passive, no_work, monkeypatch):
    # With a car and a many-sine road, simulate() samples the road: that is
    # work too, and must not happen before the arguments are checked.
    def boom(*args, **kwargs):
        raise AssertionError("road sampled before the input was checked")
    monkeypatch.setattr(sim_module, "sampled", boom)
    road = ms.iso8608("C", speed=20.0)
    for kwargs, match in ((dict(rtol=0.0), "rtol"), (dict(solver="lsoda"), "solver"),
                          (dict(max_steps=0), "max_steps"), (dict(command=np.zeros(3)), "values")):
        with pytest.raises(ValueError, match=match):
            ms.simulate(car, passive, road, duration=1.0, **kwargs)


def test_tabulated_iso_road_matches_exact_sum(car, spencer):
    road = ms.iso8608("C", speed=20.0, seed=4)
    kw = dict(duration=1.0, dt=1e-3, command=1.0, rtol=1e-8, atol=1e-11)
    tab = ms.simulate(car, spencer, road, **kw)
    exact = ms.simulate(car, spencer, road, road_step=None, **kw)
    assert isinstance(tab.road, ms.roads.Sampled)
    assert isinstance(exact.road, ms.roads.SumOfSines)
    err = tab.stats["road_tabulation_error"]
    assert err["height"] < 1e-4 * err["height_rms"]
    np.testing.assert_allclose(tab["road_displacement"], road(tab.t)[0], rtol=0, atol=1e-4 * err["height_rms"])
    for name in ("z_b", "z_w", "body_acceleration"):
        scale = np.max(np.abs(exact[name]))
        assert np.max(np.abs(tab[name] - exact[name])) < 1e-3 * scale, name


@pytest.mark.parametrize("overrides, message", [
    ({"m_b": -1.0}, "'m_b'"),
    ({"k9": 1.0}, "unknown name(s) k9"),
    ({"eta": "fast"}, "'eta' must be a number in 1/s"),
])
def test_bad_parameter_overrides_are_rejected(overrides, message):
    car, d = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    with pytest.raises(ms.ParameterError) as err:
        ms.simulate(car, d, ms.bump(), duration=0.1, parameters=overrides)
    assert message in str(err.value)


def test_bad_initial_state_is_rejected():
    car, d = ms.load_vehicle("thesis"), ms.load_damper("passive")
    with pytest.raises(ValueError, match="state 'v_b' must be a finite number"):
        ms.simulate(car, d, ms.bump(), duration=0.1, initial={"v_b": math.nan})


def test_densely_varying_command_follows_the_zero_order_hold(spencer_bump):
    """More command changes than simulate restarts for (one per 1 ms sample):
    CasADi's own reset handles them. Spencer's filter u' = -eta (u - c) under a
    zero-order hold has the exact recursion u[k+1] = u[k] a + c[k] (1 - a),
    a = exp(-eta dt)."""
    dt = 1e-3
    t = time_grid(0.6, dt)
    cmd = 1.0 + np.sin(2 * math.pi * 3.0 * t)
    r = ms.simulate(spencer_bump, t=t, command=cmd, rtol=1e-8)
    eta = spencer_bump.damper.parameters["eta"].value
    a = math.exp(-eta * dt)
    u = np.empty_like(t)
    u[0] = cmd[0]
    for k in range(t.size - 1):
        u[k + 1] = u[k] * a + cmd[k] * (1 - a)
    # measured 4.3e-7 V at rtol 1e-8 (1.4e-4 V at the default 1e-6: the reset at
    # each change starts IDAS from an inexact derivative)
    np.testing.assert_allclose(r["u_filtered"], u, rtol=0, atol=1e-6)


def test_commands_outside_the_identified_range_warn_and_are_recorded(car, spencer, passive):
    with pytest.warns(RuntimeWarning, match=r"command 12 V: damper 'spencer1997' was identified for voltage 0-2.25 V"):
        r = ms.simulate(car, spencer, ms.bump(), duration=0.2, command=12.0)
    assert r.stats["command_outside_range"] == [12.0]
    with pytest.warns(RuntimeWarning, match="takes no command"):
        ms.simulate(car, passive, ms.bump(), duration=0.2, command=1.0)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = ms.simulate(car, spencer, ms.bump(), duration=0.2, command=2.25)
    assert "command_outside_range" not in r.stats


def test_command_applied_is_the_command_that_produced_each_sample(car):
    # Bingham with a command-dependent Coulomb force: its force at t[k] uses the
    # command held over (t[k-1], t[k]]
    d = ms.damper("bingham", {"c0": 1000.0, "fc": 0.0, "fc_b": 1000.0, "f0": 0.0},
                  command=CommandSpec("voltage", 0.0, 1.0))
    t = time_grid(0.2, 1e-3)
    cmd = np.where(t >= 0.1, 1.0, 0.0)
    r = ms.simulate(car, d, ms.bump(), t=t, command=cmd)
    k = int(np.argmin(np.abs(t - 0.1)))
    assert r["command"][k] == 1.0 and r["command_applied"][k] == 0.0 and r["command_applied"][k + 1] == 1.0
    coulomb = r["mr_force"] - 1000.0 * r["suspension_velocity"]
    np.testing.assert_allclose(coulomb, 1000.0 * r["command_applied"] * np.tanh(r["suspension_velocity"] / d.smoothing),
                               atol=1e-6)


def test_step_at_the_first_output_time_is_applied(car, passive):
    late = ms.simulate(car, passive, ms.step(time=0.5), duration=3.5)
    now = ms.simulate(car, passive, ms.step(time=0.0), t=late.t[500:] - 0.5)
    # the same response, shifted: the step at t0 is not dropped
    np.testing.assert_allclose(now["z_b"], late["z_b"][500:], atol=1e-6)
    assert now["z_b"][0] == 0.0 and now["road_displacement"][0] == 0.0  # left limit at t0
    assert now["z_b"].max() > 0.07


def test_duration_must_be_a_whole_number_of_steps():
    with pytest.raises(ValueError, match="whole number of output steps"):
        time_grid(2.5, 1.0)
    assert time_grid(1.0, 1e-3).size == 1001


def test_overrides_are_checked_by_the_damper_itself(car, spencer):
    with pytest.raises(ms.ParameterError, match="beta \\+ gamma must be positive"):
        ms.simulate(car, spencer, ms.bump(), duration=0.1, parameters={"beta": -4e6})


@pytest.mark.parametrize("command", ["1.5", True])
def test_non_numeric_commands_are_rejected(car, spencer, command):
    with pytest.raises(ValueError, match="command must"):
        ms.simulate(car, spencer, ms.bump(), duration=0.1, command=command)


def test_first_sample_signals_agree_with_the_moving_road(car, spencer):
    # a random road moves at t0: the algebraic tyre force at t0 must include it,
    # as the road_velocity output does
    r = ms.simulate(car, spencer, ms.random_road(seed=1), duration=0.1, command=1.0)
    p = car.parameters.valuesdict()
    assert abs(r["road_velocity"][0]) > 0.01
    expected = p["k_w"] * (r["road_displacement"][0] - r["z_w"][0]) + p["c_w"] * (r["road_velocity"][0] - r["v_w"][0])
    assert r["tyre_force"][0] == pytest.approx(expected, rel=1e-12, abs=1e-9)


def test_cvodes_on_a_sampled_iso_road_agrees_with_idas(car, spencer):
    """The algebraic signals stay explicit through the sampled road's lookup
    tables, so CVODES can run it, and both solvers' signals agree."""
    road = ms.iso8608("C", speed=20.0, seed=2)
    kw = dict(duration=1.0, dt=1e-3, command=1.0, rtol=1e-8, atol=1e-11)
    ra = ms.simulate(car, spencer, road, solver="idas", **kw)
    rc = ms.simulate(car, spencer, road, solver="cvodes", **kw)
    for name in ("z_b", "z_w", "damper_force", "tyre_force", "body_acceleration"):
        scale = np.max(np.abs(ra[name]))
        assert np.max(np.abs(ra[name] - rc[name])) < 1e-5 * scale, name


# -- long runs: metrics only, streaming, tables ------------------------------------------

def test_metrics_only_run_has_the_same_metrics(car, spencer):
    road = ms.iso8608("C", speed=20.0, seed=3)
    full = ms.simulate(car, spencer, road, duration=3.0, command=1.0)
    lean = ms.simulate(car, spencer, road, duration=3.0, command=1.0, signals=False)
    assert lean.metrics == full.metrics  # the same samples, accumulated the same way
    assert not lean.kept_signals and lean.t is None
    with pytest.raises(KeyError, match="signals=True"):
        lean["z_b"]
    # and the metrics of the kept signals, computed afresh, agree
    from mrsuspension.simulation.metrics import metrics
    again = metrics(full)
    for k, v in full.metrics.items():
        assert v == pytest.approx(again[k], rel=1e-12, nan_ok=True), k


def test_on_chunk_streams_every_sample_once_in_order(car, spencer):
    chunks = []
    r = ms.simulate(car, spencer, ms.bump(start=0.1), duration=5.0, command=lambda t: 1.0 if t < 2 else 0.5,
                    on_chunk=lambda t, values: chunks.append((t.copy(), {k: v.copy() for k, v in values.items()})))
    t = np.concatenate([c[0] for c in chunks])
    np.testing.assert_array_equal(t, r.t)
    assert len(chunks) > 2  # a 5 s run comes in several chunks
    for name in [*r.states, *r.signals]:
        np.testing.assert_array_equal(np.concatenate([c[1][name] for c in chunks]), r[name], err_msg=name)
    assert set(chunks[0][1]) == set(r.states) | set(r.signals)
    assert set(sim_module.signal_units(r.model)) == set(chunks[0][1])


def test_chunk_size_does_not_change_the_result(car, spencer, monkeypatch):
    """Chunk boundaries are exact restarts: results agree to the tolerance."""
    road = ms.random_road(seed=4)
    a = ms.simulate(car, spencer, road, duration=2.0, command=1.0, rtol=1e-9, atol=1e-12)
    monkeypatch.setattr(sim_module, "CHUNK", 97)
    b = ms.simulate(car, spencer, road, duration=2.0, command=1.0, rtol=1e-9, atol=1e-12)
    assert b.stats["calls"] >= 2000 // 97
    for name in ("z_b", "z_w", "z", "damper_force"):
        scale = np.max(np.abs(a[name]))
        assert np.max(np.abs(a[name] - b[name])) < 1e-6 * scale, name


def test_to_dataframe(car, spencer):
    r = ms.simulate(car, spencer, ms.bump(), duration=0.2, command=1.0)
    df = r.to_dataframe()
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), r.t)
    assert list(df.columns) == [*r.states, *r.signals]
    np.testing.assert_array_equal(df["damper_force"].to_numpy(), r["damper_force"])
    assert df.attrs["units"]["damper_force"] == "N" and df.attrs["units"]["t"] == "s"
    lean = ms.simulate(car, spencer, ms.bump(), duration=0.2, command=1.0, signals=False)
    with pytest.raises(ValueError, match="signals=True"):
        lean.to_dataframe()


def test_memory_is_refused_before_work(car, spencer, no_work, monkeypatch):
    monkeypatch.setattr(sim_module, "available_memory", lambda: 1e9)  # a 1 GB machine
    with pytest.raises(MemoryError, match=r"would need about .* GB.*larger dt or a shorter duration, or keep only the metrics \(signals=False\)"):
        ms.simulate(car, spencer, ms.bump(), duration=36000.0, dt=1e-3)  # ten hours at 1 kHz: 5.8 GB
    # the same run, metrics only, fits
    assert sim_module.estimate_memory(36_000_001, 20, keep=False) < 0.8e9


def test_solver_options_reach_idas_and_bad_ones_are_refused_first():
    """simulate(solver_options=...) hands IDAS options through: a first-order
    method (max_order 1) needs more steps (25 times, measured) for the same
    tolerance and lands on nearly the same answer; an unknown name, a wrong type or an option
    the kernel sets itself is refused before any work."""
    import mrsuspension as ms
    from mrsuspension.checks import BadInput, BadType
    car, mr = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    base = ms.simulate(car, mr, ms.bump(), duration=1.0, command=1.0)
    low = ms.simulate(car, mr, ms.bump(), duration=1.0, command=1.0, solver_options={"max_order": 1})
    assert low.stats["nsteps"] > 2 * base.stats["nsteps"]
    # both control the local error to rtol 1e-6; the global difference measured 3.2e-4 of the range
    assert np.max(np.abs(low["z_b"] - base["z_b"])) < 1e-3 * np.ptp(base["z_b"])
    for bad, kind, words in [({"max_ordr": 2}, BadInput, "Unknown option: max_ordr"),
                             ({"max_order": "two"}, BadInput, "cannot be cast"),
                             ({"reltol": 1e-3}, BadInput, "give rtol="), ("max_order=1", BadType, "dict")]:
        with pytest.raises(kind, match=words):
            ms.simulate(car, mr, ms.bump(), duration=1.0, command=1.0, solver_options=bad)


def test_a_car_and_a_damper_may_be_given_by_preset_name(car, spencer):
    """simulate('thesis', 'spencer1997', 'bump') is the run of the loaded presets."""
    by_name = ms.simulate("thesis", "spencer1997", "bump", duration=0.5)
    loaded = ms.simulate(car, spencer, ms.bump(), duration=0.5)
    assert by_name.metrics == loaded.metrics
    with pytest.raises(ms.PresetError, match="no vehicle preset named 'nope'"):
        ms.simulate("nope", "spencer1997", "bump", duration=0.5)


def test_a_result_reports_and_plots_itself(car, spencer):
    """report() lists every metric with its unit, plot() draws the run;
    a metrics-only run says it has no series to plot."""
    import matplotlib
    matplotlib.use("Agg")
    r = ms.simulate(car, spencer, ms.bump(), duration=0.5)
    text = r.report()
    assert "damper spencer1997" in text and "body_acceleration_wk_rms     m/s^2" in text
    assert f"{r.metrics['suspension_travel_rms']:12.5g}" in text
    fig = r.plot()
    assert len(fig.axes) == 4 and fig.axes[0].lines
    lean = ms.simulate(car, spencer, ms.bump(), duration=0.5, signals=False)
    with pytest.raises(ValueError, match="kept only its metrics"):
        lean.plot()
