import math
from pathlib import Path

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.model import presets
from mrsuspension.model.presets import (PresetError, list_presets, load_damper, load_vehicle, models_dir, quarter_car,
                                  read_preset)

THESIS_VEHICLE = {"m_b": 380.0, "m_w": 31.0, "k_b": 29000.0, "k_w": 228000.0, "c_b": 1500.0, "c_w": 110.0}


def test_thesis_vehicle_is_table_3_1():
    car = load_vehicle("thesis")
    assert car.parameters.valuesdict() == THESIS_VEHICLE
    assert car.source


def test_spencer_preset_is_the_notes_si_table():
    d = load_damper("spencer1997")
    p = d.parameters.valuesdict()
    assert d.model == "modified-bouc-wen"
    expected = dict(c0a=2100, c0b=350, c1a=28300, c1b=295, k0=4690, k1=500, x0=0.143, alpha_a=14000,
                    alpha_b=69500, gamma=3.63e6, beta=3.63e6, A=301, n=2, eta=190)
    # f0, the offset a fit frees in place of x0, is not in Spencer's model: the preset writes 0
    assert p == pytest.approx({**expected, "f0": 0.0})
    assert (d.command.kind, d.command.min, d.command.max) == ("voltage", 0.0, 2.25)
    assert d.parameters["c0b"].unit == "N s/(m V)"
    # the z bound of the notes: (A / (beta + gamma))^(1/n), about 6.4 mm
    assert d.z_bound() == pytest.approx(math.sqrt(301 / 7.26e6))
    assert 6.3e-3 < d.z_bound() < 6.5e-3


def _preset_of_each_model() -> dict:
    """A shipped damper preset of every catalogue model, by model."""
    from mrsuspension.dampers import CATALOGUE
    found = {}
    for p in list_presets():
        if p.kind == "damper":
            found.setdefault(p.model, p.path)
    missing = set(CATALOGUE) - set(found)
    assert not missing, f"no shipped preset of {sorted(missing)} to test its loader with"
    return found


def _parameters_of(text: str) -> dict:
    """The [parameters] table of a preset's text, as TOML reads it (inline
    entries or one sub-table each: the loader takes both)."""
    import tomllib
    return tomllib.loads(text)["parameters"]


def _model_parameters():
    from mrsuspension.dampers import damper_class
    return [(model, spec.name, spec.default is not None) for model, path in sorted(_preset_of_each_model().items())
            for spec in damper_class(model).parameter_specs]


@pytest.mark.parametrize("model, name, has_default", _model_parameters())
def test_a_damper_preset_missing_any_parameter_is_refused(tmp_path, model, name, has_default):
    """Every catalogue model, every parameter, with a library default (fc_b
    of a Bingham damper, which loaded as 0) or without."""
    import tomllib

    import tomli_w
    doc = tomllib.loads(_preset_of_each_model()[model].read_text())
    del doc["parameters"][name]
    f = tmp_path / "incomplete.toml"
    f.write_text(tomli_w.dumps(doc))
    with pytest.raises(PresetError) as info:
        load_damper(f)
    message = str(info.value)
    assert str(f) in message and f"missing parameter {name!r} (" in message, message
    with pytest.raises(PresetError, match=f"missing parameter {name!r} "):
        read_preset(f)


def test_every_shipped_damper_preset_gives_every_parameter():
    from mrsuspension.dampers import damper_class
    for p in list_presets():
        if p.kind == "damper":
            given = set(_parameters_of(p.path.read_text()))
            assert given == {s.name for s in damper_class(p.model).parameter_specs}, p.path


def test_passive_preset_equals_c_b():
    assert load_damper("passive").parameters["c"].value == THESIS_VEHICLE["c_b"]


def test_every_shipped_preset_loads_and_has_a_source():
    presets = list_presets()
    names = {p.name for p in presets}
    assert {"thesis", "spencer1997", "thesis-bingham", "passive"} <= names
    for p in presets:
        assert p.source.strip(), p.path


def test_models_dir_has_the_files():
    assert (models_dir() / "vehicles" / "thesis.toml").is_file()


def _write(tmp_path, text, name="x.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


VEH = """kind = "vehicle"
model = "quarter-car"
source = "test"
[parameters]
m_b = 380.0
m_w = 31.0
k_b = 29000.0
k_w = 228000.0
c_b = 1500.0
c_w = 110.0
"""


def test_vehicle_from_path(tmp_path):
    car = load_vehicle(_write(tmp_path, VEH))
    assert car.m_b == 380.0


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("m_b = 380.0", "m_b = -380.0"), "parameters.m_b = -380 kg is not physical"),
    (lambda s: s.replace("c_w = 110.0\n", ""), "missing parameter 'c_w'"),
    (lambda s: s + "k_x = 1.0\n", "unknown parameter 'k_x'"),
    (lambda s: s.replace("k_b = 29000.0", 'k_b = "stiff"'), "parameters.k_b must be a finite number"),
    (lambda s: s.replace("k_b = 29000.0", 'k_b = { value = 290.0, unit = "N/cm" }'),
     "parameters.k_b: unit must be 'N/m' (SI)"),
    (lambda s: s.replace('source = "test"\n', ""), "missing key 'source'"),
    (lambda s: "colour = 1\n" + s, "unknown key(s) colour"),
    (lambda s: s.replace('kind = "vehicle"', 'kind = "damper"'), "kind is 'damper', expected 'vehicle'"),
    (lambda s: s.replace("[parameters]", "[parameters"), "not valid TOML"),
])
def test_vehicle_loader_rejects(tmp_path, edit, message):
    f = _write(tmp_path, edit(VEH))
    with pytest.raises(PresetError) as err:
        load_vehicle(f)
    assert message in str(err.value)
    assert str(f) in str(err.value)


def test_damper_loader_rejects(tmp_path):
    base = Path(models_dir() / "dampers" / "spencer1997.toml").read_text()
    f = _write(tmp_path, base.replace("k0 = { value = 4690.0", "k0 = { value = -4690.0"), "neg.toml")
    with pytest.raises(PresetError, match=r"neg.toml: parameters.k0 = -4690 N/m is not physical"):
        load_damper(f)
    f = _write(tmp_path, base.replace('model = "modified-bouc-wen"', 'model = "magic"'), "model.toml")
    with pytest.raises(PresetError, match="unknown damper model 'magic'"):
        load_damper(f)
    f = _write(tmp_path, base.replace('kind = "voltage"', 'kind = "watts"'), "cmd.toml")
    with pytest.raises(PresetError, match="command kind must be 'voltage', 'current', 'force' or 'none'"):
        load_damper(f)
    # a current-driven copy must state its units against amperes
    f = _write(tmp_path, base.replace('kind = "voltage"', 'kind = "current"'), "amps.toml")
    with pytest.raises(PresetError, match=r"parameters.c0b: unit must be 'N s/\(m A\)'"):
        load_damper(f)
    amps = base.replace('kind = "voltage"', 'kind = "current"').replace("(m V)", "(m A)")
    d = load_damper(_write(tmp_path, amps, "amps2.toml"))
    assert d.command.unit == "A" and d.parameters["alpha_b"].unit == "N/(m A)"


def test_unknown_preset_name_lists_shipped_ones():
    with pytest.raises(PresetError, match="no damper preset named 'nope'.*spencer1997"):
        load_damper("nope")
    with pytest.raises(PresetError, match="does not exist"):
        load_vehicle("missing/file.toml")


def test_quarter_car_factory():
    assert ms.quarter_car().parameters.valuesdict() == THESIS_VEHICLE
    car = ms.quarter_car(m_b=300.0, m_w=40.0, k_b=2e4, k_w=2e5, c_b=1e3, c_w=0.0)
    assert car.m_w == 40.0
    with pytest.raises(ms.ParameterError, match="m_w"):
        ms.quarter_car(m_b=300.0, m_w=0.0, k_b=2e4, k_w=2e5, c_b=1e3, c_w=0.0)


def test_smoothing_override_wins_over_the_file(tmp_path):
    base = Path(models_dir() / "dampers" / "spencer1997.toml").read_text()
    f = _write(tmp_path, "smoothing = 0.002\n" + base, "smooth.toml")
    assert load_damper(f).smoothing == 0.002
    assert load_damper(f, smoothing=1e-5).smoothing == 1e-5
    assert load_damper("spencer1997").smoothing == 1e-3


# --- every way a file can be wrong: PresetError naming the file (and the key) --------

SPENCER = (Path(__file__).parent.parent / "models" / "dampers" / "spencer1997.toml").read_text()
M_B = "m_b = 380.0"


def _rejects(path, *fragments, load=load_vehicle):
    """The loader and read_preset both raise a PresetError holding the path and each fragment."""
    for fn in (load, read_preset):
        with pytest.raises(PresetError) as err:
            fn(path)
        message = str(err.value)
        assert str(path) in message, message
        for fragment in fragments:
            assert fragment in message, message


def test_binary_file_is_named(tmp_path):
    f = tmp_path / "bin.toml"
    f.write_bytes(b'kind = "vehicle"\n\xff\xfe\x00\x81')
    _rejects(f, "not UTF-8 text (byte 0xff at offset 17)")


def test_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + VEH.encode())
    assert load_vehicle(f).m_b == 380.0


def test_text_that_is_not_toml_is_named(tmp_path):
    _rejects(_write(tmp_path, "this is not a preset\n"), "not valid TOML")


@pytest.mark.parametrize("key", ["value", "min", "max"])
def test_400_digit_integer_is_a_message_not_an_overflow(tmp_path, key):
    big = "9" * 400
    entry = {"value": f"{{ value = {big} }}", "min": f"{{ value = 380.0, min = {big} }}",
             "max": f"{{ value = 380.0, max = {big} }}"}[key]
    f = _write(tmp_path, VEH.replace(M_B, f"m_b = {entry}"))
    _rejects(f, f"parameters.m_b.{key} must be a finite number, got an integer of 400 digits")


def test_400_digit_plain_value(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = -" + "1" * 400))
    _rejects(f, "parameters.m_b must be a finite number, got an integer of 400 digits")


def test_integer_past_pythons_digit_limit(tmp_path):
    _rejects(_write(tmp_path, VEH.replace(M_B, "m_b = " + "7" * 5000)), "an integer has over 4300 digits")


def test_arrays_nested_too_deeply(tmp_path):
    _rejects(_write(tmp_path, VEH + "a = " + "[" * 5000 + "]" * 5000 + "\n"), "nested too deeply")


def test_fixed_must_be_a_boolean(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, fixed = 1 }"))
    _rejects(f, "parameters.m_b.fixed must be true or false, got 1")


@pytest.mark.parametrize("bound", ["min", "max"])
def test_bound_must_be_a_finite_number(tmp_path, bound):
    for bad, shown in (('"low"', "'low'"), ("nan", "nan"), ("-inf", "-inf"), ("true", "True")):
        f = _write(tmp_path, VEH.replace(M_B, f"m_b = {{ value = 380.0, {bound} = {bad} }}"))
        _rejects(f, f"parameters.m_b.{bound} must be a finite number, got {shown}")


def test_min_greater_than_max(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, min = 400.0, max = 300.0 }"))
    _rejects(f, "parameters.m_b: min (400) is greater than max (300)")


def test_value_outside_the_files_bounds(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, min = 400.0, max = 500.0 }"))
    _rejects(f, "parameters.m_b: value 380 lies outside its bounds [400, 500]")


def test_min_below_the_physical_interval_is_refused_not_clipped(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, min = -1.0 }"))
    _rejects(f, "parameters.m_b.min = -1 kg is not physical: it must lie in [1e-09, inf] (sprung (body) mass)")


def test_max_below_the_physical_interval_is_refused(tmp_path):
    f = _write(tmp_path, VEH.replace("k_b = 29000.0", "k_b = { value = 0.0, max = -5.0 }"))
    _rejects(f, "parameters.k_b.max = -5 N/m is not physical: it must lie in [0, inf]")


def test_bounds_inside_the_physical_interval_are_kept(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, min = 300, max = 400, fixed = true }"))
    p = load_vehicle(f).parameters["m_b"]
    assert (p.value, p.min, p.max, p.fixed) == (380.0, 300.0, 400.0, True)
    assert type(p.min) is float


def test_parameter_table_needs_a_value(tmp_path):
    _rejects(_write(tmp_path, VEH.replace(M_B, "m_b = { min = 1.0 }")), "parameters.m_b: missing key 'value'")


def test_parameter_table_unknown_key(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, units = 'kg' }"))
    _rejects(f, "parameters.m_b: unknown key(s) units; allowed:")


def test_parameter_description_must_be_a_string(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, description = 3 }"))
    _rejects(f, "parameters.m_b: key 'description' must be a string, got int")


def test_parameter_unit_must_be_a_string(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = 380.0, unit = 1 }"))
    _rejects(f, "parameters.m_b: unit must be 'kg' (SI), got 1")


@pytest.mark.parametrize("written, shown", [
    ('"380"', "'380'"),
    ("true", "True"),
    ("[380.0]", "[380.0]"),
    ("1979-05-27", "datetime.date(1979, 5, 27)"),
    ("1979-05-27T07:32:00Z", "datetime.datetime(1979, 5, 2"),
    ("07:32:00", "datetime.time(7, 32)"),
    ("nan", "nan"),
    ("inf", "inf"),
])
def test_a_value_that_is_not_a_finite_number(tmp_path, written, shown):
    _rejects(_write(tmp_path, VEH.replace(M_B, f"m_b = {written}")),
             f"parameters.m_b must be a finite number, got {shown}")
    _rejects(_write(tmp_path, VEH.replace(M_B, f"m_b = {{ value = {written} }}")),
             f"parameters.m_b.value must be a finite number, got {shown}")


def test_a_nested_table_as_value(tmp_path):
    f = _write(tmp_path, VEH.replace(M_B, "m_b = { value = { kg = 380.0 } }"))
    _rejects(f, "parameters.m_b.value must be a finite number, got {'kg': 380.0}")
    f = _write(tmp_path, VEH.replace(M_B, "") + "[parameters.m_b]\nvalue = 380.0\n[parameters.m_b.inner]\nx = 1\n")
    _rejects(f, "parameters.m_b: unknown key(s) inner")


def test_parameters_must_be_a_table(tmp_path):
    f = _write(tmp_path, VEH.split("[parameters]")[0] + "parameters = [1, 2]\n")
    _rejects(f, "parameters must be a table [parameters], got list")
    _rejects(_write(tmp_path, VEH.split("[parameters]")[0]), "missing table [parameters]")


@pytest.mark.parametrize("key", ["kind", "model", "source", "description", "name", "notes"])
def test_top_level_strings(tmp_path, key):
    text = "\n".join(line for line in VEH.splitlines() if not line.startswith(f"{key} ="))
    f = _write(tmp_path, f"{key} = 3\n" + text)
    with pytest.raises(PresetError) as err:
        load_vehicle(f)
    assert f"{f}: key {key!r} must be a string, got int" in str(err.value)


def test_damper_keys_are_unknown_to_a_vehicle(tmp_path):
    _rejects(_write(tmp_path, "smoothing = 0.001\n" + VEH), "unknown key(s) smoothing")


def test_read_preset_names_an_unknown_kind(tmp_path):
    f = _write(tmp_path, VEH.replace('kind = "vehicle"', 'kind = "boat"'))
    with pytest.raises(PresetError, match="kind must be 'vehicle' or 'damper', got 'boat'") as err:
        read_preset(f)
    assert str(f) in str(err.value)


def test_command_kind(tmp_path):
    for kind in ('"watts"', "3", "[1]"):
        f = _write(tmp_path, SPENCER.replace('kind = "voltage"', f"kind = {kind}"))
        _rejects(f, "command: command kind must be 'voltage', 'current', 'force' or 'none'", load=load_damper)


def test_command_min_greater_than_max(tmp_path):
    f = _write(tmp_path, SPENCER.replace("min = 0.0\nmax = 2.25", "min = 3.0\nmax = 2.25"))
    _rejects(f, "command: command range must be finite with min <= max, got [3.0, 2.25]", load=load_damper)


@pytest.mark.parametrize("key", ["min", "max"])
def test_command_bound_must_be_a_finite_number(tmp_path, key):
    old = {"min": "min = 0.0", "max": "max = 2.25"}[key]
    for bad, shown in (('"x"', "'x'"), ("inf", "inf"), ("false", "False"), ("9" * 400, "an integer of 400 digits")):
        f = _write(tmp_path, SPENCER.replace(old, f"{key} = {bad}"))
        _rejects(f, f"command.{key} must be a finite number, got {shown}", load=load_damper)


def test_command_must_be_a_table_of_known_keys(tmp_path):
    no_table = SPENCER.replace('[command]\nkind = "voltage"\nmin = 0.0\nmax = 2.25\n', "")
    f = _write(tmp_path, 'command = "voltage"\n' + no_table)
    _rejects(f, "command must be a table with kind, min, max, got str", load=load_damper)
    f = _write(tmp_path, SPENCER.replace("max = 2.25", "max = 2.25\nunit = 'V'"))
    _rejects(f, "command: unknown key(s) unit; allowed: kind, max, min", load=load_damper)


def test_command_range_needs_both_bounds_when_the_model_has_none(tmp_path):
    # the modified Dahl model ships no identified range: half a range cannot be completed
    f = _write(tmp_path, 'kind = "damper"\nmodel = "modified-dahl"\nsource = "test"\n'
                         '[command]\nmax = 5.0\n[parameters]\nc0a = 1.0\n')
    _rejects(f, "command: command range: give both min and max", load=load_damper)


@pytest.mark.parametrize("written, fragment", [
    ("-0.001", "smoothing must be a positive velocity scale in m/s, got -0.001"),
    ("0", "smoothing must be a positive velocity scale in m/s, got 0.0"),
    ('"small"', "smoothing must be a finite number in m/s, got 'small'"),
    ("inf", "smoothing must be a finite number in m/s, got inf"),
    ("true", "smoothing must be a finite number in m/s, got True"),
    ("[0.001]", "smoothing must be a finite number in m/s, got [0.001]"),
])
def test_smoothing_must_be_a_positive_finite_speed(tmp_path, written, fragment):
    _rejects(_write(tmp_path, f"smoothing = {written}\n" + SPENCER), fragment, load=load_damper)


def test_smoothing_override_is_checked(tmp_path):
    f = _write(tmp_path, SPENCER)
    with pytest.raises(PresetError, match="smoothing must be a finite number in m/s, got True") as err:
        load_damper(f, smoothing=True)
    assert str(f) in str(err.value)
    assert load_damper(f, smoothing=np.float32(0.5)).smoothing == 0.5


def test_unexpected_override_fails_before_any_file_is_read():
    with pytest.raises(TypeError, match="unexpected keyword.s.: colour"):
        load_damper("no/such/file.toml", colour="red")


def test_command_override_must_be_a_command_spec():
    with pytest.raises(TypeError, match="command must be a CommandSpec, got str"):
        load_damper("spencer1997", command="current")
    wider = ms.dampers.CommandSpec("voltage", 0.0, 5.0)
    assert load_damper("spencer1997", command=wider).command.max == 5.0


def test_directory_is_named(tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    _rejects(d, "is a directory, not a preset file")


def test_unreadable_file_is_named(tmp_path, monkeypatch):
    # chmod does not stop root (CI runs as root): make the read itself fail
    f = _write(tmp_path, VEH)

    def refuse(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    _rejects(f, "cannot read: Permission denied")


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_file_is_named(tmp_path, text):
    _rejects(_write(tmp_path, text), "the file is empty")


def test_missing_file_is_named(tmp_path):
    _rejects(tmp_path / "gone.toml", "preset file does not exist")


def test_presets_quarter_car():
    assert quarter_car().parameters.valuesdict() == THESIS_VEHICLE
    assert quarter_car("thesis").name == "thesis"
    assert quarter_car(models_dir() / "vehicles" / "thesis.toml").m_b == 380.0
    car = quarter_car(m_b=np.float32(300.0), m_w=np.int64(40), k_b=2e4, k_w=2e5, c_b=1e3, c_w=0, name="mine")
    assert (car.m_w, car.name) == (40.0, "mine") and type(car.m_b) is float
    with pytest.raises(ms.ParameterError, match="parameter 'm_w' = 0 kg is not physical"):
        quarter_car(m_b=300.0, m_w=0.0, k_b=2e4, k_w=2e5, c_b=1e3, c_w=0.0)
    with pytest.raises(TypeError, match="give a preset .'thesis'. or SI values, not both"):
        quarter_car("thesis", m_b=300.0)
    with pytest.raises(PresetError, match="no vehicle preset named 'nope'"):
        quarter_car("nope")
    assert "quarter_car" in presets.__all__


def test_write_preset_writes_what_loads_and_refuses_what_would_not(tmp_path):
    """A preset document is checked as the loader reads it before any file
    is written; the file it writes loads back to the same damper."""
    import tomllib

    from mrsuspension.model.presets import PresetError, write_preset
    src = ms.model.presets.models_dir() / "dampers" / "spencer1997.toml"
    doc = tomllib.loads(src.read_text())
    path = write_preset(tmp_path / "copy.toml", doc, header="a copy\nof spencer1997")
    assert path.read_text().startswith("# a copy\n# of spencer1997\n")
    a, b = ms.load_damper(src), ms.load_damper(path)
    assert {k: q.value for k, q in a.parameters.items()} == {k: q.value for k, q in b.parameters.items()}
    with pytest.raises(FileExistsError):
        write_preset(path, doc)
    broken = {**doc, "parameters": {k: v for k, v in doc["parameters"].items() if k != "c0a"}}
    with pytest.raises(PresetError, match="c0a"):
        write_preset(tmp_path / "broken.toml", broken)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.toml"]


@pytest.mark.parametrize("given", ["spencer1997", "PATH"])
def test_every_call_that_takes_a_damper_takes_its_preset_name_or_path(given, tmp_path):
    """as_damper is how simulate, loops, predict and the synthetic data read
    a damper: a name or a path gives the preset's damper, anything else is
    refused naming the argument."""
    from mrsuspension.model.presets import as_damper, as_vehicle
    path = ms.model.presets.models_dir() / "dampers" / "spencer1997.toml"
    d = as_damper(path if given == "PATH" else given)
    assert d.name == "spencer1997" and as_damper(d) is d
    assert ms.loop(given if given != "PATH" else path, amplitude=0.01, frequency=1.0, cycles=2).force.size
    car = as_vehicle("passenger-car")
    assert as_vehicle(car) is car
    with pytest.raises(ms.BadInput, match="damper must be a Damper or a damper preset name"):
        as_damper(3.0)
    with pytest.raises(TypeError, match="car must be a QuarterCar or a vehicle preset name"):
        as_vehicle(None)


def test_the_control_calls_take_preset_names_as_the_simulation_does():
    """closed_loop, compare, lqr, mpc, nmpc and tune take a vehicle's and a
    damper's preset names where they take the car and the damper (they
    refused them): the same run as with the loaded presets."""
    car, mr = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    c = ms.controller("skyhook+sfm")
    by_name = ms.closed_loop("passenger-car", "spencer1997-passenger-car", c, ms.bump(), duration=0.05)
    loaded = ms.closed_loop(car, mr, c, ms.bump(), duration=0.05)
    assert by_name.metrics == loaded.metrics
    assert (ms.lqr("passenger-car").K == ms.lqr(car).K).all()
    table = ms.compare("passenger-car", "spencer1997-passenger-car", "bump", controllers=["passive"], duration=0.05)
    assert table.runs[0].metrics == ms.compare(car, mr, "bump", controllers=["passive"], duration=0.05).runs[0].metrics
    assert ms.nmpc("passenger-car", "spencer1997-passenger-car", horizon=2).horizon == 2
    q = [0.01, 0.2, 0.001, -0.3]
    assert ms.mpc("passenger-car", horizon=4).step(q, 0.1)[0] == ms.mpc(car, horizon=4).step(q, 0.1)[0]  # the force [N]
    with pytest.raises(TypeError, match="damper must be a Damper or a damper preset name"):
        ms.closed_loop(car, 3.0, c, ms.bump(), duration=0.05)
