import math

import numpy as np
import pytest

from mrsuspension.model.parameters import (Parameter, ParameterError, Parameters, ParameterSpec, as_number,
                                     check_value)

SPECS = (ParameterSpec("m", "kg", "mass", min=1e-9), ParameterSpec("c", "N s/m", "damping"),
         ParameterSpec("x0", "m", "offset", min=-math.inf, default=0.0))


def test_from_specs_orders_and_defaults():
    p = Parameters.from_specs(SPECS, {"c": 10.0, "m": 2.0})
    assert list(p) == ["m", "c", "x0"]
    assert p.valuesdict() == {"m": 2.0, "c": 10.0, "x0": 0.0}
    assert p["c"].unit == "N s/m" and p["c"].min == 0.0


@pytest.mark.parametrize("values, message", [
    ({"m": 1.0}, "missing parameter 'c'"),
    ({"m": 1.0, "c": 1.0, "k": 3.0}, "unknown parameter(s) k"),
    ({"m": -1.0, "c": 1.0}, "parameter 'm' = -1 kg is not physical"),
    ({"m": 1.0, "c": -5.0}, "parameter 'c' = -5 N s/m is not physical"),
    ({"m": 1.0, "c": "a lot"}, "parameter 'c' must be a number in N s/m"),
    ({"m": 1.0, "c": True}, "parameter 'c' must be a number"),
    ({"m": math.nan, "c": 1.0}, "parameter 'm' = nan kg is not physical"),
])
def test_bad_values_name_the_parameter(values, message):
    with pytest.raises(ParameterError) as err:
        Parameters.from_specs(SPECS, values, where="test.toml")
    assert message in str(err.value)
    assert str(err.value).startswith("test.toml: ")


def test_wrong_unit_rejected():
    with pytest.raises(ParameterError, match="must be in 'N s/m'"):
        Parameters.from_specs(SPECS, {"m": 1.0, "c": Parameter("c", 1.0, "N s/cm")})


def test_with_values_copies_and_checks_bounds():
    p = Parameters.from_specs(SPECS, {"m": 1.0, "c": 2.0})
    q = p.with_values(c=3.0)
    assert p["c"].value == 2.0 and q["c"].value == 3.0
    with pytest.raises(ParameterError, match="outside its bounds"):
        p.with_values(c=-1.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        p.with_values(k=1.0)
    assert p.with_fixed(c=True)["c"].fixed


def test_parameter_rejects_inverted_bounds_and_duplicates():
    with pytest.raises(ParameterError, match="min .* greater than max"):
        Parameter("a", 1.0, min=2.0, max=1.0)
    with pytest.raises(ParameterError, match="given twice"):
        Parameters([Parameter("a", 1.0), Parameter("a", 2.0)])


NUMPY_NUMBERS = [np.int8(2), np.int64(2), np.uint16(2), np.float16(2.0), np.float32(2.0), np.float64(2.0),
                 np.longdouble(2.0)]
BOOLEANS = [True, False, np.bool_(True), np.bool_(False)]


@pytest.mark.parametrize("x", NUMPY_NUMBERS + [2, 2.0], ids=lambda x: type(x).__name__)
def test_numpy_scalars_are_numbers_stored_as_float(x):
    p = Parameters.from_specs(SPECS, {"m": x, "c": x})
    assert p.valuesdict() == {"m": 2.0, "c": 2.0, "x0": 0.0}
    assert all(type(v) is float for v in p.valuesdict().values())
    q = p.with_values(c=x * 2)
    assert q["c"].value == 4.0 and type(q["c"].value) is float
    a = Parameter("a", x, min=x - 1, max=x + 1)
    assert (a.value, a.min, a.max) == (2.0, 1.0, 3.0)
    assert all(type(v) is float for v in (a.value, a.min, a.max))


@pytest.mark.parametrize("flag", BOOLEANS, ids=repr)
def test_booleans_are_not_numbers(flag):
    with pytest.raises(ParameterError, match="parameter 'c' must be a number in N s/m, got"):
        Parameters.from_specs(SPECS, {"m": 1.0, "c": flag})
    with pytest.raises(ParameterError, match="parameter 'a': value must be a finite number, got"):
        Parameter("a", flag)
    with pytest.raises(ParameterError, match="parameter 'a': max must be a number, got"):
        Parameter("a", 0.0, max=flag)
    p = Parameters.from_specs(SPECS, {"m": 1.0, "c": 2.0})
    with pytest.raises(ParameterError, match="parameter 'c': value must be a finite number"):
        p.with_values(c=flag)


def test_with_values_takes_no_strings():
    # float("3") would have taken it
    p = Parameters.from_specs(SPECS, {"m": 1.0, "c": 2.0})
    with pytest.raises(ParameterError, match="parameter 'c': value must be a finite number, got '3'"):
        p.with_values(c="3")


def test_huge_integer_is_refused_not_overflowed():
    with pytest.raises(ParameterError, match="parameter 'c' must be a number in N s/m, got an integer of 400 digits"):
        Parameters.from_specs(SPECS, {"m": 1.0, "c": 10**399})
    with pytest.raises(ParameterError, match="parameter 'a': value must be a finite number, got an integer"):
        Parameter("a", -10**5000)  # past Python's 4300-digit limit of repr: the message does not print it
    assert Parameter("a", 10**300).value == 1e300


def test_infinite_value_of_an_unbounded_spec_is_not_physical():
    with pytest.raises(ParameterError, match=r"parameter 'm' = inf kg is not physical: it must lie in \[1e-09, inf\]"):
        Parameters.from_specs(SPECS, {"m": math.inf, "c": 1.0})


def test_nan_bounds_are_refused():
    with pytest.raises(ParameterError, match="parameter 'a': bounds must be numbers"):
        Parameter("a", 1.0, min=math.nan)


def test_values_must_be_a_mapping():
    with pytest.raises(ParameterError, match="test: parameter values must be a mapping of name to number, got list"):
        Parameters.from_specs(SPECS, [("m", 1.0)], where="test")


def test_unknown_names_need_not_be_strings():
    with pytest.raises(ParameterError, match="unknown parameter.s. 3"):
        Parameters.from_specs(SPECS, {"m": 1.0, "c": 1.0, 3: 1.0})


def test_given_parameter_keeps_its_bounds_inside_the_physical_interval():
    p = Parameters.from_specs(SPECS, {"m": Parameter("m", 2.0, "kg", min=-5.0, max=10.0), "c": 1.0})
    assert (p["m"].min, p["m"].max) == (1e-9, 10.0)
    with pytest.raises(ParameterError, match="outside its bounds"):
        p.with_values(m=-1.0)


def test_check_value_names_where_unit_and_interval():
    spec = ParameterSpec("k", "N/m", "stiffness", min=1.0, max=2.0)
    assert check_value(spec, np.float32(1.5), "here") == 1.5
    with pytest.raises(ParameterError) as err:
        check_value(spec, 3, "f.toml: parameters.k")
    assert str(err.value) == "f.toml: parameters.k = 3 N/m is not physical: it must lie in [1, 2] (stiffness)"
    dimensionless = ParameterSpec("n", "", "exponent")
    with pytest.raises(ParameterError, match=r"^n = -1 is not physical"):
        check_value(dimensionless, -1, "n")
    with pytest.raises(ParameterError, match="^n must be a number in 1, got 'x'$"):
        check_value(dimensionless, "x", "n")


def test_as_number_shortens_what_it_quotes():
    with pytest.raises(ParameterError) as err:
        as_number("x" * 10_000, "v", finite=True)
    assert str(err.value).startswith("v must be a finite number, got 'xxx")
    assert len(str(err.value)) < 120
    assert as_number(np.int64(3), "v") == 3.0 and type(as_number(np.int64(3), "v")) is float
    assert math.isnan(as_number(math.nan, "v"))
    with pytest.raises(ParameterError, match="v must be a finite number, got nan"):
        as_number(math.nan, "v", finite=True)
