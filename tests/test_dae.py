"""Tests of mrsuspension.model.dae: the model container and its composition."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.model.dae import DAE, Variable
from mrsuspension.model.parameters import Parameter, ParameterError
from mrsuspension.simulation.stepper import Kernel
from mrsuspension.model.vehicle import QuarterCarModel


def test_damper_dae_is_the_one_symbolic_setup():
    d = ms.load_damper("spencer1997")
    dae = d.dae()
    assert dae is d.dae()  # built once
    assert dae.input_names == ["command", "x", "v"]
    assert dae.output_names == ["force"]
    assert dae.state_names == ["z", "y", "u_filtered"]
    assert dae.units()["command"] == "V" and dae.units()["c0b"] == "N s/(m V)"
    # at rest with y = x the force is the accumulator's k1 (x - x0)
    f = ca.Function("f", [dae.x, dae.p, dae.u], [dae.output])
    q = d.parameters.valuesdict()
    x = 0.01
    val = float(f([0.0, x, 1.0], dae.parameter_vector(), [1.0, x, 0.0]))
    assert val == pytest.approx(q["k1"] * (x - q["x0"]), rel=1e-12)


def test_parameters_carry_bounds_and_fixed_flags():
    """A fit reads value, bounds and fixed flag of every parameter from the model."""
    car = ms.load_vehicle("thesis")
    d = ms.load_damper("spencer1997")
    model = QuarterCarModel(car, d)
    by_name = {q.name: q for q in model.dae.parameters}
    assert by_name["m_b"].value == 380.0 and by_name["m_b"].unit == "kg" and by_name["m_b"].min == 1e-9
    assert by_name["x0"].min == -math.inf  # an offset may be negative
    assert by_name["eta"].min > 0
    assert all(isinstance(q, Parameter) for q in model.dae.parameters)
    fixed = model.dae.with_parameters([Parameter("A", 301.0, "", min=0.0, fixed=True)])
    assert "A" not in [q.name for q in fixed.free_parameters()]
    assert "A" in [q.name for q in model.dae.free_parameters()]
    with pytest.raises(ParameterError, match="no parameter"):
        model.dae.with_parameters([Parameter("nope", 1.0)])


def test_quarter_car_has_the_road_as_an_input():
    model = QuarterCarModel(ms.load_vehicle("thesis"), ms.load_damper("passive"))
    dae = model.dae
    assert dae.input_names == ["command", "road_displacement", "road_velocity"]
    assert dae.units()["road_displacement"] == "m" and dae.units()["road_velocity"] == "m/s"
    # the linear car's disturbance input: d(wheel acceleration)/d(road) = k_w / m_w, c_w / m_w
    car = model.car
    jac = ca.Function("j", [dae.x, dae.z, dae.p, dae.u], [ca.jacobian(dae.ode, dae.u)])
    J = np.asarray(jac(np.zeros(4), np.zeros(4), dae.parameter_vector(), [0.0, 0.0, 0.0]))
    assert J[3, 1] == pytest.approx(car.k_w / car.m_w, rel=1e-14)
    assert J[3, 2] == pytest.approx(car.c_w / car.m_w, rel=1e-14)
    assert np.all(J[:3, 1:] == 0)


def test_closing_with_a_road_reports_it_as_an_output():
    model = QuarterCarModel(ms.load_vehicle("thesis"), ms.load_damper("passive"))
    road = ms.bump()
    closed = model.on_road(road)
    assert closed is model.on_road(road)
    assert closed.input_names == ["command"]
    assert closed.output_names[-2:] == ["road_displacement", "road_velocity"]
    assert closed.parameter_names[-1] == "road_piece"
    f = closed.output_function()
    y = np.asarray(f(0.25, np.zeros(4), np.zeros(4), [*model.dae.parameter_vector(), 1.0], 0.0)).ravel()
    assert y[-2] == pytest.approx(road(0.25)[0], rel=1e-14)


def test_close_and_promote():
    t, x, u = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("u", 2)
    p = ca.SX.sym("k")
    dae = DAE(t=t, x=x, z=ca.SX(0, 1), p=p, u=u, ode=-p * x + u[0] * u[1], alg=ca.SX(0, 1),
              states=(Variable("x", "m"),), algebraic=(), parameters=(Parameter("k", 2.0, "1/s"),),
              inputs=(Variable("a", "m/s"), Variable("b", "")), outputs=(Variable("double", "m"),),
              output=2 * x)
    closed = dae.close({"b": ca.sin(t)})
    assert closed.input_names == ["a"] and closed.output_names == ["double", "b"]
    f = closed.function()
    assert float(f(0.5, 1.0, [], [2.0], [3.0])[0]) == pytest.approx(-2.0 + 3.0 * math.sin(0.5), rel=1e-15)
    with pytest.raises(ValueError, match="no input"):
        dae.close({"c": t})
    promoted = dae.promote(["double"])
    assert promoted.algebraic_names == ["double"] and promoted.output_names == []
    g = promoted.explicit_algebraic()
    assert g is not None
    assert float(ca.Function("g", [promoted.x], [g])(0.7)) == pytest.approx(1.4, rel=1e-15)


def test_explicit_algebraic_refuses_an_implicit_residual():
    t, x, z = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("z")
    dae = DAE(t=t, x=x, z=z, p=ca.SX(0, 1), u=ca.SX(0, 1), ode=-x, alg=z * z * z + z - x,
              states=(Variable("x", ""),), algebraic=(Variable("z", ""),), parameters=(), inputs=())
    assert dae.explicit_algebraic() is None
    k = Kernel(dae)  # IDAS handles it, the start by Newton
    xs, zs, _ = k.integrate(np.linspace(0, 1, 5), [2.0], [], [], z0=[0.5])
    np.testing.assert_allclose(zs[0] ** 3 + zs[0], xs[0], rtol=1e-5)
    with pytest.raises(ValueError, match="cvodes"):
        Kernel(dae, solver="cvodes")


def test_names_must_be_unique_and_sizes_match():
    t, x = ca.SX.sym("t"), ca.SX.sym("x")
    with pytest.raises(ValueError, match="unique"):
        DAE(t=t, x=x, z=ca.SX(0, 1), p=ca.SX.sym("p"), u=ca.SX(0, 1), ode=-x, alg=ca.SX(0, 1),
            states=(Variable("a", ""),), algebraic=(), parameters=(Parameter("a", 1.0),), inputs=())
    with pytest.raises(ValueError, match="symbols but"):
        DAE(t=t, x=x, z=ca.SX(0, 1), p=ca.SX(0, 1), u=ca.SX(0, 1), ode=-x, alg=ca.SX(0, 1),
            states=(), algebraic=(), parameters=(), inputs=())
