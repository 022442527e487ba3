"""The command line's argument types, output checks and progress counter,
shared by its commands: every value is read in its SI unit and refused by
argparse with the unit it expects."""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path

from .. import interrupt
from ..checks import BadInput

FIGURE_FORMATS = (".png", ".pdf", ".svg")


def number(unit, positive=False):
    """argparse type: a finite number (positive if asked), named with its unit."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {unit}, got {text!r}") from None
        if not math.isfinite(v) or (positive and v <= 0):
            kind = "a positive" if positive else "a finite"
            raise argparse.ArgumentTypeError(f"expected {kind} number in {unit}, got {text!r}")
        return v
    return parse


def positive(unit):
    return number(unit, positive=True)


def finite(unit):
    return number(unit)


def nonnegative(unit):
    finite = number(unit)

    def parse(text):
        v = finite(text)
        if v < 0:
            raise argparse.ArgumentTypeError(f"expected a number >= 0 in {unit}, got {text!r}")
        return v
    return parse


def seed(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return v


def count(minimum):
    """argparse type: an integer (checked against ``minimum`` by the command,
    which names its flag in the message)."""
    def parse(text):
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
    return parse


def fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: give a fraction between 0 and 1 (0.7: fit the first 70 %)")
    return value


def names(text: str) -> list:
    """One ``--fix``/``--free`` value: names (or NAME=VALUE) separated by commas."""
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"{text!r}: give NAME or NAME=VALUE, several separated by commas")
    return items


def flat(groups) -> list | None:
    return None if groups is None else [k for g in groups for k in g]


class Parser(argparse.ArgumentParser):
    """argparse that reads ``--command -1e3`` and ``--command -inf`` as values:
    its own test for a negative number knows no exponent and no inf, and would
    take them for flags."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-inf(inity)?$",
                                                   re.IGNORECASE)


def figure_outputs(args, stem) -> dict:
    """Check every output path before any work: writable, suffix, no clobbering, no clashes."""
    from ..fileio import TABLE_SUFFIXES, check_outputs, free_path

    paths = {"--json": args.json, "--signals": getattr(args, "signals", None)}
    suffixes = {"--signals": TABLE_SUFFIXES, "--plot": FIGURE_FORMATS}
    if not args.no_plot:
        paths["--plot"] = args.plot if args.plot is not None else free_path(stem, ".png")
    for flag in ("--json", "--signals", "--plot"):
        if paths.get(flag) == "":
            raise BadInput(f"{flag}: give a file path (an empty path names no file)")
    if not args.no_plot and args.plot is not None and Path(args.plot).suffix.lower() not in FIGURE_FORMATS:
        raise BadInput(f"--plot {args.plot}: the figure format comes from the suffix, "
                         f"one of {', '.join(FIGURE_FORMATS)}")
    return check_outputs(paths, args.overwrite, suffixes=suffixes)


def counter(what: str, stream=None):
    """A progress callback ``(done, total[, detail])`` for a command's runs.

    On a terminal, a bar with the count, the rate and the time left, drawn
    by rich when it is installed (``pip install 'mrsuspension[cli]'``), else
    a count redrawn in place; in a log (not a terminal), one line with the
    time at the end. It stops the command first if a signal came.
    """
    stream = sys.stderr if stream is None else stream
    started = time.perf_counter()
    live = stream.isatty()
    bar = _rich_bar(what, stream) if live else None

    def progress(done, total, detail=None):
        interrupt.check()
        if bar is not None:
            bar(done, total, detail)
        elif live:
            more = f" ({detail})\x1b[K" if detail else ""
            print(f"\r{done}/{total} {what}{more}", end="" if done < total else "\n", file=stream, flush=True)
        elif done == total:
            print(f"{total} {what} in {time.perf_counter() - started:.1f} s", file=stream, flush=True)
    return progress


def _rich_bar(what: str, stream):
    """rich's progress bar as a ``(done, total, detail)`` callback, or None
    without rich (an optional dependency: the library does not need it)."""
    try:
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)
    except ImportError:
        return None
    state = {"bar": None, "task": None}

    def update(done, total, detail):
        if state["bar"] is None:
            state["bar"] = Progress(TextColumn(f"{what} {{task.description}}"), BarColumn(), MofNCompleteColumn(),
                                    TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                                    console=Console(file=stream), transient=False)
            state["bar"].start()
            state["task"] = state["bar"].add_task("", total=total)
        state["bar"].update(state["task"], completed=done, total=total, description=detail or "")
        if done >= total:
            state["bar"].stop()
    return update
