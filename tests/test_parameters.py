import math

import pytest

from mrsuspension.parameters import Parameter, ParameterError, Parameters, ParameterSpec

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
