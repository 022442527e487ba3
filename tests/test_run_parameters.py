"""A run's parameter overrides are checked once into one value, and a preset
is read into one checked document: what the simulation, the closed loop,
the linearisation and the loader share (issue 17, data travelling back and
forth)."""

from __future__ import annotations

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.linear import linearize
from mrsuspension.model import presets
from mrsuspension.model.parameters import Parameters
from mrsuspension.model.vehicle import QuarterCarModel, RunParameters

OVERRIDES = {"m_b": 300.0, "c_w": 150, "c0a": np.float64(600.0)}


@pytest.fixture(scope="module")
def model():
    return QuarterCarModel(ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car"))


def test_resolved_values_are_the_nominal_ones_with_the_overrides(model):
    run = model.resolve_parameters(OVERRIDES)
    assert isinstance(run, RunParameters)
    assert run.overrides == {"m_b": 300.0, "c_w": 150.0, "c0a": 600.0}
    assert all(type(v) is float for v in run.overrides.values())
    assert list(run) == list(model.dae.parameter_names)
    np.testing.assert_array_equal(run.vector, np.asarray(model.dae.parameter_vector(OVERRIDES), dtype=float))
    assert run["m_w"] == model.car.m_w and run["m_b"] == 300.0


def test_a_resolved_value_is_handed_on_not_checked_again(model, monkeypatch):
    run = model.resolve_parameters(OVERRIDES)
    assert model.resolve_parameters(run) is run
    calls = []
    monkeypatch.setattr(type(model.damper), "with_values",
                        lambda self, **v: calls.append(v) or self)
    model.equilibrium(0.5, parameters=run, road_height=0.0)
    model.jump(np.zeros(len(model.dae.state_names)), 0.01, run)
    assert calls == []  # the damper's relations were checked once, when resolved
    model.resolve_parameters(OVERRIDES)
    assert calls == [{"c0a": 600.0}]


def test_another_models_resolved_value_is_checked_on_this_one(model):
    other = QuarterCarModel(ms.load_vehicle("passenger-car"), ms.load_damper("passive"))
    run = other.resolve_parameters({"m_b": 300.0})
    mine = model.resolve_parameters(run)
    assert mine is not run and mine.model is model
    np.testing.assert_array_equal(mine.vector, model.resolve_parameters({"m_b": 300.0}).vector)
    with pytest.raises(ms.ParameterError, match="unknown name"):
        other.resolve_parameters(model.resolve_parameters({"c0a": 600.0}))


def test_the_vector_is_a_fresh_array(model):
    run = model.resolve_parameters(OVERRIDES)
    v = run.vector
    v[:] = 0.0
    assert run.vector[0] == 300.0


def test_dict_and_resolved_value_give_the_same_equilibrium_jump_and_linearisation(model):
    run = model.resolve_parameters(OVERRIDES)
    a = model.equilibrium(0.5, parameters=OVERRIDES, road_height=0.01)
    b = model.equilibrium(0.5, parameters=run, road_height=0.01)
    np.testing.assert_array_equal(a["x"], b["x"])
    np.testing.assert_array_equal(model.jump(a["x"], 0.02, OVERRIDES), model.jump(a["x"], 0.02, run))
    # the jump reads the overridden tyre damping and wheel mass: c_w delta / m_w
    assert model.jump(a["x"], 0.02, run)[3] - a["x"][3] == pytest.approx(150.0 * 0.02 / model.car.m_w, rel=1e-12)
    s1, s2 = linearize(model, 0.5, parameters=OVERRIDES), linearize(model, 0.5, parameters=run)
    np.testing.assert_array_equal(s1.A, s2.A)


@pytest.mark.parametrize("bad", [[("m_b", 1.0)], (("m_b", 1.0),)])
def test_closed_loop_refuses_overrides_that_are_not_a_mapping(bad):
    # it used to pass the check (dict() of pairs) and fail later with an AttributeError
    with pytest.raises(ms.ParameterError, match=r"parameters must be a dict \{name: value in SI\}"):
        ms.closed_loop("passenger-car", "spencer1997-passenger-car", ms.controller("skyhook+sfm"), ms.bump(),
                       duration=0.05, parameters=bad)


def test_check_parameters_keeps_its_call_form(model):
    assert model.check_parameters(None).overrides == {}
    with pytest.raises(ms.ParameterError, match="outside its bounds"):
        model.check_parameters({"m_b": -1.0})


@pytest.mark.parametrize("preset", [p for p in presets.list_presets()], ids=lambda p: p.path.stem)
def test_a_presets_parameters_are_what_from_specs_makes_of_them(preset):
    # the loader builds Parameters itself, once: it must be what the checked
    # constructor would make of the same values
    built = ms.load_vehicle(preset.path) if preset.kind == "vehicle" else ms.load_damper(preset.path)
    specs = presets.VEHICLE_SPECS if preset.kind == "vehicle" else built.specs
    again = Parameters.from_specs(specs, dict(built.parameters.items()))
    assert list(again.values()) == list(built.parameters.values())


def test_a_preset_is_read_and_built_once(monkeypatch):
    headers, builds = [], []
    real_header, real_model = presets._header, presets._Document.model
    monkeypatch.setattr(presets, "_header", lambda *a: headers.append(a[1]) or real_header(*a))
    monkeypatch.setattr(presets._Document, "model", lambda self: builds.append(self) or real_model(self))
    path = presets.models_dir() / "dampers" / "spencer1997.toml"
    assert presets.read_preset(path).name == "spencer1997"
    assert len(headers) == 1 and len(builds) == 1
    ms.load_damper(path)
    assert len(headers) == 2 and len(builds) == 2
