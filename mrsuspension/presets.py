"""Preset files in ``models/``: vehicles and dampers, each with its source.

A preset is a TOML file a user can copy and edit. Values are SI; each
parameter may be a number or a table ``{value, unit, min, max, fixed}``
(``unit``, if given, must be the model's SI unit: the file says its units,
and only SI is accepted). A vehicle preset::

    kind = "vehicle"
    model = "quarter-car"
    description = "..."
    source = "..."
    [parameters]
    m_b = { value = 380.0, unit = "kg" }

A damper preset also names its catalogue model and may give its command::

    kind = "damper"
    model = "modified-bouc-wen"
    [command]
    kind = "voltage"     # or "current"
    min = 0.0
    max = 2.25

The loader rejects unknown and missing keys, wrong types and non-physical
values with a message naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .dampers import CATALOGUE, damper_class
from .dampers.base import CommandSpec, Damper
from .parameters import Parameter, ParameterError, Parameters
from .vehicle import VEHICLE_SPECS, QuarterCar

__all__ = ["PresetError", "Preset", "load_vehicle", "load_damper", "list_presets", "models_dir",
           "read_preset"]


class PresetError(ParameterError):
    """A preset file is missing, malformed or non-physical."""


_TOP_KEYS = {"kind", "model", "name", "description", "source", "parameters", "command", "smoothing", "notes"}
_PARAM_KEYS = {"value", "unit", "min", "max", "fixed", "description"}
_COMMAND_KEYS = {"kind", "min", "max"}


def models_dir() -> Path:
    """Folder holding the shipped presets: ``models/`` of a clone, or the
    copy installed inside the package as ``mrsuspension/_models``."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "models", here / "_models"):
        if (candidate / "vehicles").is_dir():
            return candidate
    raise PresetError(f"no presets found beside {here} (looked for models/ and _models/): "
                      f"is the package installed completely?")


@dataclass(frozen=True)
class Preset:
    """One preset file, parsed and validated (see :func:`read_preset`)."""

    path: Path
    kind: str
    model: str
    name: str
    description: str
    source: str


def list_presets() -> list[Preset]:
    """Every shipped preset, vehicles first, sorted by name."""
    base = models_dir()
    out = []
    for sub in ("vehicles", "dampers"):
        for f in sorted((base / sub).glob("*.toml")):
            out.append(read_preset(f))
    return out


def _resolve(name_or_path, sub: str) -> Path:
    s = str(name_or_path)
    p = Path(s).expanduser()
    if s.endswith(".toml") or p.is_file() or "/" in s or "\\" in s:
        if not p.is_file():
            raise PresetError(f"preset file {s!r} does not exist")
        return p
    f = models_dir() / sub / f"{s}.toml"
    if not f.is_file():
        known = ", ".join(sorted(x.stem for x in (models_dir() / sub).glob("*.toml")))
        raise PresetError(f"no {sub[:-1]} preset named {s!r}; shipped presets: {known} "
                          f"(or give a path to a .toml file)")
    return f


def _read(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise PresetError(f"{path}: cannot read: {exc}") from None


def _check_str(data, key, path, required=True):
    if key not in data:
        if required:
            raise PresetError(f"{path}: missing key {key!r}")
        return ""
    if not isinstance(data[key], str):
        raise PresetError(f"{path}: key {key!r} must be a string, got {type(data[key]).__name__}")
    return data[key]


def _number(x, where):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise PresetError(f"{where} must be a finite number, got {x!r}")
    return float(x)


def _parameters(data, path, specs) -> dict:
    table = data.get("parameters")
    if not isinstance(table, dict):
        raise PresetError(f"{path}: missing table [parameters]")
    out = {}
    spec_by_name = {s.name: s for s in specs}
    for key, entry in table.items():
        where = f"{path}: parameters.{key}"
        spec = spec_by_name.get(key)
        if spec is None:
            raise PresetError(f"{path}: unknown parameter {key!r}; this model takes: "
                              f"{', '.join(spec_by_name)}")
        if isinstance(entry, dict):
            extra = set(entry) - _PARAM_KEYS
            if extra:
                raise PresetError(f"{where}: unknown key(s) {', '.join(sorted(extra))}; "
                                  f"allowed: {', '.join(sorted(_PARAM_KEYS))}")
            if "value" not in entry:
                raise PresetError(f"{where}: missing key 'value'")
            value = _number(entry["value"], f"{where}.value")
            unit = entry.get("unit", spec.unit)
            if not isinstance(unit, str) or unit != spec.unit:
                raise PresetError(f"{where}: unit must be {spec.unit or '1'!r} (SI), got {unit!r}")
            lo = _number(entry["min"], f"{where}.min") if "min" in entry else spec.min
            hi = _number(entry["max"], f"{where}.max") if "max" in entry else spec.max
            fixed = entry.get("fixed", False)
            if not isinstance(fixed, bool):
                raise PresetError(f"{where}.fixed must be true or false, got {fixed!r}")
            if not spec.min <= value <= spec.max:
                raise PresetError(f"{where} = {value:g} {spec.unit} is not physical: it must lie in "
                                  f"[{spec.min:g}, {spec.max:g}] ({spec.description})")
            try:
                out[key] = Parameter(key, value, spec.unit, max(lo, spec.min), min(hi, spec.max),
                                     fixed, entry.get("description", spec.description))
            except ParameterError as exc:
                raise PresetError(f"{where}: {exc}") from None
        else:
            value = _number(entry, where)
            if not spec.min <= value <= spec.max:
                raise PresetError(f"{where} = {value:g} {spec.unit} is not physical: it must lie in "
                                  f"[{spec.min:g}, {spec.max:g}] ({spec.description})")
            out[key] = value
    return out


def read_preset(path) -> Preset:
    """Parse and validate one preset file (vehicle or damper)."""
    path = Path(path)
    data = _read(path)
    extra = set(data) - _TOP_KEYS
    if extra:
        raise PresetError(f"{path}: unknown key(s) {', '.join(sorted(extra))}; "
                          f"allowed: {', '.join(sorted(_TOP_KEYS))}")
    kind = _check_str(data, "kind", path)
    if kind == "vehicle":
        load_vehicle(path)
    elif kind == "damper":
        load_damper(path)
    else:
        raise PresetError(f"{path}: kind must be 'vehicle' or 'damper', got {kind!r}")
    return Preset(path, kind, _check_str(data, "model", path), data.get("name", path.stem),
                  _check_str(data, "description", path, False), _check_str(data, "source", path))


def _header(data, path, kind):
    extra = set(data) - _TOP_KEYS
    if extra:
        raise PresetError(f"{path}: unknown key(s) {', '.join(sorted(extra))}; "
                          f"allowed: {', '.join(sorted(_TOP_KEYS))}")
    got = _check_str(data, "kind", path)
    if got != kind:
        raise PresetError(f"{path}: kind is {got!r}, expected {kind!r}")
    _check_str(data, "source", path)
    _check_str(data, "description", path, required=False)
    return _check_str(data, "model", path), data.get("name", path.stem)


def load_vehicle(name_or_path="thesis") -> QuarterCar:
    """Load a vehicle preset by name (``models/vehicles/NAME.toml``) or path."""
    path = _resolve(name_or_path, "vehicles")
    data = _read(path)
    model, name = _header(data, path, "vehicle")
    if model != "quarter-car":
        raise PresetError(f"{path}: vehicle model must be 'quarter-car', got {model!r}")
    values = _parameters(data, path, VEHICLE_SPECS)
    try:
        params = Parameters.from_specs(VEHICLE_SPECS, values, where=str(path))
    except ParameterError as exc:
        raise PresetError(str(exc)) from None
    return QuarterCar(params, name=str(name), source=data["source"])


def load_damper(name_or_path="spencer1997", **overrides) -> Damper:
    """Load a damper preset by name (``models/dampers/NAME.toml``) or path.

    ``overrides`` (``smoothing``, ``command``) replace the file's values.
    """
    path = _resolve(name_or_path, "dampers")
    data = _read(path)
    model, name = _header(data, path, "damper")
    if model not in CATALOGUE:
        raise PresetError(f"{path}: unknown damper model {model!r}; the catalogue has: "
                          f"{', '.join(CATALOGUE)}")
    cls = damper_class(model)
    command = cls.default_command
    if "command" in data:
        c = data["command"]
        if not isinstance(c, dict):
            raise PresetError(f"{path}: command must be a table with kind, min, max")
        extra = set(c) - _COMMAND_KEYS
        if extra:
            raise PresetError(f"{path}: command: unknown key(s) {', '.join(sorted(extra))}; "
                              f"allowed: kind, min, max")
        try:
            command = CommandSpec(c.get("kind", command.kind),
                                  _number(c.get("min", command.min), f"{path}: command.min"),
                                  _number(c.get("max", command.max), f"{path}: command.max"))
        except ParameterError as exc:
            raise PresetError(f"{path}: command: {exc}") from None
    smoothing = overrides.pop("smoothing", data.get("smoothing"))
    kwargs = {"command": overrides.pop("command", command), "name": str(name), "source": data["source"]}
    if smoothing is not None:
        kwargs["smoothing"] = _number(smoothing, f"{path}: smoothing")
    if overrides:
        raise TypeError(f"unexpected keyword(s): {', '.join(overrides)}")
    # units of the specs depend on the command (V or A)
    values = _parameters(data, path, cls.specs_for(kwargs["command"]))
    try:
        return cls(values, **kwargs)
    except ParameterError as exc:
        msg = str(exc)
        raise PresetError(msg if str(path) in msg else f"{path}: {msg}") from None
