"""Tests of mrsuspension.control.laws: one sample of each law, computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrsuspension.control.laws import (LawContext, controller, direct, groundhook, hsf, hybrid, lqr_law,
                                       modified_skyhook, sfm, sfm_thesis, skyhook)
from mrsuspension.model.parameters import ParameterError

CTX = LawContext(period=1e-3, command_min=0.0, command_max=2.25)


def one_sample(c, m: dict, s=(), ctx=CTX):
    """(command, s_next, F_d) of controller ``c`` for measurements ``m``."""
    step, _ = c.function(ctx)
    mv = [m[n] for n in c.needs]
    theta = [p.value for p in c.parameters]
    u, s_next, f_d = step(mv, list(s), theta)
    return float(u), np.asarray(s_next).ravel(), float(f_d)


MOTION = dict(body_velocity=0.3, wheel_velocity=-0.2, suspension_velocity=0.5, body_acceleration=1.0,
              suspension_deflection=0.01)


@pytest.mark.parametrize("law, expected", [
    (skyhook(5000.0), 5000.0 * 0.3),                                   # eq. 3.41: c_sky z_b'
    (groundhook(4000.0), -4000.0 * -0.2),                              # -c_gnd z_w'
    (hybrid(5000.0, 0.25), 5000.0 * (0.25 * 0.3 - 0.75 * -0.2)),
    (modified_skyhook(5000.0, 0.5), 5000.0 * (0.5 * 0.3 + 0.5 * (0.3 - -0.2))),  # eq. 3.42, corrected
])
def test_system_laws_by_hand(law, expected):
    _, _, f_d = one_sample(controller(law, direct()), {**MOTION, "damper_force": 0.0})
    assert f_d == pytest.approx(expected, rel=1e-14)


def test_modified_skyhook_blends_skyhook_and_passive():
    m = {**MOTION, "damper_force": 0.0}
    sky = one_sample(controller(modified_skyhook(3000.0, 1.0), direct()), m)[2]
    passive = one_sample(controller(modified_skyhook(3000.0, 0.0), direct()), m)[2]
    assert sky == pytest.approx(3000.0 * 0.3)
    assert passive == pytest.approx(3000.0 * (0.3 - -0.2))


@pytest.mark.parametrize("f_d, f, expected", [
    (1500.0, 1000.0, 2.25),    # same sign, more force wanted: full command
    (800.0, 1000.0, 0.0),      # less wanted
    (-1500.0, 1000.0, 0.0),    # opposite signs
    (-1500.0, -1000.0, 2.25),
    (1500.0, 0.0, 0.0),        # H(0) = 0
])
def test_hsf_eq_3_38(f_d, f, expected):
    c = controller(skyhook(abs(f_d) / 0.3), hsf())
    u, _, got = one_sample(c, {**MOTION, "body_velocity": math.copysign(0.3, f_d), "damper_force": f})
    assert got == pytest.approx(f_d)
    assert u == expected


def _sfm_by_hand(f_d, f, f_prev, v_max, k, n, period):
    """Eq. 3.39-3.40 term by term, in plain Python."""
    sgn = lambda a: int(a > 0) - int(a < 0)  # noqa: E731
    v1 = v_max / (2 * n) * sum(sgn((f_d - (1 + k * j) * f) * f) + 1 for j in range(n))
    rate = (f - f_prev) / period
    at_top = (sgn(v1 - v_max) + 1) / 2
    shrinking = (1 - sgn(f * rate)) / 2
    v2 = 1 - (1 if (at_top != 0 and shrinking != 0) else 0)
    return v1 * v2


@pytest.mark.parametrize("f_d, f, f_prev", [
    (1000.0, 300.0, 290.0),    # F_d / F = 3.33: levels j = 0, 1, 2 -> 3/6 of V_max
    (1000.0, 100.0, 90.0),     # ratio 10 > 6: full command, force growing: kept
    (1000.0, 100.0, 110.0),    # full command, force shrinking: dropped to 0 (eq. 3.39b)
    (-1000.0, -300.0, -290.0),
    (1000.0, -300.0, -290.0),  # opposite signs: 0
    (200.0, 300.0, 300.0),     # ratio < 1: 0
    (600.0, 300.0, 300.0),     # ratio exactly 2: level j = 1 gives sgn(0) = 0, half a level
])
def test_sfm_eq_3_39_3_40(f_d, f, f_prev):
    c = controller(skyhook(abs(f_d) / 0.3), sfm(2.25, 1.0, 6))
    u, s_next, _ = one_sample(c, {**MOTION, "body_velocity": math.copysign(0.3, f_d), "damper_force": f},
                              s=[f_prev])
    assert u == pytest.approx(_sfm_by_hand(f_d, f, f_prev, 2.25, 1.0, 6, 1e-3), abs=1e-15)
    assert s_next[0] == f  # the sampled force is remembered for the next rate


def test_sfm_levels_are_fractions_of_v_max():
    c = controller(skyhook(1000.0 / 0.3), sfm(2.25, 1.0, 6))
    u, _, _ = one_sample(c, {**MOTION, "damper_force": 300.0}, s=[290.0])
    assert u == pytest.approx(2.25 * 3 / 6)


def test_sfm_defaults_to_the_damper_maximum_and_thesis_setting_is_12_v():
    c = controller(skyhook(1000.0 / 0.3), sfm())
    assert [p.name for p in c.parameters] == ["c_sky", "k"]
    u, _, _ = one_sample(c, {**MOTION, "damper_force": 100.0}, s=[90.0])
    assert u == 2.25
    t = controller(skyhook(1000.0 / 0.3), sfm_thesis())
    assert t.name == "skyhook+sfm-thesis"
    assert t.parameter_values()["v_max"] == 12.0 and t.parameter_values()["k"] == 1.0
    u, _, _ = one_sample(t, {**MOTION, "damper_force": 100.0}, s=[90.0])
    assert u == 12.0
    assert "2.25" in sfm_thesis.__doc__  # it says how far outside Spencer's range 12 V is


def test_lqr_law_regulates_deviations_from_rest():
    k = [1000.0, 2000.0, -3000.0, 400.0]
    c = controller(lqr_law(k), direct("ideal-active"))
    rest = dict(suspension_deflection=0.002, tyre_deflection=-0.001)
    ctx = LawContext(1e-3, -math.inf, math.inf, rest)
    m = dict(suspension_deflection=0.012, body_velocity=0.3, tyre_deflection=0.004, wheel_velocity=-0.2)
    _, _, f_d = one_sample(c, m, ctx=ctx)
    q = [0.01, 0.3, 0.005, -0.2]
    assert f_d == pytest.approx(-sum(a * b for a, b in zip(k, q)))


def test_clipped_lqr_gives_no_force_that_would_put_energy_in():
    k = [0.0, -5000.0, 0.0, 0.0]  # F_d = 5000 z_b'
    c = controller(lqr_law(k, clip=True), direct())
    m = dict(suspension_deflection=0.0, body_velocity=0.3, tyre_deflection=0.0, wheel_velocity=0.0)
    assert one_sample(c, {**m, "suspension_velocity": 0.1})[2] == pytest.approx(1500.0)
    assert one_sample(c, {**m, "suspension_velocity": -0.1})[2] == 0.0


def test_controller_names_and_parameters():
    c = controller("modified-skyhook", "sfm", c_sky=4000.0)
    assert c.name == "modified-skyhook+sfm"
    assert c.parameter_values() == {"c_sky": 4000.0, "alpha": 0.5, "k": 1.0}
    assert c.needs == ("body_velocity", "wheel_velocity", "damper_force")
    assert controller("skyhook", "ideal").plant == "ideal-semi-active"
    assert controller("skyhook", "active").plant == "ideal-active"


def test_bad_controller_input_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown system controller 'sky'"):
        controller("sky", "sfm")
    with pytest.raises(ValueError, match="unknown damper controller"):
        controller("skyhook", "pid")
    with pytest.raises(ParameterError, match="unknown parameter"):
        controller("skyhook", "sfm", c_gnd=1.0)
    with pytest.raises(ParameterError, match="alpha"):
        controller("modified-skyhook", "sfm", alpha=2.0)
    with pytest.raises(ParameterError, match="c_sky"):
        controller("skyhook", "sfm", c_sky=math.nan)
    with pytest.raises(ValueError, match="gain"):
        lqr_law([1.0, 2.0])
    with pytest.raises(ValueError, match="n must be"):
        sfm(n=0)


def test_a_controller_by_its_comparison_name_is_the_two_layers():
    """controller('skyhook+sfm') is controller('skyhook', 'sfm'); a name
    without its damper layer is refused, naming the form."""
    from mrsuspension.checks import BadInput
    from mrsuspension.control.laws import controller
    one, two = controller("skyhook+sfm", c_sky=4000.0), controller("skyhook", "sfm", c_sky=4000.0)
    assert one.name == two.name == "skyhook+sfm"
    assert [(p.name, p.value) for p in one.parameters] == [(p.name, p.value) for p in two.parameters]
    with pytest.raises(BadInput, match="SYSTEM\\+DAMPER"):
        controller("skyhook")


@pytest.mark.parametrize("layer", [sfm, hsf])
def test_v_max_is_declared_from_the_dampers_range_and_gives_the_same_command(layer):
    """On a damper, SFM's and HSF's v_max is a parameter at the range's
    top, bounded by the range and fixed (tuned only when named); the law's
    command is the one it gave without it, sample by sample."""
    bare = controller(skyhook(1000.0 / 0.3), layer())
    c = bare.on_damper(0.0, 2.25)
    (v,) = [p for p in c.parameters if p.name == "v_max"]
    assert (v.value, v.min, v.max, v.fixed) == (2.25, 0.0, 2.25, True)
    assert [p.name for p in c.parameters if not p.fixed] == [p.name for p in bare.parameters]
    commands = set()
    for f, f_prev in ((100.0, 90.0), (300.0, 290.0), (-50.0, -40.0), (2000.0, 2100.0)):
        m = {**MOTION, "damper_force": f}
        s = [f_prev] if layer is sfm else []
        (u, s1, f_d), (u0, s0, f_d0) = one_sample(c, m, s), one_sample(bare, m, s)
        assert (u, f_d) == (u0, f_d0) and np.array_equal(s1, s0)
        commands.add(u)
    assert len(commands) > 1  # the samples reach different commands
    half = c.with_values(v_max=1.125)
    assert one_sample(half, {**MOTION, "damper_force": 100.0}, [90.0] if layer is sfm else [])[0] == 1.125
    with pytest.raises(ParameterError, match="outside"):
        c.with_values(v_max=3.0)  # beyond the damper's range
    # a v_max given to the layer is kept; no finite range declares nothing
    t = controller(skyhook(), sfm_thesis()).on_damper(0.0, 2.25)
    assert t.parameter_values()["v_max"] == 12.0 and [p.max for p in t.parameters if p.name == "v_max"] == [math.inf]
    assert bare.on_damper(0.0, math.inf) is bare


def test_sfm_n_is_an_integer_and_says_so():
    c = controller(skyhook(), sfm(n=4))
    why = c.not_tunable("n")
    assert "integer" in why and "gradients cannot tune it" in why and "for each N" in why and "here 4" in why
    assert c.not_tunable("c_sky") is None and c.not_tunable("unknown") is None
    assert "command range" in c.not_tunable("v_max")  # not declared until the controller meets a damper
    assert c.on_damper(0.0, 2.25).not_tunable("v_max") is None
    assert controller(skyhook(), hsf()).not_tunable("n") is None  # HSF is on-off: no levels to count
