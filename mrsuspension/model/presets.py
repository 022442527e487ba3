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

``min`` and ``max`` of a parameter narrow the physical interval of the
model (for a fit); they may not widen it. ``smoothing`` (damper presets
only) is the velocity scale of the smooth sign and abs [m/s]. A vehicle
may set ``tyre = "unilateral"`` (a tyre that cannot pull the wheel down;
default ``"linear"``, the thesis's), ``tyre_smoothing`` [N] and
``parallel_damping`` (``true``, the default and the thesis's eq. 3.2c: a
controllable damper adds to the car's ``c_b``; ``false``: it replaces it,
as in a production semi-active car; see
:class:`~mrsuspension.model.vehicle.QuarterCar`).

The loader rejects unknown and missing keys, wrong types and non-physical
values with a :class:`PresetError` naming the file and the key, before any
model is built: an unreadable, binary or non-TOML file included.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..checks import BadInput, BadType
from ..dampers import CATALOGUE, damper_class
from ..dampers.base import CommandSpec, Damper
from .parameters import (Parameter, ParameterError, Parameters, ParameterSpec, as_number,
                         check_bounds, check_value)
from .vehicle import TYRES, VEHICLE_SPECS, QuarterCar

__all__ = ["PresetError", "Preset", "load_vehicle", "load_damper", "list_presets", "models_dir",
           "read_preset", "write_preset", "quarter_car", "as_damper", "as_vehicle"]


class PresetError(ParameterError, BadInput):
    """A preset file is missing, malformed or non-physical (a ``ValueError``)."""


_COMMON_KEYS = {"kind", "model", "name", "description", "source", "parameters", "notes"}
#: Top-level keys of each kind of preset: a command or a smoothing means nothing to a car.
_TOP_KEYS = {"vehicle": _COMMON_KEYS | {"tyre", "tyre_smoothing", "parallel_damping"},
             # provenance: a fitted preset's record of its data, model, date and fit quality
             "damper": _COMMON_KEYS | {"command", "smoothing", "provenance"}}
_PARAM_KEYS = {"value", "unit", "min", "max", "fixed", "description"}
_COMMAND_KEYS = {"kind", "min", "max"}
_DAMPER_OVERRIDES = {"smoothing", "command"}


def models_dir() -> Path:
    """Folder holding the shipped presets: ``models/`` of a clone, or the
    copy installed inside the package as ``mrsuspension/_models``."""
    here = Path(__file__).resolve().parent.parent  # mrsuspension/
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
    provenance: dict | None = None

    def fit_quality(self) -> str:
        """A fitted preset's NRMSE from its provenance ('' for others)."""
        prov = self.provenance or {}
        parts = []
        if "nrmse_overall_percent" in prov:
            parts.append(f"NRMSE {float(prov['nrmse_overall_percent']):.1f} % on its {len(prov.get('data', []))} "
                         f"test(s)")
        if "held_out_median_percent" in prov:
            parts.append(f"held out {float(prov['held_out_median_percent']):.1f} %")
        return ", ".join(parts)


def list_presets() -> list[Preset]:
    """Every shipped preset, vehicles first, sorted by name.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> [p.name for p in ms.list_presets() if p.kind == "vehicle"]
    ['passenger-car', 'thesis']
    """
    base = models_dir()
    out = []
    for sub in ("vehicles", "dampers"):
        for f in sorted((base / sub).glob("*.toml")):
            out.append(read_preset(f))
    return out


# -- reading a file ----------------------------------------------------------------

def _resolve(name_or_path, sub: str) -> Path:
    s = str(name_or_path)
    if s.endswith(".toml") or Path(s).is_file() or "/" in s or "\\" in s or s.startswith("~"):
        try:
            return Path(s).expanduser()
        except RuntimeError:  # ~user of a user this machine does not know
            raise PresetError(f"preset file {s!r}: no home directory for {s.split('/')[0]!r}") from None
    f = models_dir() / sub / f"{s}.toml"
    if not f.is_file():
        known = ", ".join(sorted(x.stem for x in (models_dir() / sub).glob("*.toml")))
        raise PresetError(f"no {sub[:-1]} preset named {s!r}; shipped presets: {known} "
                          f"(or give a path to a .toml file)")
    return f


def _read(path: Path) -> dict:
    """The TOML document in ``path``; each way of failing is a PresetError naming it."""
    if path.is_dir():
        raise PresetError(f"{path}: is a directory, not a preset file")
    if not path.is_file():
        # a FIFO or a device would block or never end: regular files only
        raise PresetError(f"{path}: not a regular file" if path.exists()
                          else f"{path}: preset file does not exist")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PresetError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        # -sig: some Windows editors start UTF-8 with a byte-order mark, which TOML refuses
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PresetError(f"{path}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start}): "
                          f"a preset is a TOML text file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{path}: not valid TOML: {exc}") from None
    except ValueError:
        # tomllib's only other ValueError: Python reads no integer of over 4300 digits
        raise PresetError(f"{path}: not valid TOML for a preset: an integer has over 4300 digits") from None
    except RecursionError:
        raise PresetError(f"{path}: not valid TOML for a preset: arrays or tables nested too deeply") from None
    if not data:
        raise PresetError(f"{path}: the file is empty; a preset needs kind, model, source and [parameters]")
    return data


@contextmanager
def _in_file(path: Path):
    """Raise every ParameterError of building from ``path`` as a PresetError naming it.

    The checks of :mod:`~mrsuspension.model.parameters`, the damper classes and
    :class:`~mrsuspension.dampers.base.CommandSpec` raise ParameterError;
    a caller of the loader catches one type and always learns the file.
    """
    try:
        yield
    except PresetError:
        raise
    except ParameterError as exc:
        msg = str(exc)
        raise PresetError(msg if str(path) in msg else f"{path}: {msg}") from None


# -- checking what was read ----------------------------------------------------------

def _check_keys(table: dict, allowed: Iterable[str], where: str) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise PresetError(f"{where}: unknown key(s) {', '.join(extra)}; "
                          f"allowed: {', '.join(sorted(allowed))}")


def _string(table: dict, key: str, where: str | Path, required: bool = True) -> str:
    if key not in table:
        if required:
            raise PresetError(f"{where}: missing key {key!r}")
        return ""
    if not isinstance(table[key], str):
        raise PresetError(f"{where}: key {key!r} must be a string, got {type(table[key]).__name__}")
    return table[key]


def _header(data: dict, path: Path, kind: str) -> Preset:
    """Check the top level of a preset of ``kind``: its keys and its strings."""
    got = _string(data, "kind", path)
    if got != kind:
        raise PresetError(f"{path}: kind is {got!r}, expected {kind!r}")
    _check_keys(data, _TOP_KEYS[kind], str(path))
    _string(data, "notes", path, required=False)
    return Preset(path, kind, _string(data, "model", path),
                  _string(data, "name", path, required=False) or path.stem,
                  _string(data, "description", path, required=False), _string(data, "source", path),
                  data.get("provenance") if isinstance(data.get("provenance"), dict) else None)


def _physical(x, spec: ParameterSpec, where: str) -> float:
    """A number written in the file, inside the physical interval of ``spec``."""
    return check_value(spec, as_number(x, where, finite=True), where)


def _entry(entry: dict, spec: ParameterSpec, where: str) -> Parameter:
    """A parameter written as a table ``{value, unit, min, max, fixed, description}``."""
    _check_keys(entry, _PARAM_KEYS, where)
    if "value" not in entry:
        raise PresetError(f"{where}: missing key 'value'")
    value = check_value(spec, as_number(entry["value"], f"{where}.value", finite=True), where)
    unit = entry.get("unit", spec.unit)
    if unit != spec.unit:
        raise PresetError(f"{where}: unit must be {spec.unit or '1'!r} (SI), got {unit!r}")
    # bounds narrow the physical interval (for a fit); below it a mass could go negative
    lo = _physical(entry["min"], spec, f"{where}.min") if "min" in entry else spec.min
    hi = _physical(entry["max"], spec, f"{where}.max") if "max" in entry else spec.max
    check_bounds(value, lo, hi, where)
    fixed = entry.get("fixed", False)
    if not isinstance(fixed, bool):
        raise PresetError(f"{where}.fixed must be true or false, got {fixed!r}")
    description = _string(entry, "description", where, required=False) or spec.description
    return Parameter(spec.name, value, spec.unit, lo, hi, fixed, description)


def _parameters(data: dict, path: Path, specs) -> Parameters:
    """The table [parameters], each entry checked once against its spec, as
    :class:`Parameters` in the model's order (what the model is built with).

    Every parameter of the model must be there, those with a default in the
    library included: a preset is a record of a damper or car, and one left
    out (a Bingham damper's ``fc_b``) would silently be the default, 0.
    """
    if "parameters" not in data:
        raise PresetError(f"{path}: missing table [parameters]")
    table = data["parameters"]
    if not isinstance(table, dict):
        raise PresetError(f"{path}: parameters must be a table [parameters], got {type(table).__name__}")
    by_name = {s.name: s for s in specs}
    out = {}
    for key, entry in table.items():
        spec = by_name.get(key)
        if spec is None:
            raise PresetError(f"{path}: unknown parameter {key!r}; this model takes: "
                              f"{', '.join(by_name)}")
        where = f"{path}: parameters.{key}"
        if isinstance(entry, dict):
            out[key] = _entry(entry, spec, where)
        else:
            # as Parameters.from_specs makes a bare value: the spec's bounds and description
            out[key] = Parameter(spec.name, _physical(entry, spec, where), spec.unit, spec.min, spec.max,
                                 description=spec.description)
    missing = [s for s in specs if s.name not in table]
    if missing:
        listed = "; ".join(f"{s.name!r} ({s.description}, in {s.unit or '1'})" for s in missing)
        raise PresetError(f"{path}: missing parameter{'s' if len(missing) > 1 else ''} {listed}: a preset gives "
                          f"every parameter of its model (write 0 where it is zero, e.g. "
                          f"{missing[0].name} = {{ value = 0.0, unit = \"{missing[0].unit}\" }})")
    return Parameters(out[s.name] for s in specs)


def _command(data: dict, path: Path, default: CommandSpec) -> CommandSpec:
    """The table [command]; keys left out come from the model's default."""
    if "command" not in data:
        return default
    table, where = data["command"], f"{path}: command"
    if not isinstance(table, dict):
        raise PresetError(f"{where} must be a table with kind, min, max, got {type(table).__name__}")
    _check_keys(table, _COMMAND_KEYS, where)
    lo = as_number(table["min"], f"{where}.min", finite=True) if "min" in table else default.min
    hi = as_number(table["max"], f"{where}.max", finite=True) if "max" in table else default.max
    try:
        return CommandSpec(table.get("kind", default.kind), lo, hi)
    except ParameterError as exc:  # its kind, or min > max: CommandSpec says which
        raise PresetError(f"{where}: {exc}") from None


# -- the document read once, and the model built from it --------------------------

@dataclass(frozen=True)
class _Document:
    """A preset file checked whole: its header, its parameters (each checked
    against its spec) and the keywords of the model's constructor."""

    preset: Preset
    build: type  # QuarterCar or the damper's catalogue class
    parameters: Parameters
    options: dict

    def model(self):
        """The vehicle or the damper the file describes (built here only)."""
        return self.build(self.parameters, **self.options)


def _document(data: dict, path: Path, kind: str | None = None, overrides: dict | None = None) -> _Document:
    """Check the whole of ``data`` (a preset of ``kind``, or of the kind it
    says): every message names ``path`` and the key. ``overrides`` of a
    damper (``smoothing``, ``command``) replace the file's values, which are
    checked all the same."""
    if kind is None:
        kind = _string(data, "kind", path)
        if kind not in _TOP_KEYS:
            raise PresetError(f"{path}: kind must be 'vehicle' or 'damper', got {kind!r}")
    head = _header(data, path, kind)
    return (_vehicle(data, path, head) if kind == "vehicle"
            else _damper(data, path, head, overrides or {}))


def _vehicle(data: dict, path: Path, head: Preset) -> _Document:
    if head.model != "quarter-car":
        raise PresetError(f"{path}: vehicle model must be 'quarter-car', got {head.model!r}")
    params = _parameters(data, path, VEHICLE_SPECS)
    tyre = _string(data, "tyre", path, required=False) or "linear"
    if tyre not in TYRES:
        raise PresetError(f"{path}: tyre must be one of {', '.join(repr(t) for t in TYRES)}, got {tyre!r}")
    kwargs = {"name": head.name, "source": head.source, "tyre": tyre}
    if "tyre_smoothing" in data:
        kwargs["tyre_smoothing"] = as_number(data["tyre_smoothing"], f"{path}: tyre_smoothing", unit="N", finite=True)
    if "parallel_damping" in data:
        flag = data["parallel_damping"]
        if not isinstance(flag, bool):
            raise PresetError(f"{path}: parallel_damping must be true (the controllable damper adds to c_b) or "
                              f"false (it replaces c_b), got {flag!r}")
        kwargs["parallel_damping"] = flag
    return _Document(head, QuarterCar, params, kwargs)


def _damper(data: dict, path: Path, head: Preset, overrides: dict) -> _Document:
    if head.model not in CATALOGUE:
        raise PresetError(f"{path}: unknown damper model {head.model!r}; the catalogue has: "
                          f"{', '.join(CATALOGUE)}")
    cls = damper_class(head.model)
    # the file is checked whole, even where an override replaces it
    kwargs = {"command": _command(data, path, cls.default_command), "name": head.name,
              "source": head.source}
    if "smoothing" in data:
        kwargs["smoothing"] = as_number(data["smoothing"], f"{path}: smoothing", unit="m/s", finite=True)
    if overrides.get("command") is not None:
        if not isinstance(overrides["command"], CommandSpec):
            raise BadType(f"load_damper: command must be a CommandSpec, got {type(overrides['command']).__name__}")
        kwargs["command"] = overrides["command"]
    if overrides.get("smoothing") is not None:
        kwargs["smoothing"] = as_number(overrides["smoothing"], "smoothing", unit="m/s", finite=True)
    # units of the specs depend on the command (V or A); the damper checks smoothing > 0
    return _Document(head, cls, _parameters(data, path, cls.specs_for(kwargs["command"])), kwargs)


def read_preset(path) -> Preset:
    """Parse and validate one preset file (vehicle or damper).

    Parameters
    ----------
    path : str or path
        A ``.toml`` preset file.

    Returns
    -------
    Preset
        Its kind, model, name, description and source; the model it
        describes was built, so the file is valid.

    Raises
    ------
    PresetError
        Naming the file, and the key where there is one.
    """
    path = Path(path)
    with _in_file(path):
        doc = _document(_read(path), path)
        doc.model()  # the relations a model checks between its values (a damper's validate)
        return doc.preset


def write_preset(path, data, *, header: str = "", overwrite: bool = False, out=None) -> Path:
    """Write a preset file: ``data`` as TOML, checked to load first.

    Parameters
    ----------
    path : str or path
        The ``.toml`` file to write.
    data : dict
        The preset's document as the loader reads it (``kind``, ``model``,
        ``name``, ``description``, ``source``, ``[command]``,
        ``[parameters]``, ``[provenance]``...).
    header : str
        Comment lines put before the document (each prefixed ``# ``): what
        a reader of the file should know that its keys cannot say.
    overwrite : bool
        Replace an existing file.
    out : mrsuspension.fileio.Outputs, optional
        A transaction of other files to write the preset in (placed all or
        none with them when it commits); by default its own.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    PresetError
        ``data`` does not make a preset :func:`read_preset` accepts (the
        message names the key); nothing is written.
    """
    import tomli_w

    from ..fileio import outputs
    target = Path(path)
    comments = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    text = comments + tomli_w.dumps(data)
    with _in_file(target):  # the document as the loader will read it back
        _document(tomllib.loads(text), target).model()
    if out is not None:
        return out.write_bytes(target, text.encode())
    with outputs(overwrite) as own:
        own.write_bytes(target, text.encode())
    return target


def as_damper(damper, argument: str = "damper") -> Damper:
    """``damper`` itself if it is a :class:`~mrsuspension.dampers.base.Damper`,
    else the damper of the preset it names (a name from ``models/dampers``
    or a ``.toml`` path): how every library call that takes a damper reads it.

    Raises
    ------
    BadType
        Neither a Damper nor a name or path (``argument`` names it).
    PresetError
        No such preset, or an invalid one.
    """
    return _as_model(damper, Damper, load_damper, argument, "damper", "spencer1997")


def as_vehicle(car, argument: str = "car") -> QuarterCar:
    """``car`` itself if it is a :class:`~mrsuspension.model.vehicle.QuarterCar`,
    else the car of the vehicle preset it names (a name from
    ``models/vehicles`` or a ``.toml`` path).

    Raises
    ------
    BadType
        Neither a QuarterCar nor a name or path (``argument`` names it).
    PresetError
        No such preset, or an invalid one.
    """
    return _as_model(car, QuarterCar, load_vehicle, argument, "vehicle", "passenger-car")


def _as_model(value, kind: type, load, argument: str, preset: str, example: str):
    """``value`` if it is a ``kind``, else ``load(value)`` for a preset name
    or path: the one reading behind :func:`as_damper` and :func:`as_vehicle`."""
    import os
    if isinstance(value, kind):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load(value)
    raise BadType(f"{argument} must be a {kind.__name__} or a {preset} preset name (for example {example!r}), "
                  f"got {type(value).__name__}")


def load_vehicle(name_or_path="thesis") -> QuarterCar:
    """Load a vehicle preset.

    Parameters
    ----------
    name_or_path : str or path
        A shipped preset name (``models/vehicles/NAME.toml``) or a path to
        a ``.toml`` file.

    Returns
    -------
    QuarterCar
        SI values, with the preset's name and source.

    Raises
    ------
    PresetError
        Unknown name, or a file that is missing, unreadable or malformed;
        the message names the file and the key.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.load_vehicle("passenger-car").m_b   # kg
    380.0
    """
    path = _resolve(name_or_path, "vehicles")
    with _in_file(path):
        return _document(_read(path), path, "vehicle").model()


def load_damper(name_or_path="spencer1997", **overrides) -> Damper:
    """Load a damper preset.

    Parameters
    ----------
    name_or_path : str or path
        A shipped preset name (``models/dampers/NAME.toml``) or a path to a
        ``.toml`` file.
    **overrides
        ``smoothing`` (float, m/s) and ``command`` (:class:`CommandSpec`)
        replace the file's values; ``None`` keeps them.

    Returns
    -------
    Damper
        The catalogue model the file names, with its SI values.

    Raises
    ------
    PresetError
        Unknown name, or a file that is missing, unreadable or malformed;
        the message names the file and the key.
    TypeError
        An override other than ``smoothing`` and ``command``, or a
        ``command`` that is not a :class:`CommandSpec`.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.load_damper("spencer1997").model
    'modified-bouc-wen'
    """
    unexpected = set(overrides) - _DAMPER_OVERRIDES
    if unexpected:
        raise BadType(f"load_damper: unexpected keyword(s): {', '.join(sorted(unexpected))}")
    path = _resolve(name_or_path, "dampers")
    with _in_file(path):
        return _document(_read(path), path, "damper", overrides).model()


def quarter_car(name_or_path=None, **values) -> QuarterCar:
    """A quarter car: a vehicle preset, or SI values.

    Parameters
    ----------
    name_or_path : str or path, optional
        A vehicle preset name or ``.toml`` path (see :func:`load_vehicle`).
        Default: ``'thesis'``, the vehicle of thesis Table 3-1.
    **values
        Instead of a preset: ``m_b``, ``m_w`` [kg], ``k_b``, ``k_w`` [N/m],
        ``c_b``, ``c_w`` [N s/m], and the optional keywords of
        :meth:`QuarterCar.from_values` (``name``, ``source``...).

    Returns
    -------
    QuarterCar

    Raises
    ------
    PresetError
        The preset is unknown or malformed.
    ParameterError
        A value is missing, unknown or non-physical.
    TypeError
        Both a preset and values are given.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> ms.quarter_car().m_b
    380.0
    >>> ms.quarter_car(m_b=300.0, m_w=40.0, k_b=2e4, k_w=2e5, c_b=1e3, c_w=0.0).m_w
    40.0
    """
    if not values:
        return load_vehicle("thesis" if name_or_path is None else name_or_path)
    if name_or_path is not None:
        raise BadType(f"quarter_car: give a preset ({name_or_path!r}) or SI values, not both")
    return QuarterCar.from_values(**values)
