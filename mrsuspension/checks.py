"""Argument checks shared by the library's entry points.

One place for what "a number" means: a real number, Python or numpy, but
not a boolean. Each check names the argument, its unit and the expected
form, and raises ``ValueError`` before any work is done.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["is_number", "finite_number", "positive_number", "positive_integer"]


def is_number(value) -> bool:
    """A real number (int, float or a numpy scalar), not a boolean."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _float(value) -> float | None:
    """``value`` as a float, or ``None`` if it is no number or does not fit
    one (an integer past 1.8e308)."""
    if not is_number(value):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def _shown(value) -> str:
    text = repr(value) if not isinstance(value, int) or abs(value) < 10 ** 30 else "an integer too large for a float"
    return text if len(text) <= 60 else text[:57] + "..."


def finite_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number."""
    x = _float(value)
    if x is None or not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number in {unit}, got {_shown(value)}")
    return x


def positive_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number > 0."""
    x = _float(value)
    if x is None or not math.isfinite(x) or x <= 0:
        raise ValueError(f"{name} must be a positive number of {unit}, got {_shown(value)}")
    return x


def positive_integer(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int; ``ValueError`` unless an integer >= ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {_shown(value)}")
    return int(value)
