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


def finite_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number."""
    if not is_number(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number in {unit}, got {value!r}")
    return float(value)


def positive_number(name: str, value, unit: str) -> float:
    """``value`` as a float; ``ValueError`` unless a finite number > 0."""
    if not is_number(value) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number of {unit}, got {value!r}")
    return float(value)


def positive_integer(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int; ``ValueError`` unless an integer >= ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
