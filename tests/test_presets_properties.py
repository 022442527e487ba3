"""Property tests: whatever a preset file or a parameter value holds, the
library either builds a physical model or says, in a ParameterError, what
is wrong and where; it never lets another exception through.

Documents are generated as Python values of every TOML type (strings,
integers of any size, floats with nan and inf, booleans, the four kinds of
date and time, arrays, tables), written to a file with the small
serializer below, and mostly derived from the shipped presets so that the
deep checks (bounds, units, the command, smoothing) are reached, not only
the first missing key. Raw and corrupted bytes cover everything a
serializer cannot write.
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import numbers as abc_numbers
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mrsuspension.dampers import CATALOGUE
from mrsuspension.dampers.base import Damper
from mrsuspension.model.parameters import Parameter, ParameterError, Parameters, ParameterSpec
from mrsuspension.model.presets import PresetError, load_damper, load_vehicle, models_dir, read_preset
from mrsuspension.model.vehicle import VEHICLE_SPECS, QuarterCar

# Generous per example (the first one imports a damper module), small in count: the
# file runs in a few seconds; no example database, so nothing is written to the clone.
FAST = settings(max_examples=300, deadline=2000, database=None,
                suppress_health_check=[HealthCheck.too_slow])


# --- writing TOML ---------------------------------------------------------------

class Raw(str):
    """Text written into the document as it is (for what Python cannot hold or print)."""


def _toml_string(s: str) -> str:
    # TOML basic strings forbid raw control characters and DEL; \\uXXXX says them
    body = "".join("\\" + c if c in '"\\' else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c
                   for c in s)
    return f'"{body}"'


def to_toml(x) -> str:
    """One TOML value, inline."""
    if isinstance(x, Raw):
        return str(x)
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return repr(x)  # 'inf', '-inf', 'nan', '1e+300' are all TOML
    if isinstance(x, str):
        return _toml_string(x)
    if isinstance(x, (dt.datetime, dt.date, dt.time)):
        return x.isoformat()
    if isinstance(x, list):
        return "[" + ", ".join(to_toml(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{_toml_string(k)} = {to_toml(v)}" for k, v in x.items()) + "}"
    raise TypeError(f"no TOML for {type(x).__name__}")


def to_document(doc: dict) -> str:
    return "".join(f"{_toml_string(k)} = {to_toml(v)}\n" for k, v in doc.items())


# --- generating values and documents -------------------------------------------------

numbers = st.one_of(
    st.integers(-10, 10), st.integers(), st.integers(-10**450, 10**450),
    st.floats(), st.floats(-1e6, 1e6),
    st.sampled_from([0, -1, 1e-12, -0.0, 1e308, 10**400, -10**400, math.inf, -math.inf, math.nan]))
datetimes = st.one_of(st.dates(), st.times(),
                      st.datetimes(timezones=st.one_of(st.none(), st.just(dt.timezone.utc))))
known_strings = st.sampled_from(
    ["vehicle", "damper", "quarter-car", *CATALOGUE, "voltage", "current", "none", "watts",
     "kg", "N/m", "N s/m", "N s/(m V)", "N s/(m A)", "N/1", "", "N/cm"])
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=12), known_strings, datetimes,
                    st.sampled_from([Raw("9" * 5000), Raw("[" * 2000 + "]" * 2000)]))
toml_values = st.recursive(
    scalars, lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=6), kids, max_size=3),
    max_leaves=6)
# values a preset may well hold, so that some mutated documents still load
plausible = st.one_of(st.floats(0, 1e5), st.integers(0, 10**5))
# a parameter written as a table, with every key that may appear
parameter_tables = st.fixed_dictionaries(
    {"value": plausible | numbers},
    optional={"min": plausible | numbers, "max": plausible | numbers,
              "fixed": st.one_of(st.booleans(), numbers), "unit": known_strings,
              "description": st.one_of(st.text(max_size=8), numbers)})

SHIPPED = [tomllib.loads(f.read_text()) for f in sorted(models_dir().glob("*/*.toml"))]
SPEC_NAMES = sorted({s.name for s in VEHICLE_SPECS}
                    | {n for d in SHIPPED for n in d["parameters"]})
KEY_NAMES = ["kind", "model", "name", "description", "source", "parameters", "command", "smoothing",
             "notes", "value", "unit", "min", "max", "fixed", "extra", *SPEC_NAMES]


TOP_KEYS = ["kind", "model", "name", "description", "source", "parameters", "command", "smoothing", "notes"]
ENTRY_KEYS = ["value", "unit", "min", "max", "fixed", "description"]


def _tables(doc: dict):
    """Every table of the document with the keys it would take."""
    yield doc, TOP_KEYS
    for key, v in doc.items():
        if isinstance(v, dict):
            inner = {"parameters": SPEC_NAMES, "command": ["kind", "min", "max"]}.get(key, ENTRY_KEYS)
            yield v, inner
            for entry in v.values():
                if isinstance(entry, dict):
                    yield entry, ENTRY_KEYS


@st.composite
def mutated_presets(draw):
    """A shipped preset with a few keys dropped, added or given another value."""
    doc = copy.deepcopy(draw(st.sampled_from(SHIPPED)))
    for _ in range(draw(st.integers(0, 3))):
        table, keys = draw(st.sampled_from(list(_tables(doc))))
        # mostly keys the table takes, so that the checks past the key check are reached
        fitting = st.sampled_from(sorted(set(table) | set(keys)))
        key = draw(st.one_of(fitting, fitting, fitting, st.sampled_from(KEY_NAMES), st.text(max_size=6)))
        if key in table and draw(st.booleans()):
            del table[key]
        else:
            table[key] = draw(st.one_of(plausible, parameter_tables, toml_values, known_strings))
    return doc


@st.composite
def renumbered_presets(draw):
    """A shipped preset with other numbers: the documents that load, or fail on values alone."""
    doc = copy.deepcopy(draw(st.sampled_from(SHIPPED)))
    for name in doc["parameters"]:
        if draw(st.booleans()):
            doc["parameters"][name] = draw(st.one_of(plausible, numbers, parameter_tables))
    if doc["kind"] == "damper" and draw(st.booleans()):
        doc["smoothing"] = draw(st.one_of(st.floats(1e-6, 1.0), numbers))
    return doc


random_documents = st.dictionaries(st.sampled_from(KEY_NAMES) | st.text(max_size=6), toml_values, max_size=8)


@st.composite
def corrupted_bytes(draw):
    """A preset's bytes with some bytes replaced, inserted or cut off."""
    data = bytearray(to_document(draw(st.sampled_from(SHIPPED))).encode())
    for _ in range(draw(st.integers(1, 5))):
        at = draw(st.integers(0, len(data)))
        data[at:at + draw(st.integers(0, 3))] = draw(st.binary(max_size=3))
    return bytes(data)


# --- the property ----------------------------------------------------------------------

def _assert_physical(params: Parameters, specs) -> None:
    assert list(params) == [s.name for s in specs]
    for spec in specs:
        p = params[spec.name]
        assert all(type(x) is float for x in (p.value, p.min, p.max))
        assert math.isfinite(p.value)
        assert spec.min <= p.min <= p.value <= p.max <= spec.max, (spec, p)
        assert p.unit == spec.unit and type(p.fixed) is bool


def _loads_or_names_the_file(path, note=event) -> None:
    """Each loader builds a physical model from ``path`` or raises a PresetError naming it."""
    for load in (read_preset, load_vehicle, load_damper):
        try:
            model = load(path)
        except PresetError as exc:
            assert str(path) in str(exc), str(exc)
            note(f"{load.__name__}: refused")
            continue
        note(f"{load.__name__}: loaded")
        if isinstance(model, QuarterCar):
            _assert_physical(model.parameters, VEHICLE_SPECS)
        elif isinstance(model, Damper):
            _assert_physical(model.parameters, model.specs)
            assert math.isfinite(model.smoothing) and model.smoothing > 0
        else:
            assert model.kind in ("vehicle", "damper") and model.path == path


@pytest.fixture(scope="module")
def preset_file(tmp_path_factory):
    return tmp_path_factory.mktemp("properties") / "preset.toml"


@settings(FAST, max_examples=600)
@given(doc=st.one_of(renumbered_presets(), mutated_presets(), random_documents))
def test_any_document_loads_or_names_the_file(preset_file, doc):
    preset_file.write_text(to_document(doc), encoding="utf-8")
    _loads_or_names_the_file(preset_file)


@FAST
@given(data=st.one_of(st.binary(max_size=200), corrupted_bytes()))
def test_any_bytes_load_or_name_the_file(preset_file, data):
    preset_file.write_bytes(data)
    _loads_or_names_the_file(preset_file)


@settings(max_examples=100, deadline=None, database=None)
@given(doc=st.one_of(mutated_presets(), random_documents))
def test_the_serializer_writes_toml(doc):
    # else the properties above would only test the TOML parser's errors
    text = to_document(doc)
    if "9" * 5000 in text or "[" * 2000 in text:
        return
    back = tomllib.loads(text)
    assert to_document(back) == text


def test_shipped_presets_satisfy_the_property():
    for f in sorted(models_dir().glob("*/*.toml")):
        _loads_or_names_the_file(f, note=lambda _: None)
        read_preset(f)  # and load


# --- parameters from any value -------------------------------------------------------------

def _is_number(x) -> bool:
    """What the library takes as a number: Python or numpy, never a boolean."""
    return isinstance(x, abc_numbers.Real) and not isinstance(x, (bool, np.bool_))


SPECS = (ParameterSpec("m", "kg", "mass", min=1e-9), ParameterSpec("c", "N s/m", "damping"),
         ParameterSpec("x0", "m", "offset", min=-math.inf, default=0.0),
         ParameterSpec("r", "", "ratio", min=-1.0, max=1.0))
numpy_scalars = st.one_of(*(hnp.from_dtype(np.dtype(t)) for t in
                            ("bool", "int8", "int64", "uint64", "float16", "float32", "float64", "longdouble")))
any_values = st.one_of(st.none(), st.booleans(), numbers, numpy_scalars, st.text(max_size=5),
                       st.lists(numbers, max_size=2), st.just(10**4000))


@FAST
@given(values=st.dictionaries(st.sampled_from(["m", "c", "x0", "r", "k"]), any_values))
def test_from_specs_builds_physical_parameters_or_says_why_not(values):
    try:
        params = Parameters.from_specs(SPECS, values, where="here")
    except ParameterError as exc:
        assert str(exc).startswith("here: ")
        return
    _assert_physical(params, SPECS)
    assert all(_is_number(v) for v in values.values())
    assert params.valuesdict() == {s.name: float(values.get(s.name, s.default)) for s in SPECS}


@FAST
@given(value=any_values, lo=any_values, hi=any_values)
def test_parameter_is_valid_or_a_parameter_error(value, lo, hi):
    try:
        p = Parameter("a", value, "m", min=lo, max=hi)
    except ParameterError as exc:
        assert str(exc).startswith("parameter 'a': ")
        return
    assert all(type(x) is float for x in (p.value, p.min, p.max))
    assert all(_is_number(x) for x in (value, lo, hi))
    assert math.isfinite(p.value) and p.min <= p.value <= p.max


@FAST
@given(c=any_values)
def test_with_values_is_physical_or_a_parameter_error(c):
    base = Parameters.from_specs(SPECS, {"m": 1.0, "c": 2.0, "r": 0.5})
    try:
        params = base.with_values(c=c)
    except ParameterError:
        return
    _assert_physical(params, SPECS)
    assert _is_number(c) and params["c"].value == float(c)
