"""Ctrl-C and SIGTERM in long runs: which signal stopped the run, and the check.

The command line's handler (:func:`mrsuspension.cli.main`) records the
signal here as well as raising ``KeyboardInterrupt``: a C extension that
runs the handler (CasADi checks for Ctrl-C inside its solvers) can swallow
the exception, and a worker process of a sweep or a front may be between
two of its own checks. Long loops call :func:`check` at every chunk, run,
iteration and evaluation, and before any file is placed, so the recorded
signal ends the run there. An edge module: it imports nothing of the
library, and the library's layers may all use it.
"""

#: The signal that stopped the run (its number: SIGINT or SIGTERM), or None.
SIGNALLED = {"signal": None}


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a signal was recorded."""
    if SIGNALLED["signal"] is not None:
        raise KeyboardInterrupt
