"""Ipopt's options, checked before work: the one check that identification
(:func:`~mrsuspension.identify.fitting.fit`) and tuning
(:func:`~mrsuspension.control.tuning.tune`) share, so a misspelt option is
refused in the same words by both before any data is read or any run made.
An edge module: it imports nothing of the library but its checks."""

from __future__ import annotations

import contextlib
import os
import sys

import casadi as ca

from .checks import BadInput, BadType

__all__ = ["check_ipopt_options", "quiet_stdout"]


def check_ipopt_options(options) -> dict:
    """``options`` checked: a dict of Ipopt option names to numbers or
    strings that Ipopt accepts, tried on ``min x^2`` (a few milliseconds)
    so that a misspelt name is refused before the fit, not reported by
    Ipopt as ``Invalid_Option`` after the data are loaded."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise BadType(f"ipopt_options must be a dict {{name: value}} of Ipopt options, got {options!r}")
    for k, v in options.items():
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise BadType(f"ipopt_options: {k!r} = {v!r}: each option must be a name (str) with a number or a "
                          f"string value")
    x = ca.SX.sym("x")
    why, status = "", None
    with quiet_stdout():  # Ipopt prints its complaint from C++, on file descriptor 1
        try:
            probe = ca.nlpsol("probe", "ipopt", {"x": x, "f": x ** 2},
                              {"ipopt": {"print_level": 0, "sb": "yes", **options}, "print_time": False,
                               "error_on_fail": False})
            probe(x0=1.0)
            status = probe.stats()["return_status"]
        except RuntimeError as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            why = lines[-1].split(": ", 1)[-1] if lines else ""
    if why or status == "Invalid_Option":
        raise BadInput(f"ipopt_options {options!r}: Ipopt refuses them ({why or 'an invalid option'}); each must "
                       f"be an option of Ipopt's reference with a value of its kind and range")
    return dict(options)


@contextlib.contextmanager
def quiet_stdout():
    """File descriptor 1 sent to /dev/null for the block (C++ prints included)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
