"""Measured damper tests: read, check and make the data a fit runs on.

A :class:`Dataset` is one test of a damper on a rig: time ``t`` [s], piston
displacement ``x`` [m] (extension positive), its velocity ``v`` [m/s], the
measured force ``force`` [N] (positive resisting extension, so a dashpot is
``F = c v``), and the command, one value per sample, in the unit the damper
model declares: volts (``'V'``) or amperes (``'A'``), or ``''`` for a damper
that takes no command. Arrays are in SI, read-only, and the times are kept
as given: tests come at different steps (1 ms, 5 ms, ...) and some are not
uniform (:attr:`Dataset.uniform` says which).

Formats
-------
CSV (:func:`read_csv`, written by :meth:`Dataset.to_csv`)
    One header row naming each column and its unit as ``name [unit]``, then
    one row of comma-separated numbers per sample, e.g.::

        t [s],x [mm],v [mm/s],force [N],command [A]
        0,0,62.8,12.5,0.25

    Columns (any order): ``t``, ``x`` and ``force`` are required; ``v`` is
    optional (derived from ``x`` when absent); ``command`` is optional when a
    constant command is passed to :func:`read_csv`. A bare ``command`` cell
    (no unit) is a dimensionless command, that of a damper without one.
    Units (:data:`UNITS`): time s; displacement m, mm, cm; velocity m/s,
    mm/s, cm/s; force N, kN; command V, A. Values are converted to SI on
    reading. Blank lines are skipped.
Measured sine tests (:func:`read_sine_test`)
    The headerless format of ``identification/data/mr-damper-sine-tests/``:
    four whitespace-separated columns t [s], x [mm], v [mm/s], force [N];
    the file name gives the test, ``{amplitude}mm{frequency}Hz{current}A``
    with ``x`` for the decimal point (``10mm1Hz0x25A.txt``: 10 mm, 1 Hz,
    0.25 A).

:func:`read` picks the format from the first line (a header row: CSV).

Checks
------
Bad data is refused before any fitting starts, with a :class:`DatasetError`
whose message starts with the file (or the dataset's name) and says what is
wrong and what is expected: NaN or infinite values, time that does not
strictly increase (duplicated or going back), columns of unequal length, a
unit outside :data:`UNITS`, a constant force channel, a missing column. The
readers and the :class:`Dataset` constructor run these; :func:`check` adds
what needs a model: enough samples for its parameters, and the command's
unit. Numbers that are possible but cannot be true of a damper test are
warned about (:class:`DataWarning`, naming the file): a ``v`` column that
is not dx/dt of ``x`` (with the factor between them: 1000 is ``x`` stored in
m but labelled mm), and speeds, strokes, stroke frequencies or sample steps
no rig test has (:data:`MAX_TEST_SPEED` and the others, with their reasons).

A file is parsed as it is read: reading holds about 2.4 times the float64
values (40 bytes a row of five columns), and a file whose values would not
fit the memory is refused before parsing, with the estimate.

Parts of a test: :meth:`Dataset.window` (by time), :meth:`Dataset.split`
(the first part and the rest, to fit one and predict the other),
:meth:`Dataset.steady_window` (a sine test without its amplitude ramps;
:attr:`Dataset.steady` gives its times).

Synthetic tests, simulated from a damper model, are made by
:mod:`mrsuspension.identify.synthetic`: reading data needs no simulation.

Examples
--------
>>> tests = sine_tests()                                    # doctest: +SKIP
>>> [d.summary() for d in tests]                            # doctest: +SKIP
>>> first, rest = tests[0].split(0.75)                      # doctest: +SKIP
>>> tests[0].steady                                         # doctest: +SKIP
(0.634, 3.421)
"""

from __future__ import annotations

import csv
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..checks import BadInput, BadType, finite_number, is_number, positive_integer

__all__ = ["DatasetError", "DataWarning", "Dataset", "UNITS", "COMMAND_UNITS", "MIN_SAMPLES", "STEADY_TOLERANCE",
           "read", "read_csv", "read_sine_test", "check", "sine_tests", "sine_tests_folder", "as_datasets",
           "SINE_FOLDER", "as_damper"]

#: Units each CSV column may be given in, and the factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "t": {"s": 1.0},
    "x": {"m": 1.0, "mm": 1e-3, "cm": 1e-2},
    "v": {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2},
    "force": {"N": 1.0, "kN": 1e3},
    "command": {"V": 1.0, "A": 1.0},
}

#: Units of a dataset's command: volts, amperes, or none (a damper without a command).
COMMAND_UNITS = ("V", "A", "")

#: Samples :func:`check` asks for when the caller does not say.
MIN_SAMPLES = 10



#: How far a stroke reversal may lie from the steady peak (or trough), as
#: a share of the steady amplitude, for :attr:`Dataset.steady`.
STEADY_TOLERANCE = 0.01

#: The reversals whose median is the steady peak (trough): those within this
#: share of the half range of the outermost peak (trough).
STEADY_LEVEL = 0.05

#: Fewest consecutive steady reversals (peak, trough, peak: one cycle) a
#: steady part needs.
STEADY_REVERSALS = 3

#: Relative tolerance on the steps for a dataset to count as uniform.
UNIFORM_RTOL = 1e-9

#: Plausible ranges of a measured damper test; outside them a reader warns
#: (:class:`DataWarning`) that a column's unit is likely not the header's.
#: Peak piston speed [m/s]: rig tests of MR dampers run below about 2 m/s
#: (automotive dampers to 1.5 m/s, Spencer's tests at 0.2 m/s); no damper
#: or rig reaches 10 m/s, and x in mm labelled m makes a 1 m/s test 1000.
MAX_TEST_SPEED = 10.0
#: Peak-to-peak stroke [m]: damper strokes are under 0.5 m.
MAX_TEST_STROKE = 1.0
#: Stroke frequency [Hz]: servo-hydraulic damper rigs reach 50-100 Hz, and
#: MR damper tests run at 0.1-20 Hz; t in ms labelled s makes 1 Hz 1 mHz and
#: t in ns labelled s makes it 1 GHz.
MAX_TEST_FREQUENCY = 100.0
#: Sample step [s]: rig data acquisition samples at 100 kHz or less, and a
#: force loop needs tens of samples a cycle at the 0.1 Hz or more tests
#: run at: a step outside 1 us to 0.1 s is a time unit other than s.
TEST_STEP_RANGE = (1e-6, 0.1)
#: Given v against dx/dt of x: a ratio outside this range (a unit error is
#: a factor of 10, 100 or 1000) is warned about, when the two agree in shape
#: (correlation of at least :data:`VELOCITY_CORRELATION`); a filtered or
#: lagging velocity channel is within it.
VELOCITY_RATIO = (0.5, 2.0)
VELOCITY_CORRELATION = 0.5


class DataWarning(UserWarning):
    """A measured test whose numbers are possible but implausible: a unit
    that is likely not the one its header (or format) says."""


#: What the CSV columns hold, for messages.
_QUANTITIES = {"t": "time", "x": "piston displacement", "v": "piston velocity", "force": "force",
               "command": "command"}
_REQUIRED = ("t", "x", "force")
_EXAMPLE_HEADER = "t [s],x [mm],v [mm/s],force [N],command [A]"
_UNIT_LIST = "s; m, mm, cm; m/s, mm/s, cm/s; N, kN; V, A"

#: ``10mm1Hz0x25A``: amplitude [mm], frequency [Hz], current [A], ``x`` for the decimal point.
_SINE_NAME = re.compile(r"^(?P<a>\d+(?:x\d+)?)mm(?P<f>\d+(?:x\d+)?)Hz(?P<i>\d+(?:x\d+)?)A$")
_SINE_PATTERN = ("{amplitude}mm{frequency}Hz{current}A.txt with x for the decimal point, "
                 "e.g. 10mm1Hz0x25A.txt (10 mm, 1 Hz, 0.25 A)")
_SINE_COLUMNS = ("t", "x", "v", "force")
_SINE_UNITS = ("s", "mm", "mm/s", "N")

#: Where the shipped sine tests are, relative to the repository.
#: Where the shipped sine tests live in a clone of the repository.
SINE_FOLDER = Path("identification") / "data" / "mr-damper-sine-tests"

_HEADER_CELL = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*(?:\[\s*(?P<unit>[^\[\]]*?)\s*\])?\s*$")


class DatasetError(BadInput):
    """Data that cannot be used: a bad file, a bad column, too few samples.

    The message starts with the file (or the dataset's name), then says the
    problem and the form expected. A :class:`~mrsuspension.checks.BadInput`,
    so a ``ValueError``.
    """


# --------------------------------------------------------------------------
# the dataset


def _where(name: str, source: str) -> str:
    """How messages name a dataset: its file, with its name when that differs."""
    if not source or source == name:
        return name or "dataset"
    if Path(source).stem == name:
        return source
    return f"{source} ({name})"


def _array(where: str, what: str, values) -> np.ndarray:
    """``values`` as a read-only 1-D float64 array (a view when it already is one)."""
    if isinstance(values, (str, bytes)):
        raise DatasetError(f"{where}: {what} must be a 1-D array of numbers, got a string")
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise DatasetError(f"{where}: {what} must be a 1-D array of numbers, "
                           f"got {type(values).__name__}") from None
    if a.ndim != 1:
        raise DatasetError(f"{where}: {what} must be a 1-D array (one value per sample), got shape {a.shape}")
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


def _at(i: int, lines, t) -> str:
    """Where sample ``i`` is: its file line when known, else its index; and its time."""
    here = f"line {int(lines[i])}" if lines is not None else f"sample {i}"
    if t is not None and i < len(t) and math.isfinite(t[i]):
        here += f" (t = {t[i]:.9g} s)"
    return here


def _check_data(where: str, columns: dict[str, np.ndarray], lines=None) -> None:
    """The checks that need no model; ``columns`` maps t, x, v, force, command to arrays.

    ``lines`` (optional) gives each sample's line in the file, for messages.
    """
    lengths = {k: len(a) for k, a in columns.items()}
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{k} {n}" for k, n in lengths.items())
        raise DatasetError(f"{where}: columns of unequal length ({shown} values); every column needs one "
                           f"value per sample")
    n = lengths["t"]
    if n < 2:
        raise DatasetError(f"{where}: {n} sample{'s' if n != 1 else ''}; a test needs at least 2 "
                           f"(and a fit a few per parameter)")
    t = columns["t"]
    for k, a in columns.items():
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            kind = "NaN" if math.isnan(a[i]) else ("+inf" if a[i] > 0 else "-inf")
            more = int(bad.sum()) - 1
            extra = f" and {more} more sample{'s' if more != 1 else ''}" if more else ""
            raise DatasetError(f"{where}: {k} ({_QUANTITIES[k]}) is {kind} at {_at(i, lines, t if k != 't' else None)}"
                               f"{extra}; every value must be a finite number (remove those rows or fill the gap)")
    d = np.diff(t)
    bad = d <= 0
    if bad.any():
        i = int(np.argmax(bad))
        if d[i] == 0:
            raise DatasetError(f"{where}: time is duplicated at {_at(i, lines, None)} and {_at(i + 1, lines, None)} "
                               f"(t = {t[i]:.9g} s twice); times must strictly increase: drop the repeated row")
        raise DatasetError(f"{where}: time decreases at {_at(i + 1, lines, None)}: t = {t[i + 1]:.9g} s after "
                           f"{t[i]:.9g} s; times must strictly increase (sort the rows, or split the file "
                           f"into one test each)")
    f = columns["force"]
    if f.max() == f.min():
        raise DatasetError(f"{where}: force is constant ({f[0]:g} N in all {n} samples): a force channel that "
                           f"does not change carries nothing to fit; check that the column is the load cell's")


@dataclass(frozen=True, eq=False, repr=False)
class Dataset:
    """One damper test: stroke, force and command over time, in SI.

    Parameters
    ----------
    name : str
        Short name (a file's stem, ``'10mm1Hz0x25A'``).
    t : array_like
        Time [s], strictly increasing; kept as given (not resampled).
    x : array_like
        Piston displacement [m], extension positive.
    v : array_like
        Piston velocity [m/s].
    force : array_like
        Measured force [N], positive resisting extension.
    command : array_like or float
        Command, one value per sample (a number is repeated), in
        ``command_unit``.
    command_unit : {'A', 'V', ''}
        Amperes, volts, or ``''`` for a damper that takes no command.
    source : str
        The file read, or a description of synthetic data.
    provenance : dict
        Free-form facts about the test: the nominal amplitude, frequency and
        current of a sine-test file name, the damper, its parameter values
        and the seed of synthetic data, the units of a CSV file, ...

    The arrays are stored as read-only float64 arrays (views of what was
    given when that already is one). The constructor runs the data checks
    (equal lengths, at least 2 samples, finite values, strictly increasing
    time, a force that changes) and raises :class:`DatasetError`.
    """

    name: str
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    force: np.ndarray
    command: np.ndarray
    command_unit: str
    source: str = ""
    provenance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise DatasetError(f"dataset name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.source, str):
            raise DatasetError(f"{self.name}: source must be a string (a file path or a description), "
                               f"got {type(self.source).__name__}")
        where = _where(self.name, self.source)
        if self.command_unit not in COMMAND_UNITS:
            raise DatasetError(f"{where}: command_unit must be 'V' (volts), 'A' (amperes) or '' (no command), "
                               f"got {self.command_unit!r}")
        if not isinstance(self.provenance, dict):
            raise DatasetError(f"{where}: provenance must be a dict, got {type(self.provenance).__name__}")
        cols = {k: _array(where, k, getattr(self, k)) for k in ("t", "x", "v", "force")}
        command = self.command
        if is_number(command) or (isinstance(command, np.ndarray) and command.ndim == 0):
            c = float(command)
            command = np.full(len(cols["t"]), c)
        cols["command"] = _array(where, "command", command)
        _check_data(where, cols)
        for k, a in cols.items():
            object.__setattr__(self, k, a)
        object.__setattr__(self, "provenance", dict(self.provenance))

    # -- size and sampling ----------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def steps(self) -> np.ndarray:
        """Sampling steps ``np.diff(t)`` [s]."""
        return np.diff(self.t)

    @property
    def step(self) -> float:
        """Median sampling step [s] (the step, for a uniform test)."""
        return float(np.median(self.steps))

    @property
    def uniform(self) -> bool:
        """Whether every step equals the mean step to :data:`UNIFORM_RTOL` (relative)."""
        s = self.steps
        mean = float(np.mean(s))
        return bool(np.all(np.abs(s - mean) <= UNIFORM_RTOL * mean))

    @property
    def where(self) -> str:
        """How messages name this dataset: its file, with its name when that differs."""
        return _where(self.name, self.source)

    @property
    def constant_command(self) -> float | None:
        """The command when it is the same in every sample, else ``None``."""
        c = self.command
        return float(c[0]) if c.max() == c.min() else None

    # -- the stroke -------------------------------------------------------------
    @cached_property
    def _cycles(self) -> tuple[np.ndarray, np.ndarray]:
        return _stroke_cycles(self.t, self.x)

    @property
    def frequency(self) -> float:
        """Stroke frequency [Hz], estimated from the displacement.

        One over the median period, a period being the time from a crossing
        of ``x`` through its median to the next but one (upward to upward,
        downward to downward), a crossing counted only when ``x`` goes from
        a tenth of its half range below the median to as much above, or back
        (so noise and the smallest ramp-in cycles do not count). ``nan`` with
        fewer than three such crossings (about a cycle or less).
        """
        periods, _ = self._cycles
        if len(periods) == 0:
            return math.nan
        return float(1.0 / np.median(periods))

    @property
    def amplitude(self) -> float:
        """Stroke amplitude [m], estimated from the displacement.

        The median, over the periods (see :attr:`frequency`), of half the
        peak-to-peak displacement in each; so the ramp at the start and end
        of a test does not lower it. Without a full period: half the
        peak-to-peak displacement.
        """
        _, amps = self._cycles
        if len(amps) == 0:
            return float(0.5 * (self.x.max() - self.x.min()))
        return float(np.median(amps))

    @cached_property
    def steady(self) -> tuple[float, float] | None:
        """``(t0, t1)`` [s]: the steady part of a periodic stroke, between
        its amplitude ramps; ``None`` when there is none.

        Rig tests ramp the stroke amplitude up at the start and down at the
        end; the steady part runs from the first stroke reversal at the
        steady amplitude to the last, as :meth:`steady_window` finds it with
        the default ``tolerance`` :data:`STEADY_TOLERANCE` (1 %).

        On the ten shipped sine tests (measured; start, end, duration):

        ============  ======  =======  ======
        test          t0 [s]  t1 [s]   of [s]
        ============  ======  =======  ======
        5mm3Hz0A      0.634   3.421    4.031
        5mm3Hz0x25A   0.590   3.704    4.312
        5mm3Hz0x5A    0.695   3.644    4.256
        5mm3Hz0x75A   0.630   3.580    4.186
        5mm3Hz1A      0.588   3.703    4.307
        10mm1Hz0A     1.531   10.387   11.653
        10mm1Hz0x25A  1.131   9.986    11.250
        10mm1Hz0x5A   1.150   10.006   11.273
        10mm1Hz0x75A  1.505   10.361   11.503
        10mm1Hz1A     1.239   10.588   11.853
        ============  ======  =======  ======

        so 0.59-0.70 s (about two cycles) of ramp-up at 3 Hz and 1.13-1.53 s
        at 1 Hz; the ramp-down takes the last 0.60-0.61 s and 1.26-1.27 s,
        except in 10mm1Hz0x75A, which stops mid-ramp (1.14 s after its last
        steady reversal, at x = -0.76 mm where the others end within
        0.03 mm of x = 0).
        """
        return _steady(self.t, self.x, STEADY_TOLERANCE)

    def steady_window(self, tolerance: float = STEADY_TOLERANCE) -> "Dataset":
        """The steady part of a periodic stroke, without its amplitude ramps.

        The stroke reverses once per half cycle: the sample farthest from
        the median displacement between two crossings of it (crossings as
        :attr:`frequency` counts them). The steady peak is the median of the
        peaks within :data:`STEADY_LEVEL` (5 %) of the half range of the
        highest one (a ramp only lowers them, and this keeps the ramps out
        of the median), the steady trough likewise; a reversal is steady
        when it lies within ``tolerance`` times the steady amplitude (half
        the peak-to-trough) of them. The steady part is the longest
        run of consecutive steady reversals, from its first to its last
        (at least :data:`STEADY_REVERSALS`: one cycle), as a
        :meth:`window`; ``provenance['steady']`` records ``(t0, t1)`` and
        the tolerance.

        A window in time: a model simulated over it alone starts in
        mid-motion. To fit or score only the steady samples, simulate the
        whole test and leave the ramps out of the comparison.

        Parameters
        ----------
        tolerance : float
            Share of the steady amplitude, ``0 < tolerance < 1``.

        Raises
        ------
        DatasetError
            ``tolerance`` is not a number in ``(0, 1)``; the stroke has no
            steady part (not periodic, shorter than a cycle, or never
            holding its amplitude for a cycle).
        """
        if not is_number(tolerance) or not 0.0 < float(tolerance) < 1.0:
            raise DatasetError(f"{self.where}: steady_window: tolerance must be a number with 0 < tolerance < 1 "
                               f"(a share of the stroke amplitude), got {tolerance!r}")
        tolerance = float(tolerance)
        span = self.steady if tolerance == STEADY_TOLERANCE else _steady(self.t, self.x, tolerance)
        if span is None:
            raise DatasetError(f"{self.where}: no steady part: the stroke does not hold its amplitude (within "
                               f"{100 * tolerance:g} %) over {STEADY_REVERSALS} consecutive reversals; a steady "
                               f"window needs a periodic stroke of at least a cycle at constant amplitude")
        w = self.window(*span)
        w.provenance["steady"] = {"t0": span[0], "t1": span[1], "tolerance": tolerance}
        return w

    # -- derived datasets ---------------------------------------------------------
    def _derived(self, name: str, index, **facts) -> "Dataset":
        prov = dict(self.provenance)
        prov.update(facts)
        return Dataset(name, self.t[index], self.x[index], self.v[index], self.force[index],
                       self.command[index], self.command_unit, self.source, prov)

    def decimated(self, k: int) -> "Dataset":
        """Every ``k``-th sample, from the first (a 1 ms test as a 5 ms one).

        No anti-alias filter: the samples kept are the measured ones, noise
        and all. Views of this dataset's arrays, no copy.

        Raises
        ------
        DatasetError
            ``k`` is not a positive integer, or leaves fewer than 2 samples.
        """
        try:
            k = positive_integer("k", k, 1)
        except ValueError as exc:
            raise DatasetError(f"{self.where}: decimated: {exc}") from None
        m = -(-self.n // k)
        if m < 2:
            raise DatasetError(f"{self.where}: decimated({k}) keeps {m} of {self.n} samples; a test needs "
                               f"at least 2: use a smaller k")
        total = k * int(self.provenance.get("decimation", 1))
        return self._derived(f"{self.name}/{k}", slice(None, None, k), decimation=total)

    def window(self, t0: float, t1: float) -> "Dataset":
        """The samples with ``t0 <= t <= t1`` [s] (times kept as they are).

        Raises
        ------
        DatasetError
            ``t0``, ``t1`` are not finite numbers with ``t0 < t1``, or the
            window holds fewer than 2 samples or a constant force.
        """
        try:
            t0 = finite_number("t0", t0, "s")
            t1 = finite_number("t1", t1, "s")
        except ValueError as exc:
            raise DatasetError(f"{self.where}: window: {exc}") from None
        if not t0 < t1:
            raise DatasetError(f"{self.where}: window: give t0 < t1, got [{t0:g}, {t1:g}] s")
        i, j = np.searchsorted(self.t, t0, "left"), np.searchsorted(self.t, t1, "right")
        if j - i < 2:
            raise DatasetError(f"{self.where}: window [{t0:g}, {t1:g}] s holds {j - i} sample"
                               f"{'s' if j - i != 1 else ''}; the test spans [{self.t[0]:g}, {self.t[-1]:g}] s "
                               f"and a window needs at least 2 samples")
        return self._derived(f"{self.name}[{t0:g}-{t1:g} s]", slice(i, j), window=(t0, t1))

    def split(self, fraction: float = 0.5) -> tuple["Dataset", "Dataset"]:
        """The test cut in two in time: the first part and the rest.

        For validation on one long test (a random-excitation test, say):
        fit the first part, predict the rest. The cut is at ``t_s = t[0] +
        fraction * duration``: the first part holds the samples with
        ``t < t_s``, the rest those with ``t >= t_s``, so every sample is in
        exactly one part. Both are :meth:`window` s (times kept as they are;
        ``provenance['window']`` gives each part's first and last sample
        time, ``provenance['split']`` the fraction, the cut and the part).

        The rest starts in mid-motion: a hysteretic damper's state there is
        not its rest state, so do not simulate the rest from rest. Predict
        the whole test and score the rest's samples only, e.g.
        ``predict(fitted, test, skip=rest.t[0] - test.t[0])``
        (:func:`mrsuspension.identify.fitting.predict` simulates from the test's start
        and leaves the first ``skip`` seconds out of the score).

        Parameters
        ----------
        fraction : float
            Share of the duration in the first part, ``0 < fraction < 1``.

        Returns
        -------
        first, rest : Dataset

        Raises
        ------
        DatasetError
            ``fraction`` is not a number in ``(0, 1)``, or a part would hold
            fewer than 2 samples (or a constant force).
        """
        if not is_number(fraction) or not 0.0 < float(fraction) < 1.0:
            raise DatasetError(f"{self.where}: split: fraction must be a number with 0 < fraction < 1 (the share "
                               f"of the duration in the first part), got {fraction!r}")
        fraction = float(fraction)
        cut = float(self.t[0]) + fraction * self.duration
        k = int(np.searchsorted(self.t, cut, "left"))
        if k < 2 or self.n - k < 2:
            raise DatasetError(f"{self.where}: split({fraction:g}) at t = {cut:.6g} s leaves {k} and {self.n - k} "
                               f"samples; each part needs at least 2: give a fraction nearer 0.5")
        first = self.window(float(self.t[0]), float(self.t[k - 1]))
        rest = self.window(float(self.t[k]), float(self.t[-1]))
        first.provenance["split"] = {"fraction": fraction, "at": cut, "part": "first"}
        rest.provenance["split"] = {"fraction": fraction, "at": cut, "part": "rest"}
        return first, rest

    # -- output -----------------------------------------------------------------
    def to_csv(self, path, overwrite: bool = False) -> Path:
        """Write the CSV format :func:`read_csv` reads, in SI.

        Header ``t [s],x [m],v [m/s],force [N],command [A]`` (or ``[V]``; a
        bare ``command`` for a damper without one); numbers written so they
        read back as the same float64. Written atomically: all or nothing.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        OutputExistsError
            The file exists and ``overwrite`` is false (nothing is written).
        OutputPathError
            The path cannot be written (its folder is missing, ...).
        """
        from ..fileio import check_output, outputs, write_csv
        p = check_output(path, "Dataset.to_csv", overwrite)
        cols = [("t", "s", self.t), ("x", "m", self.x), ("v", "m/s", self.v), ("force", "N", self.force),
                ("command", self.command_unit, self.command)]
        with outputs(overwrite) as out:
            with out.open(p) as fh:
                write_csv(fh, cols)
        return p

    def summary(self) -> str:
        """One line: size, sampling, stroke, command and force range."""
        sampling = (f"step {self.step * 1e3:.4g} ms" if self.uniform else
                    f"non-uniform steps {self.steps.min() * 1e3:.4g}-{self.steps.max() * 1e3:.4g} ms")
        c = self.constant_command
        unit = f" {self.command_unit}" if self.command_unit else ""
        if c is not None:
            command = f"command {c:g}{unit}" if self.command_unit or c != 0 else "no command"
        else:
            command = f"command {self.command.min():g} to {self.command.max():g}{unit}"
        return (f"{self.name}: {self.n} samples over {self.duration:.4g} s, {sampling}; stroke "
                f"{self.amplitude * 1e3:.4g} mm at {self.frequency:.4g} Hz; {command}; "
                f"force {self.force.min():.4g} to {self.force.max():.4g} N")

    def __repr__(self) -> str:
        return f"Dataset({self.summary()})"


def _crossings(x: np.ndarray) -> tuple[float, np.ndarray]:
    """The median of ``x`` and the samples ``i`` where ``x`` crosses it.

    ``x`` crosses its median (upwards or downwards) where a Schmitt trigger
    with thresholds a tenth of the half range above and below it switches:
    ``i`` is the last sample pair ``x[i], x[i+1]`` straddling the median
    before the switch.
    """
    mid = float(np.median(x))
    half = 0.5 * float(x.max() - x.min())
    none = np.empty(0, dtype=int)
    if half == 0:
        return mid, none
    h = 0.1 * half
    state = np.full(len(x), np.nan)
    state[x > mid + h] = 1.0
    state[x < mid - h] = 0.0
    known = np.flatnonzero(~np.isnan(state))
    if len(known) < 2:
        return mid, none
    s = state[known]
    switches = known[1:][s[1:] != s[:-1]]  # first sample beyond the other threshold
    straddle = (np.minimum(x[:-1], x[1:]) < mid) & (np.maximum(x[:-1], x[1:]) >= mid)
    cross = np.flatnonzero(straddle)  # x[i], x[i+1] on either side of mid (or x[i+1] == mid)
    return mid, cross[np.searchsorted(cross, switches) - 1]  # the last straddle before each switch


def _stroke_cycles(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The periods of ``x`` and its half peak-to-peak over each.

    The crossings of the median (:func:`_crossings`) are linearly
    interpolated; a period runs from one crossing to the next but one
    (upward to upward, downward to downward).
    """
    mid, i = _crossings(x)
    if len(i) < 3:
        return np.empty(0), np.empty(0)
    times = t[i] + (mid - x[i]) / (x[i + 1] - x[i]) * (t[i + 1] - t[i])  # a straddle: x[i+1] != x[i]
    periods = times[2:] - times[:-2]
    amps = np.array([0.5 * np.ptp(x[a:b + 2]) for a, b in zip(i[:-2], i[2:])])
    return periods, amps


def _stroke_reversals(x: np.ndarray) -> tuple[float, np.ndarray]:
    """The median of ``x`` and the sample of each stroke reversal: in every
    half cycle between two crossings of the median, the sample farthest from
    it; in the parts before the first crossing and after the last, the same
    where it is not the test's first or last sample (there the stroke may
    not have turned)."""
    mid, c = _crossings(x)
    if len(c) == 0:
        return mid, np.empty(0, dtype=int)
    edges = np.r_[0, c + 1, len(x)]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            j = a + int(np.argmax(np.abs(x[a:b] - mid)))
            if 0 < j < len(x) - 1:
                out.append(j)
    return mid, np.asarray(out, dtype=int)


def _steady(t: np.ndarray, x: np.ndarray, tolerance: float) -> tuple[float, float] | None:
    """``(t0, t1)`` of the steady part of a periodic stroke, or ``None``; see :meth:`Dataset.steady_window`."""
    mid, e = _stroke_reversals(x)
    up = x[e] > mid
    if up.sum() < 2 or (~up).sum() < 2:
        return None
    # a ramp's reversals lie inside the steady ones: the steady peak (trough) is the
    # median of the reversals near the outermost, so ramps as long as the steady
    # part do not pull it in
    half = 0.5 * float(x[e].max() - x[e].min())
    hi, lo = x[e[up]], x[e[~up]]
    top = float(np.median(hi[hi >= hi.max() - STEADY_LEVEL * half]))
    bottom = float(np.median(lo[lo <= lo.min() + STEADY_LEVEL * half]))
    amplitude = 0.5 * (top - bottom)
    ok = np.abs(x[e] - np.where(up, top, bottom)) <= tolerance * amplitude
    # the longest run of consecutive steady reversals
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(int), 0]))
    starts, ends = edges[::2], edges[1::2]
    if len(starts) == 0:
        return None
    k = int(np.argmax(ends - starts))
    if ends[k] - starts[k] < STEADY_REVERSALS:
        return None
    return float(t[e[starts[k]]]), float(t[e[ends[k] - 1]])


# --------------------------------------------------------------------------
# reading


def _path(path) -> Path:
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not isinstance(path, (str, os.PathLike)):
        raise DatasetError(f"expected a file path (str or os.PathLike), got {type(path).__name__}")
    text = os.fspath(path)
    if text == "":
        raise DatasetError("the path is empty; give a data file")
    return Path(text)


#: Bytes read at a time when a file is scanned (its size checked, its text
#: validated, a line number found).
_CHUNK = 1 << 20

#: Peak memory of reading a test, in bytes per value (row and column) read:
#: the float64 values themselves (8 B) and what parsing and the checks hold
#: beside them at most (the checks' temporaries). Measured 2.4 x 8 B on an
#: 82 MB file of 2 M rows and five columns, and on 100 000 rows (a test
#: checks that); reading the lines as strings first took 9 x 8 B.
READ_BYTES_PER_VALUE = 32


def _scan(p: Path) -> int:
    """Check that ``p`` is a readable UTF-8 text file and return its number
    of lines, reading it in chunks (nothing of it is kept)."""
    import codecs

    if p.is_dir():
        raise DatasetError(f"{p}: is a folder, not a data file")
    decoder = codecs.getincrementaldecoder("utf-8")()
    lines = offset = 0
    last = b"\n"
    try:
        with open(p, "rb") as fh:
            while chunk := fh.read(_CHUNK):
                try:
                    decoder.decode(chunk)
                except UnicodeDecodeError as exc:
                    raise DatasetError(f"{p}: not a text file (byte {offset + exc.start} is not UTF-8); expected "
                                       f"rows of numbers") from None
                lines += chunk.count(b"\n")
                offset += len(chunk)
                last = chunk[-1:]
            try:
                decoder.decode(b"", final=True)
            except UnicodeDecodeError:
                raise DatasetError(f"{p}: not a text file (its last bytes are not UTF-8); expected rows of "
                                   f"numbers") from None
    except FileNotFoundError:
        raise DatasetError(f"{p}: no such file") from None
    except OSError as exc:
        raise DatasetError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    return lines + (last != b"\n")


def _text(p: Path):
    """``p`` opened as text (a byte-order mark dropped), lines ending as written."""
    return open(p, encoding="utf-8-sig", newline=None)


def _first_line(p: Path) -> str:
    """The first non-blank line of ``p`` (checked to be a readable text file)."""
    _scan(p)
    with _text(p) as fh:
        for line in fh:
            if line.strip():
                return line.rstrip("\r\n")
    raise DatasetError(f"{p}: the file is empty; expected rows of numbers")


class _LineNumbers:
    """The file's line number (from 1) of each data row, found only when a
    message needs one, by reading the file again: kept for every row, the
    numbers would take more memory than the data."""

    def __init__(self, path: Path, skip: int):
        self.path, self.skip = path, skip  # skip: non-blank lines before the data (the header)

    def __getitem__(self, i: int) -> int:
        k = -self.skip
        with _text(self.path) as fh:
            for number, line in enumerate(fh, 1):
                if line.strip():
                    if k == i:
                        return number
                    k += 1
        raise IndexError(i)


def _nonblank(fh, skip: int):
    """The non-blank lines of ``fh`` after the first ``skip`` of them."""
    for line in fh:
        if line.strip():
            if skip:
                skip -= 1
                continue
            yield line


def _numbers(p: Path, skip: int, names, sep: str | None, form: str) -> np.ndarray:
    """The rows of ``len(names)`` numbers of ``p`` after ``skip`` non-blank
    lines, as a ``(rows, columns)`` float64 array; every failure names its
    line and column.

    The file is parsed as it is read (numpy's reader on the non-blank
    lines), so reading holds little more than the values: the file's
    lines as strings took nine times its size. Refused before parsing, with
    the estimate, when the values would not fit the memory
    (:data:`READ_BYTES_PER_VALUE`).
    """
    from ..checks import refuse_memory

    ncol = len(names)
    rows = _scan(p)
    refuse_memory(rows * ncol * READ_BYTES_PER_VALUE, f"reading {p} ({rows} lines of {ncol} values)",
                  "split the test into shorter files, or read it on a machine with more memory")
    try:
        with _text(p) as fh, warnings.catch_warnings():
            warnings.filterwarnings("ignore", "loadtxt: input contained no data")  # said by the caller
            data = np.loadtxt(_nonblank(fh, skip), delimiter=sep, dtype=float, ndmin=2, comments=None)
        if data.shape[1:] == (ncol,) or data.size == 0:
            return data.reshape(-1, ncol)
    except ValueError:
        pass
    return _numbers_slowly(p, skip, names, sep, form)


def _numbers_slowly(p: Path, skip: int, names, sep: str | None, form: str) -> np.ndarray:
    """Row by row: a message for the first bad row, or the rows if numpy's
    reader refused what Python's ``float`` reads (``1_000``, say)."""
    from array import array

    ncol = len(names)
    values = array("d")
    with _text(p) as fh:
        k = -skip
        for ln, line in enumerate(fh, 1):
            if not line.strip():
                continue
            k += 1
            if k <= 0:
                continue
            cells = [c.strip() for c in (line.split(sep) if sep else line.split())]
            if sep and len(cells) < ncol or not sep and len(cells) != ncol:
                raise DatasetError(f"{p}: line {ln} has {len(cells)} value{'s' if len(cells) != 1 else ''} for "
                                   f"{ncol} columns ({', '.join(names)}): columns of unequal length; {form}")
            if len(cells) > ncol:
                raise DatasetError(f"{p}: line {ln} has {len(cells)} values but the header names {ncol} columns "
                                   f"({', '.join(names)}); {form}")
            for cell, name in zip(cells, names):
                if cell == "":
                    raise DatasetError(f"{p}: line {ln}: no value for {name} (an empty cell): columns of unequal "
                                       f"length; {form}")
                try:
                    values.append(float(cell))
                except ValueError:
                    raise DatasetError(f"{p}: line {ln}: {name} is {cell[:40]!r}, not a number; {form}") from None
    return np.frombuffer(values, dtype=float).reshape(-1, ncol).copy()


def _header(where: str, line: str) -> tuple[list[str], list[str]]:
    """Column names and units of a CSV header row, checked."""
    cells = next(csv.reader([line]))
    names, units = [], []
    for k, cell in enumerate(cells, 1):
        m = _HEADER_CELL.match(cell)
        name, unit = (m.group("name"), m.group("unit")) if m else (cell.strip(), None)
        if not name:
            raise DatasetError(f"{where}: header cell {k} is empty; the header names each column as name [unit], "
                               f"e.g. {_EXAMPLE_HEADER}")
        if name not in UNITS:
            raise DatasetError(f"{where}: header cell {k} {cell.strip()!r}: unknown column {name!r}; the columns "
                               f"are t, x, v, force and command, each written name [unit], e.g. {_EXAMPLE_HEADER}")
        if name in names:
            raise DatasetError(f"{where}: column {name} appears twice in the header; give each column once")
        known = UNITS[name]
        if unit is None and name == "command":
            unit = ""  # a dimensionless command: that of a damper without one
        elif unit is None:
            raise DatasetError(f"{where}: header cell {k} {cell.strip()!r} has no unit; write it as "
                               + " or ".join(f"'{name} [{u}]'" for u in known))
        elif unit not in known:
            raise DatasetError(f"{where}: column {name}: unit {unit!r} is not one of {', '.join(known)} (the units "
                               f"known are {_UNIT_LIST}); convert the column or fix its header cell")
        names.append(name)
        units.append(unit)
    missing = [k for k in _REQUIRED if k not in names]
    if missing:
        raise DatasetError(f"{where}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}: the "
                           f"header names {', '.join(names)}; a dataset needs t [s], x [m|mm|cm] and force [N|kN] "
                           f"(v and command are optional), e.g. {_EXAMPLE_HEADER}")
    return names, units


def _velocity(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``dx/dt`` by second-order differences on the given times (``np.gradient``)."""
    return np.gradient(x, t, edge_order=2 if len(t) > 2 else 1)


def _looks_like_header(line: str) -> bool:
    for cell in re.split(r"[,\s]+", line.strip()):
        try:
            float(cell)
        except ValueError:
            return True
    return False


def read_csv(path, *, command=None, command_unit: str | None = None) -> Dataset:
    """Read a test from a CSV file with a ``name [unit]`` header.

    Parameters
    ----------
    path : str or os.PathLike
        The file. Header: one cell per column, ``t``, ``x`` and ``force``
        required, ``v`` and ``command`` optional, each as ``name [unit]``
        with a unit of :data:`UNITS` (``t [s],x [mm],v [mm/s],force [N],command [A]``).
    command : float, optional
        A constant command, for a file without a ``command`` column.
    command_unit : {'A', 'V', ''}, optional
        Its unit (required with ``command``). With a command column, if
        given, it must match the column's unit.

    Returns
    -------
    Dataset
        In SI, named by the file's stem. Without a ``v`` column the velocity
        is derived from the displacement by central differences on the given
        times, ``np.gradient(x, t, edge_order=2)`` (second order, non-uniform
        steps included; one-sided at the ends); ``provenance['velocity']``
        says which (``'given'`` or ``'derived'``), ``provenance['units']``
        the file's units.

    Raises
    ------
    DatasetError
        The file is missing or not text; the header is malformed (unknown
        column, unit outside :data:`UNITS`, missing column); a row has too
        few or too many values or a cell is not a number; a value is NaN or
        infinite; time does not strictly increase; the force is constant;
        the command is missing, given twice, or in a unit that disagrees.
    """
    p = _path(path)
    where = str(p)
    if command_unit is not None and command_unit not in COMMAND_UNITS:
        raise DatasetError(f"{where}: command_unit must be 'A' (amperes), 'V' (volts) or '' (no command), "
                           f"got {command_unit!r}")
    names, units = _header(where, _first_line(p))
    if "command" in names:
        unit = units[names.index("command")]
        if command is not None:
            raise DatasetError(f"{where}: the file has a command column; do not pass command= too")
        if command_unit is not None and command_unit != unit:
            raise DatasetError(f"{where}: the command column is in {unit or 'no unit'!s}, but command_unit="
                               f"{command_unit!r} was asked for; convert the column or drop command_unit")
    else:
        if command is None:
            raise DatasetError(f"{where}: missing column command: add a 'command [A]' or 'command [V]' column, "
                               f"or pass a constant command=... with command_unit='A' or 'V'")
        if command_unit is None:
            raise DatasetError(f"{where}: command={command!r} needs its unit: pass command_unit='A' (amperes), "
                               f"'V' (volts) or '' (a damper without a command)")
        try:
            command = finite_number("command", command, command_unit or "no unit")
        except ValueError as exc:
            raise DatasetError(f"{where}: {exc}") from None
    form = f"expected one comma-separated number per column ({', '.join(names)}) on every row"
    data = _numbers(p, 1, names, ",", form)
    if len(data) == 0:
        raise DatasetError(f"{where}: a header and no data rows; {form}")
    numbers = _LineNumbers(p, 1)
    cols = {}
    for j, (k, u) in enumerate(zip(names, units)):
        # in place, and kept as columns of the one block read: no copies
        factor = UNITS[k].get(u, 1.0)
        if factor != 1.0:
            data[:, j] *= factor
        cols[k] = data[:, j]
    if "command" not in cols:
        cols["command"] = np.full(len(data), command)
        unit = command_unit
    derived = "v" not in cols
    if derived:
        _check_data(where, {k: cols[k] for k in ("t", "x", "force", "command")}, numbers)
        cols["v"] = _velocity(cols["x"], cols["t"])
    cols = {k: cols[k] for k in ("t", "x", "v", "force", "command")}
    _check_data(where, cols, numbers)
    prov = {"format": "csv", "units": dict(zip(names, units)), "velocity": "derived" if derived else "given"}
    d = Dataset(p.stem, cols["t"], cols["x"], cols["v"], cols["force"], cols["command"], unit, where, prov)
    _warn_implausible(d, v_given=not derived)
    return d


def _warn_implausible(d: Dataset, v_given: bool) -> None:
    """Warn (:class:`DataWarning`) about units that cannot be true in a
    measured test: ``v`` that is not dx/dt of ``x`` (when both were read),
    and speeds, strokes, frequencies and steps outside what damper tests
    have (:data:`MAX_TEST_SPEED` and the others, with their reasons)."""
    units = d.provenance.get("units", {})
    header = ", ".join(f"{k} [{u}]" for k, u in units.items())
    if v_given and d.n >= 3:
        dxdt = _velocity(d.x, d.t)
        vv, gv = float(d.v @ d.v), float(dxdt @ d.v)
        if vv > 0 and float(dxdt @ dxdt) > 0:
            sv, sg = float(d.v.std()), float(dxdt.std())
            if sv > 0 and sg > 0:
                r = float(np.corrcoef(d.v, dxdt)[0, 1])
            else:  # a constant speed: the shapes agree if both are constant
                r = 1.0 if sv == sg == 0 else 0.0
            if r <= -VELOCITY_CORRELATION:
                warnings.warn(f"{d.where}: v runs against dx/dt of x (correlation {r:.2f}): v or x has the "
                              f"other sign convention (extension positive for both)", DataWarning, stacklevel=3)
            elif r < VELOCITY_CORRELATION:
                warnings.warn(f"{d.where}: v does not follow dx/dt of x (correlation {r:.2f}): check that the "
                              f"columns ({header}) are the stroke and its velocity", DataWarning, stacklevel=3)
            else:
                # v = factor * dx/dt, fitted with dx/dt as the noisy side
                factor = vv / gv
                lo, hi = VELOCITY_RATIO
                if not lo <= factor <= hi:
                    warnings.warn(f"{d.where}: v is {factor:.3g} times dx/dt of x: a unit of t, x or v is likely "
                                  f"not the one read ({header}); x stored in m but labelled mm, for one, "
                                  f"gives 1000", DataWarning, stacklevel=3)
    odd = []
    speed = float(np.abs(d.v).max())
    if speed > MAX_TEST_SPEED:
        odd.append(f"a peak speed of {speed:.3g} m/s (tests run below {MAX_TEST_SPEED:g} m/s)")
    stroke = float(d.x.max() - d.x.min())
    if stroke > MAX_TEST_STROKE:
        odd.append(f"a stroke of {stroke:.3g} m peak to peak (dampers stroke under {MAX_TEST_STROKE:g} m)")
    f = d.frequency
    if math.isfinite(f) and f > MAX_TEST_FREQUENCY:
        odd.append(f"a stroke frequency of {f:.3g} Hz (rigs test below {MAX_TEST_FREQUENCY:g} Hz)")
    step = float(np.median(d.steps))
    lo, hi = TEST_STEP_RANGE
    if not lo <= step <= hi:
        odd.append(f"a sample step of {step:.3g} s (rigs sample every {lo:g} to {hi:g} s)")
    if odd:
        warnings.warn(f"{d.where}: implausible for a damper test: {'; '.join(odd)}: check the units read "
                      f"({header})", DataWarning, stacklevel=3)


def _decimal(text: str) -> float:
    return float(text.replace("x", "."))


def _sine_name(p: Path) -> dict:
    m = _SINE_NAME.match(p.stem)
    if m is None:
        raise DatasetError(f"{p}: the file name does not say the test; a measured sine test is named "
                           f"{_SINE_PATTERN}")
    return {"nominal_amplitude": _decimal(m["a"]) * 1e-3, "nominal_frequency": _decimal(m["f"]),
            "current": _decimal(m["i"])}


def read_sine_test(path) -> Dataset:
    """Read a measured sine test in the headerless four-column format.

    Parameters
    ----------
    path : str or os.PathLike
        A file named ``{amplitude}mm{frequency}Hz{current}A.txt`` with ``x``
        for the decimal point (``10mm1Hz0x25A.txt``: 10 mm, 1 Hz, 0.25 A),
        holding whitespace-separated rows ``t [s] x [mm] v [mm/s] force [N]``.

    Returns
    -------
    Dataset
        In SI; the command is the current in the name, in amperes, in every
        sample; the velocity is the file's column. ``provenance`` holds the
        name's ``nominal_amplitude`` [m], ``nominal_frequency`` [Hz] and
        ``current`` [A] (nominal: the measured stroke is
        :attr:`Dataset.amplitude`, :attr:`Dataset.frequency`).

    Raises
    ------
    DatasetError
        The name does not match the pattern (checked before reading); the
        file is missing or not text; a row does not hold four numbers; a
        value is NaN or infinite; time does not strictly increase; the
        force is constant.
    """
    p = _path(path)
    where = str(p)
    facts = _sine_name(p)
    _first_line(p)  # a readable text file, not empty
    form = "expected four whitespace-separated numbers per row: t [s], x [mm], v [mm/s], force [N]"
    data = _numbers(p, 0, _SINE_COLUMNS, None, form)
    cols = {}
    for j, (k, u) in enumerate(zip(_SINE_COLUMNS, _SINE_UNITS)):
        if UNITS[k][u] != 1.0:
            data[:, j] *= UNITS[k][u]
        cols[k] = data[:, j]
    cols["command"] = np.full(len(data), facts["current"])
    _check_data(where, cols, _LineNumbers(p, 0))
    prov = {"format": "sine-test", **facts, "units": dict(zip(_SINE_COLUMNS, _SINE_UNITS)), "velocity": "given"}
    d = Dataset(p.stem, cols["t"], cols["x"], cols["v"], cols["force"], cols["command"], "A", where, prov)
    _warn_implausible(d, v_given=True)
    return d


def read(path, **kw) -> Dataset:
    """Read a test, picking the format from its first non-blank line.

    A header row (a cell that is not a number): :func:`read_csv`, which
    takes ``kw`` (``command``, ``command_unit``). Otherwise the measured
    sine-test format, :func:`read_sine_test` (no keywords: the current is
    in the file name).

    Raises
    ------
    DatasetError
        As the reader picked; keywords given for a sine-test file.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> from mrsuspension.identify.data import sine_tests_folder
    >>> d = ms.read(sine_tests_folder() / "10mm1Hz0x5A.txt")
    >>> d.name, d.constant_command, d.command_unit
    ('10mm1Hz0x5A', 0.5, 'A')
    """
    p = _path(path)
    if _looks_like_header(_first_line(p)):
        return read_csv(p, **kw)
    if kw:
        raise DatasetError(f"{p}: a headerless sine-test file carries its current in the file name; "
                           f"{', '.join(kw)} apply to CSV files only")
    return read_sine_test(p)


# --------------------------------------------------------------------------
# checks that need a model


def as_datasets(datasets) -> list:
    """``datasets`` as a non-empty list of :class:`Dataset` (one Dataset or
    a list or tuple of them); :class:`~mrsuspension.checks.BadType` otherwise."""
    sets = [datasets] if isinstance(datasets, Dataset) else (
        list(datasets) if isinstance(datasets, (list, tuple)) else None)
    if not sets or not all(isinstance(d, Dataset) for d in sets):
        raise BadType("datasets must be a Dataset or a non-empty list of them (mrsuspension.identify.data.read(...))")
    return sets


def as_damper(damper):
    from ..model.presets import as_damper  # presets reads the catalogue, which reading data does not need
    return as_damper(damper)


#: Largest force magnitude a test may hold [N]: ten times a 1 MN civil
#: damper; more is a unit or file error, and nothing a fit could use.
MAX_FORCE = 1e7


def check(dataset: Dataset, *, min_samples: int = MIN_SAMPLES, damper=None) -> Dataset:
    """Check a dataset against what a fit needs; return it unchanged.

    The data checks (:class:`Dataset` runs them when it is made) are run
    again, then the ones that need a model.

    Parameters
    ----------
    dataset : Dataset
    min_samples : int
        Fewest samples the fit accepts (e.g. a few per free parameter).
    damper : Damper or str, optional
        The model to fit: the dataset's command must be in the unit its
        :class:`~mrsuspension.dampers.base.CommandSpec` declares (V or A).

    Raises
    ------
    DatasetError
        Fewer than ``min_samples`` samples; a stroke that does not move; a
        force beyond :data:`MAX_FORCE`; a command unit other than the
        damper's; or a data check fails.
    """
    if not isinstance(dataset, Dataset):
        raise DatasetError(f"expected a Dataset, got {type(dataset).__name__}")
    try:
        min_samples = positive_integer("min_samples", min_samples, 1)
    except ValueError as exc:
        raise DatasetError(f"{dataset.where}: {exc}") from None
    _check_data(dataset.where, {k: getattr(dataset, k) for k in ("t", "x", "v", "force", "command")})
    if dataset.n < min_samples:
        raise DatasetError(f"{dataset.where}: too few samples: {dataset.n}, the fit needs at least {min_samples} "
                           f"(min_samples); use a longer test, a finer step or a smaller decimation")
    if not (np.ptp(dataset.x) > 0 or np.ptp(dataset.v) > 0):
        raise DatasetError(f"{dataset.where}: the stroke does not move (x and v are constant): a damper's "
                           f"force needs motion to identify anything")
    big = float(np.max(np.abs(dataset.force)))
    if big > MAX_FORCE:
        raise DatasetError(f"{dataset.where}: a force of {big:.3g} N, beyond any damper's ({MAX_FORCE:.0e} N): "
                           f"check the force column's unit (N or kN) and the file's numbers")
    if damper is not None:
        d = as_damper(damper)
        if d.command.kind != "none" and dataset.command_unit != d.command.unit:
            have = {"A": "a current [A]", "V": "a voltage [V]", "": "no command"}[dataset.command_unit]
            raise DatasetError(f"{dataset.where}: the command is {have}, but damper {d.name!r} takes "
                               f"{d.command.kind} [{d.command.unit}]; fit a model whose command is "
                               f"{dataset.command_unit or 'none'}, or give the test's command in "
                               f"{d.command.unit}")
    return dataset


# --------------------------------------------------------------------------
# the shipped measured tests


def sine_tests_folder() -> Path:
    """The folder of the measured sine tests shipped with the repository.

    Raises
    ------
    DatasetError
        It is neither in the clone nor in the installed package.
    """
    package = Path(__file__).resolve().parent.parent  # mrsuspension/
    folder = package.parent / SINE_FOLDER
    if folder.is_dir():  # a clone: the repository's copy
        return folder
    shipped = package / "_sine_tests"  # an installed package: the wheel's copy
    if shipped.is_dir():
        return shipped
    raise DatasetError(f"{folder}: the measured sine tests are not there (nor in {shipped}); they are in "
                       f"{SINE_FOLDER.as_posix()}/ of a clone of the repository: pass folder= to point at a copy")


def sine_tests(folder=None) -> list[Dataset]:
    """Every measured sine test in ``folder`` (default: the shipped ones).

    Parameters
    ----------
    folder : str or os.PathLike, optional
        A folder of files named as :func:`read_sine_test` expects; default
        :func:`sine_tests_folder`. Files whose names do not match the
        pattern (README, LICENSE) are left out.

    Returns
    -------
    list of Dataset
        Sorted by nominal amplitude (the smaller group first), then
        frequency, then current.

    Raises
    ------
    DatasetError
        The folder is missing or holds no sine test; a test is bad.

    Examples
    --------
    >>> import mrsuspension as ms
    >>> tests = ms.sine_tests()
    >>> len(tests), tests[0].name
    (10, '5mm3Hz0A')
    """
    base = sine_tests_folder() if folder is None else _path(folder)
    if not base.is_dir():
        raise DatasetError(f"{base}: no such folder; expected a folder of sine tests named {_SINE_PATTERN}")
    files = [f for f in base.iterdir() if f.suffix == ".txt" and _SINE_NAME.match(f.stem) and f.is_file()]
    if not files:
        raise DatasetError(f"{base}: holds no sine test; expected files named {_SINE_PATTERN}")
    tests = [read_sine_test(f) for f in files]
    tests.sort(key=lambda d: (d.provenance["nominal_amplitude"], d.provenance["nominal_frequency"],
                              d.provenance["current"], d.name))
    return tests
