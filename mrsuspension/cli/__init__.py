"""Command line: ``mrsuspension simulate | loops | compare | controllers | thesis |
identify | predict | presets | export | tune``.

A thin shell over the library: it parses, calls the same functions a
notebook would, prints, and writes files. Every argument and every output
path is checked before any simulation starts; output files are written all
or none (:func:`mrsuspension.fileio.outputs`), never over a user's file
unless ``--overwrite`` is given. Bad input ends with exit status 2 and one
line naming it, a solver failure with status 1, Ctrl-C with status 130 and
SIGTERM with 143, nothing written.

One module per command (:mod:`~mrsuspension.cli.simulate`, ``loops``,
``compare``, ``thesis``, ``identify``, ``presets``, ``tune``, ``export``),
each with ``add_parser(sub)`` and its ``run(args)``; this module is the
shell around them: the parser, signals, and how errors end a command
(:mod:`~mrsuspension.cli.errors`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings

from .. import __version__, interrupt
from . import compare, export, identify, loops, presets, simulate, thesis, tune
from .errors import failed, interrupt_in, show_warnings
from .flags import Parser

__all__ = ["main", "COMMANDS"]

#: Each command's run, by name (its module parses it).
COMMANDS = {"simulate": simulate.run, "loops": loops.run, "compare": compare.run,
            "controllers": compare.run_controllers, "thesis": thesis.run, "identify": identify.run,
            "predict": identify.run_predict, "presets": presets.run, "export": export.run, "tune": tune.run}


def parser() -> argparse.ArgumentParser:
    """The ``mrsuspension`` argument parser, every command's flags in it."""
    ap = Parser(prog="mrsuspension", description=(
        "Semi-active suspensions with MR dampers. All values are SI: metres, seconds, "
        "metres per second, and the damper's own command unit (V or A)."))
    ap.add_argument("--version", action="version", version=f"mrsuspension {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for module in (simulate, loops, compare, identify, thesis, presets, export, tune):
        module.add_parser(sub)
    return ap


def main(argv=None, *, early=None) -> int:
    """Entry point of the ``mrsuspension`` command (``argv``: its words,
    by default the process's). ``early``: a list the caller's own signal
    handler appended signal numbers to until this one took over
    (:func:`mrsuspension.__main__.run`); one there ends the command at once."""
    interrupt.SIGNALLED["signal"] = None
    # the handlers first: the parser and the imports below take a second or
    # more on a loaded machine, and a Ctrl-C in them must end as any other
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:  # only where this is the main thread (not in a notebook's worker)
            previous[sig] = signal.signal(sig, _on_signal)
        except ValueError:
            break
    hook = sys.unraisablehook
    sys.unraisablehook = lambda info: _unraisable(info, hook)
    try:
        if early:
            interrupt.SIGNALLED["signal"] = early[0]
            return _interrupted(_command_word(argv))
        return _run(argv)
    finally:
        # the signal is spent once the command has ended by it: left recorded,
        # it would stop the next library call of the same process (a notebook,
        # a test runner's worker) at its first check
        interrupt.SIGNALLED["signal"] = None
        sys.unraisablehook = hook
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _unraisable(info, hook) -> None:
    # A signal that lands in a finaliser (a weakref callback, a __del__)
    # raises there, where Python can only print the exception and go on.
    # The flag _on_signal set still ends the run at its next check, so the
    # interrupt is not lost: only the noise is dropped. Anything else is
    # shown as Python shows it.
    if interrupt.SIGNALLED["signal"] is not None and isinstance(info.exc_value, KeyboardInterrupt):
        return
    hook(info)


def _run(argv) -> int:
    args = None
    try:
        args = parser().parse_args(argv)
        interrupt.check()
        from ..identify.fitting import FitError
        from ..simulation.stepper import SimulationError
        from ..model.parameters import ParameterError
        interrupt.check()
    except KeyboardInterrupt:
        return _interrupted(args.cmd if args is not None else _command_word(argv))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            return COMMANDS[args.cmd](args)
        except KeyboardInterrupt:
            return _interrupted(args.cmd)
        except Exception as exc:
            # after a signal, whatever error follows is the interrupt: CasADi
            # turns a KeyboardInterrupt inside a call into its own error
            # ("Wrong number or type of arguments") or a failed solve
            if interrupt.SIGNALLED["signal"] is not None or interrupt_in(exc):
                return _interrupted(args.cmd)
            return failed(args.cmd, exc, (SimulationError, FitError), (ParameterError,))
        finally:
            show_warnings([w for w in caught if issubclass(w.category, Warning)], args.cmd)


def _on_signal(signum, frame):
    # Recorded as well as raised: a C extension that runs the handler (CasADi
    # checks for Ctrl-C inside the solver) can swallow the exception, and
    # then the flag still stops the run at the next chunk (interrupt.check)
    interrupt.SIGNALLED["signal"] = signum
    if not _in_code_from_text(frame):
        raise KeyboardInterrupt


def _in_code_from_text(frame) -> bool:
    """Whether ``frame`` runs, below :func:`main`, inside code that ``exec``
    or ``eval`` compiled from text (an import doing ``exec("from numpy
    import *")``, dataclasses and namedtuples being made).

    CPython's ``python -m`` remembers a KeyboardInterrupt that leaves such
    code, even when it is caught afterwards, and then ends the process by
    SIGINT (status -2) instead of the status ``main`` returns: so there the
    signal is only recorded, and the run stops at its next check
    (:func:`interrupt.check`, at every chunk, run, iteration and before
    any file is placed).
    """
    found = False
    while frame is not None:
        if frame.f_code is main.__code__:
            return found
        found = found or frame.f_code.co_filename == "<string>"
        frame = frame.f_back
    return False  # not below main: raise as usual


def _interrupted(cmd: str) -> int:
    """The message and exit status of a run ended by a signal (128 + its number)."""
    prog = f"mrsuspension {cmd}".rstrip()
    if interrupt.SIGNALLED["signal"] == signal.SIGTERM:
        print(f"{prog}: terminated; no file written", file=sys.stderr)
        return 143
    print(f"{prog}: interrupted; no file written", file=sys.stderr)
    return 130


def _command_word(argv) -> str:
    """The command's name in ``argv`` (before it is parsed), for a message."""
    words = sys.argv[1:] if argv is None else list(argv)
    return next((w for w in words if not w.startswith("-")), "")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
