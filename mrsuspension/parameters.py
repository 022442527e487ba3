"""Model parameters: value, SI unit, bounds and a fixed flag.

A :class:`Parameter` is one number of a model with the unit it is expressed
in (always SI inside the library), the interval an optimiser may move it in
and whether it is held fixed during a fit. :class:`Parameters` is an ordered,
name-indexed collection of them, in the order the model declares them.

Models declare what they need with :class:`ParameterSpec`: name, unit,
description and the physically admissible interval. Values outside that
interval (a negative mass, stiffness or damping) are rejected when the
parameters are built, with a message naming the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, replace

__all__ = ["Parameter", "ParameterSpec", "Parameters", "ParameterError"]


class ParameterError(ValueError):
    """A parameter value, unit or bound is missing, unknown or non-physical."""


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
        Value in ``unit``.
    unit : str
        SI unit.
    min, max : float
        Bounds an optimiser may move the value in (``-inf``/``inf`` for none).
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
        if not isinstance(self.value, (int, float)) or isinstance(self.value, bool):
            raise ParameterError(
                f"parameter {self.name!r}: value must be a real number, got {self.value!r}")
        if not math.isfinite(self.value):
            raise ParameterError(f"parameter {self.name!r}: value must be finite, got {self.value!r}")
        if self.min > self.max:
            raise ParameterError(
                f"parameter {self.name!r}: min ({self.min}) is greater than max ({self.max})")
        if not self.min <= self.value <= self.max:
            raise ParameterError(
                f"parameter {self.name!r}: value {self.value} lies outside its bounds "
                f"[{self.min}, {self.max}]")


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

        Raises
        ------
        ParameterError
            If a name is unknown or a value falls outside its bounds.
        """
        unknown = set(values) - set(self._items)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(self._items)}")
        return Parameters(
            replace(p, value=float(values[p.name])) if p.name in values else p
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
            specs. Specs with a default may be left out.
        where : str
            Prefix for error messages (for example a file name).

        Raises
        ------
        ParameterError
            Unknown or missing names, non-numbers, values outside the
            physical interval of the spec, or a unit that is not the spec's.
        """
        specs = tuple(specs)
        values = dict(values or {})
        prefix = f"{where}: " if where else ""
        known = {s.name for s in specs}
        unknown = [k for k in values if k not in known]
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
            value = given.value if isinstance(given, Parameter) else given
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(
                    f"{prefix}parameter {spec.name!r} must be a number in {spec.unit or '1'}, "
                    f"got {value!r}")
            if not math.isfinite(value) or not spec.min <= value <= spec.max:
                raise ParameterError(
                    f"{prefix}parameter {spec.name!r} = {value:g} {spec.unit} is not physical: "
                    f"it must lie in [{spec.min:g}, {spec.max:g}] ({spec.description})")
            if isinstance(given, Parameter):
                if given.unit != spec.unit:
                    raise ParameterError(
                        f"{prefix}parameter {spec.name!r} must be in {spec.unit or '1'!r} (SI), "
                        f"got unit {given.unit!r}")
                param = replace(given, name=spec.name, description=given.description or spec.description)
            else:
                param = Parameter(spec.name, float(given), spec.unit,
                                  min=spec.min, max=spec.max, description=spec.description)
            out.append(param)
        return cls(out)

