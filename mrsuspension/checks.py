"""Argument checks shared by the library's entry points.

One place for what "a number" means: a real number, Python or numpy, but
not a boolean. Each check names the argument, its unit and the expected
form, and raises :class:`BadInput` (a ``ValueError``) before any work is
done; :class:`BadType` (also a ``TypeError``) where the argument is of the
wrong kind altogether. The command line reads these as bad input (exit
status 2); any other exception is a bug and shows as one.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["MRSuspensionError", "BadInput", "BadType", "is_number", "finite_number", "positive_number", "positive_integer",
           "bounded_integer", "available_memory", "refuse_memory", "MEMORY_SHARE", "as_float", "shown",
           "import_pandas", "renamed"]


class MRSuspensionError(Exception):
    """The base of every error the library raises on purpose: refused input
    (:class:`BadInput`, a ``ValueError``), a failed solver
    (:class:`~mrsuspension.simulation.stepper.SimulationError`,
    :class:`~mrsuspension.identify.fitting.FitError`, :class:`~mrsuspension.control.mpc.MPCError`,
    each a ``RuntimeError``). ``except MRSuspensionError`` tells them from
    a bug, which raises anything else."""


class BadInput(MRSuspensionError, ValueError):
    """An argument refused before any work: its message names the argument
    and the expected form."""


class BadType(BadInput, TypeError):
    """An argument of the wrong type altogether (a string where a list of
    names is expected, say)."""


def renamed(value, old_value, name: str, old: str):
    """``value``, or ``old_value`` given under the argument's former name
    ``old`` (with a DeprecationWarning); both given is refused."""
    if old_value is None:
        return value
    if value is not None:
        raise BadType(f"give {name}= only ({old}= is its former name)")
    import warnings
    warnings.warn(f"{old}= is now {name}=", DeprecationWarning, stacklevel=3)
    return old_value


def import_pandas(what: str):
    """pandas, for a result's ``to_dataframe`` (``what`` names it); an
    ImportError saying how to install it where it is missing (the library
    itself does not need pandas)."""
    try:
        import pandas
    except ImportError:
        raise ImportError(f"{what} needs pandas: pip install 'mrsuspension[tables]' (or pip install pandas)") from None
    return pandas


#: A run is refused when its estimate exceeds this share of the available memory.
MEMORY_SHARE = 0.8


def available_memory() -> float | None:
    """Memory the machine can give this process now [bytes], or ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def refuse_memory(need: float, what: str, advice: str, have: float | None = None) -> None:
    """``MemoryError`` before any work if ``need`` bytes exceed
    :data:`MEMORY_SHARE` of the available memory (``have``, default the
    machine's): ``what`` says what needs it, ``advice`` what to change."""
    have = available_memory() if have is None else have
    if have is not None and need > MEMORY_SHARE * have:
        raise MemoryError(f"{what} would need about {need / 1e9:.3g} GB, but the machine has "
                          f"{have / 1e9:.3g} GB available: {advice}")


def is_number(value) -> bool:
    """A real number (int, float or a numpy scalar), not a boolean."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def as_float(value) -> float | None:
    """``value`` as a float, or ``None`` if it is no number or does not fit
    one (an integer past 1.8e308)."""
    if not is_number(value):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def shown(value) -> str:
    text = repr(value) if not isinstance(value, int) or abs(value) < 10 ** 30 else "an integer too large for a float"
    return text if len(text) <= 60 else text[:57] + "..."


def finite_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number."""
    x = as_float(value)
    if x is None or not math.isfinite(x):
        raise BadInput(f"{name} must be a finite number in {unit}, got {shown(value)}")
    return x


def positive_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number > 0."""
    x = as_float(value)
    if x is None or not math.isfinite(x) or x <= 0:
        raise BadInput(f"{name} must be a positive number of {unit}, got {shown(value)}")
    return x


def positive_integer(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int; ``ValueError`` unless an integer >= ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise BadInput(f"{name} must be an integer >= {minimum}, got {shown(value)}")
    return int(value)


def bounded_integer(name: str, value, minimum: int, maximum: int, why: str) -> int:
    """``value`` as an int in ``[minimum, maximum]``; :class:`BadInput`
    otherwise, saying ``why`` the bound is there."""
    n = positive_integer(name, value, minimum)
    if n > maximum:
        raise BadInput(f"{name} must be an integer from {minimum} to {maximum:g} ({why}), got {shown(value)}")
    return n
