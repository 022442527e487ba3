"""``python -m mrsuspension`` and the ``mrsuspension`` command.

Ctrl-C and SIGTERM are caught from the first line the package runs, with
nothing but :mod:`signal` imported: the command's own imports (numpy,
CasADi, matplotlib) take from 0.3 s to over a second on a loaded machine,
and a signal during them would otherwise end in a traceback, or be lost
where a C extension swallows the KeyboardInterrupt it raised. Here it is
only recorded; the command ends with its status as soon as its handlers
are in place (:func:`mrsuspension.cli.main`).
"""

import signal
import sys

#: Signals that came before the command's own handlers (their numbers).
_EARLY: list = []


def _record(signum, frame):
    _EARLY.append(signum)


def run() -> int:
    """Entry point of the ``mrsuspension`` command."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, _record)
        except ValueError:  # not the main thread: nothing to catch here
            break
    from .cli import main
    return main(early=_EARLY)


if __name__ == "__main__":
    sys.exit(run())
