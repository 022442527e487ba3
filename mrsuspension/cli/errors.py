"""How the command line reports what went wrong: refused input (exit 2,
one line naming the flag), a failed solver (exit 1, with what to try), a
bug (raised, traceback and all), and the library's argument names turned
into the command's flags."""

from __future__ import annotations

import contextlib
import os
import re
import sys
from pathlib import Path

from ..checks import BadInput

@contextlib.contextmanager
def as_flags(*names):
    """Library refusals in the command's words: an argument's name becomes
    its flag (``duration`` -> ``--duration``), so a message names only the
    command's own flags."""
    try:
        yield
    except (ValueError, MemoryError) as exc:
        text = flag_words(str(exc), names)
        if text == str(exc) or not is_refusal(exc):
            raise  # nothing to translate, or a bug: shown as raised
        if isinstance(exc, (BadInput, MemoryError)):
            try:
                new = type(exc)(text)
            except TypeError:  # an error type whose constructor takes more
                raise exc from None
        else:  # a refusal of a module that raises a plain ValueError yet
            new = BadInput(text)
        raise new from None


#: Argument names that are plain words as well ("free fewer parameters",
#: "start elsewhere", "skip the first second"): a message names them as
#: arguments by writing ``name=`` (or ``name = value``), or by opening a
#: clause with ``name:`` or ``name must``, and only there do they become flags.
KEYWORD_ONLY = frozenset({"start", "starts", "fix", "free", "skip", "split", "bounds"})

#: ``fit``'s arguments that are flags of ``mrsuspension identify`` (``starts``
#: is ``--starts``, also spelt ``--multistart``).
FIT_FLAGS = ("start", "starts", "fix", "free", "max_step", "max_iter", "skip", "split", "seed", "workers",
             "scheduler")


def flag_words(text: str, names) -> str:
    """``text`` with the library's argument ``names`` written as the
    command's flags (``max_step`` -> ``--max-step``, ``max_step = 1e-06 s``
    -> ``--max-step 1e-06 s``, ``(start=)`` -> ``(--start)``); the names of
    :data:`KEYWORD_ONLY` only where written as arguments."""
    text = re.sub(r"\bintegration='(\w+)'", r"--integration \1", text)
    text = text.replace("QuarterCar(..., tyre='unilateral')", "--tyre unilateral")
    if "dt" in names:  # simulate: its signals are kept only for --json or an .npz --signals
        text = text.replace("keep only the metrics (signals=False)", "keep only the metrics (no --json)")
    if "split" in names:  # Dataset.split(fraction) is identify's --split FRACTION
        text = re.sub(r"(?<![-\w'\"./])split\(([^()\s]+)\)", r"--split \1", text)
    for name in names:
        text = _as_flag(text, name)
    return text


def _as_flag(text: str, name: str) -> str:
    flag = "--" + name.replace("_", "-")
    if name in KEYWORD_ONLY:
        word = rf"(?<![-\w'\"./]){re.escape(name)}"
        # name= with a value after it (k0=800) or none (start=), name = value
        text = re.sub(rf"{word}(?: = |=)(?=[^\s),;\]])", flag + " ", text)
        text = re.sub(rf"{word}=", flag, text)
        # a clause about the argument: "fix: ...", "starts must be ..."
        return re.sub(rf"(?:(?<=^)|(?<=: )){re.escape(name)}(?=: | must\b)", flag, text)
    return re.sub(rf"(?<![-\w'\"./])(?<![Dd]ask ){re.escape(name)}(?![\w'\"(\[])( = |=)?",
                  lambda m: flag + (" " if m.group(1) else ""), text)


def is_refusal(exc: BaseException) -> bool:
    """Whether ``exc`` is a refusal of bad input (exit 2) rather than a bug.

    Refusals are the validation layer's own types (:class:`~mrsuspension.checks.BadInput`,
    ``ParameterError``, the output-path errors, ``MemoryError`` from an
    estimate, a missing or existing file), or a ``ValueError``/``TypeError``
    raised by a ``raise`` statement of a module that does not raise
    ``BadInput`` for all its refusals yet. One raised inside numpy, CasADi or
    Python itself, by an operation of ours on a wrong value, or by a module
    of :data:`VALIDATING` (whose refusals are all ``BadInput``), is a bug.
    """
    import linecache

    from ..checks import BadInput
    from ..model.parameters import ParameterError
    if isinstance(exc, (BadInput, ParameterError, FileExistsError, FileNotFoundError, MemoryError)):
        return True
    if not isinstance(exc, (ValueError, TypeError)):
        return False
    tb = exc.__traceback__
    if tb is None:
        return True  # raised without a traceback: by our own code, re-raised
    while tb.tb_next is not None:
        tb = tb.tb_next
    filename = tb.tb_frame.f_code.co_filename
    package = Path(__file__).resolve().parent.parent  # mrsuspension/
    try:
        where = Path(filename).resolve().relative_to(package).as_posix()
    except (OSError, ValueError):  # outside the package
        return False
    if where in VALIDATING or where.startswith("cli/"):
        return False
    return linecache.getline(filename, tb.tb_lineno).lstrip().startswith("raise")


#: Modules (under ``mrsuspension/``; the command line's own too) whose every
#: refusal of input is a ``BadInput``: any other ValueError or TypeError
#: from them is a bug.
VALIDATING = frozenset({"checks.py", "fileio.py", "model/presets.py", "identify/data.py",
                        "identify/fitting.py", "identify/validation.py"})


def failed(cmd: str, exc: Exception, failures: tuple, refusals: tuple) -> int:
    """Exit status 1 for a run that failed (``failures``, or writing after
    the checks) and 2 for refused input, each with its one-line message;
    any other exception is a bug and is raised again, traceback and all."""
    if isinstance(exc, failures):
        print(f"mrsuspension {cmd}: error: {solver_advice(cmd, str(exc))}", file=sys.stderr)
        return 1
    if isinstance(exc, refusals + (FileExistsError, FileNotFoundError, ValueError, TypeError, MemoryError)):
        if not is_refusal(exc):
            raise exc  # a bug, shown as one: not every ValueError is the user's
        print(f"mrsuspension {cmd}: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, BrokenPipeError):
        # the reader of the printout went away (| head): as a Unix tool ends
        # on SIGPIPE, quietly; stdout is pointed at /dev/null so that Python's
        # own flush at exit does not complain again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    if isinstance(exc, OSError):  # writing failed after the checks (disk full, a folder removed...)
        print(f"mrsuspension {cmd}: error: could not write the outputs, none was written: {exc}", file=sys.stderr)
        return 1
    raise exc


#: the solver settings a failure's advice may name, and the commands that have them as flags
SOLVER_SETTINGS = {"rtol": ("simulate",), "atol": ("simulate",), "max_steps": (), "max_step": ("identify",),
                   "max_iter": ("identify",), "start": ("identify",), "starts": ("identify",),
                   "fix": ("identify",), "free": ("identify",), "bounds": ()}


def solver_advice(cmd: str, text: str) -> str:
    """A solver failure's message for this command's user: the settings it
    advises that are flags of ``cmd`` named as flags, the others said to be
    arguments of the library call (the integrator's advice speaks the
    library's names; ``compare`` has no ``--rtol``)."""
    text = text.replace("rtol/atol", "rtol and atol")
    named = [k for k in SOLVER_SETTINGS if _as_flag(text, k) != text]
    flags = [k for k in named if cmd in SOLVER_SETTINGS[k]]
    text = flag_words(text, flags)
    others = [k for k in named if k not in flags]
    if others:
        what = "an argument" if len(others) == 1 else "arguments"
        text += (f" ({', '.join(others)}: {what} of the library call, mrsuspension's Python functions; "
                 f"this command has no such flag)")
    return text


#: Library argument names in each command's warnings that are its flags.
WARNING_FLAGS = {"simulate": ("dt",), "identify": FIT_FLAGS, "predict": ("skip",)}


def show_warnings(caught, cmd: str = "") -> None:
    """Each warning once; one that recurs for several runs (the same message
    with another damper's name) once, naming every run it is about. The
    library's argument names become the command's flags."""
    groups: dict = {}
    for w in caught:
        text = flag_words(str(w.message), WARNING_FLAGS.get(cmd, ()))
        labels = re.findall(r"damper '[^']*'", text)
        key = re.sub(r"damper '[^']*'", "damper ...", text)
        entry = groups.setdefault(key, (text, []))
        for lab in labels:
            if lab not in entry[1]:
                entry[1].append(lab)
    for key, (text, labels) in groups.items():
        if len(labels) > 1:
            first = re.search(r"damper '[^']*'", text).group(0)
            text = text.replace(first, " and ".join(labels), 1)
        print(f"warning: {text}", file=sys.stderr)


def interrupt_in(exc: BaseException) -> bool:
    # Ctrl-C landing in a C extension can surface as another error caused by it
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False
