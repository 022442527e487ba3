"""Model parameters: value, SI unit, bounds and a fixed flag.

A :class:`Parameter` is one number of a model with the unit it is expressed
in (always SI inside the library), the interval an optimiser may move it in
and whether it is held fixed during a fit. :class:`Parameters` is an ordered,
name-indexed collection of them, in the order the model declares them.

Models declare what they need with :class:`ParameterSpec`: name, unit,
description and the physically admissible interval. Values outside that
interval (a negative mass, stiffness or damping) are rejected when the
parameters are built, with a message naming the parameter.

Every check of a parameter's number lives in one function here:
:func:`as_number` (is it a number at all, by :func:`~mrsuspension.checks.is_number`),
:func:`check_value` (is it physical for its spec) and :func:`check_bounds`
(do bounds form an interval holding the value). The
constructors and the preset loader call them with their own ``where``, so
messages name a parameter or a file and key.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, replace

from ..checks import BadInput, is_number

__all__ = ["Parameter", "ParameterSpec", "Parameters", "ParameterError", "as_number",
           "check_value", "check_bounds"]


class ParameterError(BadInput):
    """A parameter value, unit or bound is missing, unknown or non-physical."""


# a message quotes what it was given, but a 10 kB string or a long list would bury it
_shown = reprlib.Repr()
_shown.maxstring = _shown.maxother = 60


def as_number(value, what: str, *, unit: str | None = None, finite: bool = False) -> float:
    """Return ``value`` as a Python float, or say why it is not a number.

    Python and numpy integers and floats are numbers; booleans (Python
    ``bool`` and ``numpy.bool_``) are not, although Python counts ``True``
    as 1: a flag where a value belongs is a mistake, not a 1.

    Parameters
    ----------
    value : object
        What was given.
    what : str
        Subject of the message, for example ``"parameter 'm'"`` or
        ``"f.toml: parameters.m_b"``.
    unit : str, optional
        SI unit named in the message (``"1"`` for dimensionless).
    finite : bool
        Also refuse ``nan`` and ``inf``.

    Returns
    -------
    float

    Raises
    ------
    ParameterError
        ``"{what} must be a [finite] number [in unit], got ..."``; an
        integer too large for a float (past 1.8e308) included.
    """
    expected = f"{'a finite' if finite else 'a'} number" + (f" in {unit}" if unit is not None else "")
    if not is_number(value):
        raise ParameterError(f"{what} must be {expected}, got {_shown.repr(value)}")
    try:
        x = float(value)
    except OverflowError:
        # an integer beyond 1.8e308; its repr may itself be refused past 4300 digits
        n = abs(int(value))
        digits = int(math.log10(n)) + 1
        if 10 ** (digits - 1) > n:  # log10 rounds 99...9 up to the next power of ten
            digits -= 1
        raise ParameterError(f"{what} must be {expected}, got an integer of {digits} digits, "
                             f"too large for a float") from None
    if finite and not math.isfinite(x):
        raise ParameterError(f"{what} must be {expected}, got {x!r}")
    return x


def _quantity(x: float, unit: str) -> str:
    return f"{x:g} {unit}".rstrip()


def check_value(spec: ParameterSpec, value, where: str) -> float:
    """Return ``value`` as a float if it is physical for ``spec``.

    Parameters
    ----------
    spec : ParameterSpec
        Gives the unit and the admissible interval ``[spec.min, spec.max]``.
    value : object
        A number (Python or numpy, not a boolean) in ``spec.unit``.
    where : str
        Subject of the message, for example ``"parameter 'm'"`` or
        ``"f.toml: parameters.m_b"``.

    Raises
    ------
    ParameterError
        Not a number, or not finite, or outside the interval; the message
        names ``where``, the unit and the interval.
    """
    x = as_number(value, where, unit=spec.unit or "1")
    # a spec may be unbounded, a value may not: inf is not a mass
    if not math.isfinite(x) or not spec.min <= x <= spec.max:
        raise ParameterError(
            f"{where} = {_quantity(x, spec.unit)} is not physical: "
            f"it must lie in [{spec.min:g}, {spec.max:g}] ({spec.description})")
    return x


def check_bounds(value: float, lo: float, hi: float, where: str) -> None:
    """Check that ``[lo, hi]`` is an interval and holds ``value``.

    Parameters
    ----------
    value, lo, hi : float
        Value and its bounds, in one unit (``-inf``/``inf`` for no bound).
    where : str
        Subject of the message.

    Raises
    ------
    ParameterError
        A bound is ``nan``, ``lo > hi``, or ``value`` lies outside.
    """
    if math.isnan(lo) or math.isnan(hi):
        raise ParameterError(f"{where}: bounds must be numbers or +-inf, got [{lo}, {hi}]")
    if lo > hi:
        raise ParameterError(f"{where}: min ({lo:g}) is greater than max ({hi:g})")
    if not lo <= value <= hi:
        raise ParameterError(f"{where}: value {value:g} lies outside its bounds [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class ParameterSpec:
    """What a model declares about one of its parameters.

    Parameters
    ----------
    name : str
        Identifier used in equations, preset files and results.
    unit : str
        SI unit the value is expressed in (``""`` for dimensionless).
    description : str
        One line saying what the parameter is.
    min, max : float
        Physically admissible closed interval. Defaults to ``[0, inf)``:
        most parameters of a mechanical model are non-negative.
    default : float or None
        Value used when a model is built without one; ``None`` means the
        value must be given.
    """

    name: str
    unit: str
    description: str = ""
    min: float = 0.0
    max: float = math.inf
    default: float | None = None


@dataclass(frozen=True)
class Parameter:
    """One model parameter.

    Parameters
    ----------
    name : str
        Identifier.
    value : float
        Value in ``unit``: a finite Python or numpy number, stored as a
        Python float.
    unit : str
        SI unit.
    min, max : float
        Bounds an optimiser may move the value in (``-inf``/``inf`` for none),
        stored as Python floats.
    fixed : bool
        Held at ``value`` by a fit.
    description : str
        One line saying what it is.
    """

    name: str
    value: float
    unit: str = ""
    min: float = -math.inf
    max: float = math.inf
    fixed: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        what = f"parameter {self.name!r}"
        value = as_number(self.value, f"{what}: value", finite=True)
        lo = as_number(self.min, f"{what}: min")
        hi = as_number(self.max, f"{what}: max")
        check_bounds(value, lo, hi, what)
        # frozen: normalise numpy scalars and ints once, here
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "min", lo)
        object.__setattr__(self, "max", hi)


class Parameters(Mapping[str, Parameter]):
    """Ordered collection of :class:`Parameter`, indexed by name.

    Parameters
    ----------
    items : iterable of Parameter
        In the order the model declares them.
    """

    def __init__(self, items: Iterable[Parameter] = ()):
        self._items: dict[str, Parameter] = {}
        for item in items:
            if item.name in self._items:
                raise ParameterError(f"parameter {item.name!r} is given twice")
            self._items[item.name] = item

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(f"no parameter {name!r}; known: {', '.join(self._items)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        body = ", ".join(f"{p.name}={p.value:g} {p.unit}".rstrip() for p in self._items.values())
        return f"Parameters({body})"

    def valuesdict(self) -> dict[str, float]:
        """Return ``{name: value}`` in declaration order (SI units)."""
        return {name: p.value for name, p in self._items.items()}

    def with_values(self, **values: float) -> "Parameters":
        """Return a copy with some values replaced (bounds are kept).

        Values may be Python or numpy numbers; they are stored as floats.

        Raises
        ------
        ParameterError
            If a name is unknown, a value is not a finite number (a boolean
            or a string is not) or falls outside its bounds.
        """
        unknown = set(values) - set(self._items)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(self._items)}")
        # Parameter checks and converts the value: float() here would take True and "3"
        return Parameters(
            replace(p, value=values[p.name]) if p.name in values else p
            for p in self._items.values())

    def with_fixed(self, **fixed: bool) -> "Parameters":
        """Return a copy with some ``fixed`` flags changed."""
        unknown = set(fixed) - set(self._items)
        if unknown:
            raise ParameterError(f"unknown parameter(s) {', '.join(sorted(unknown))}")
        return Parameters(
            replace(p, fixed=bool(fixed[p.name])) if p.name in fixed else p
            for p in self._items.values())

    @classmethod
    def from_specs(cls, specs: Iterable[ParameterSpec],
                   values: Mapping[str, float | Parameter] | None = None,
                   *, where: str = "") -> "Parameters":
        """Build parameters for a model from its specs and given values.

        Parameters
        ----------
        specs : iterable of ParameterSpec
            What the model declares.
        values : mapping, optional
            ``{name: value}`` or ``{name: Parameter}``; names must be among the
            specs. Specs with a default may be left out. Values may be Python
            or numpy numbers (not booleans) and are stored as floats; the
            bounds of a given Parameter are narrowed to the spec's interval.
        where : str
            Prefix for error messages (for example a file name).

        Raises
        ------
        ParameterError
            Unknown or missing names, non-numbers, values outside the
            physical interval of the spec, or a unit that is not the spec's.
        """
        specs = tuple(specs)
        prefix = f"{where}: " if where else ""
        if values is not None and not isinstance(values, Mapping):
            raise ParameterError(f"{prefix}parameter values must be a mapping of name to number, "
                                 f"got {type(values).__name__}")
        values = dict(values or {})
        known = {s.name for s in specs}
        unknown = [str(k) for k in values if k not in known]
        if unknown:
            raise ParameterError(
                f"{prefix}unknown parameter(s) {', '.join(unknown)}; "
                f"this model takes: {', '.join(s.name for s in specs)}")
        out = []
        for spec in specs:
            given = values.get(spec.name, spec.default)
            if given is None:
                raise ParameterError(
                    f"{prefix}missing parameter {spec.name!r} ({spec.description}, in {spec.unit or '1'})")
            value = check_value(spec, given.value if isinstance(given, Parameter) else given,
                                f"{prefix}parameter {spec.name!r}")
            if isinstance(given, Parameter):
                if given.unit != spec.unit:
                    raise ParameterError(
                        f"{prefix}parameter {spec.name!r} must be in {spec.unit or '1'!r} (SI), "
                        f"got unit {given.unit!r}")
                # the physical interval holds whatever bounds the caller chose
                param = replace(given, name=spec.name, min=max(given.min, spec.min),
                                max=min(given.max, spec.max),
                                description=given.description or spec.description)
            else:
                param = Parameter(spec.name, value, spec.unit,
                                  min=spec.min, max=spec.max, description=spec.description)
            out.append(param)
        return cls(out)
