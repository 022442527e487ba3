"""Chapter 5 of the thesis, reproduced from its own settings, beside its numbers.

The thesis this project grew from (*Using Magneto-Rheological (MR) Damper
for Enhancement Vehicle Suspension System Response*, University of Kerbala,
2023) ends with three tables read off its Simulink plots by hand:

* Table 5-1, steady-state error of the body for each damper model at a
  constant 1.5 V, bump and step roads (Figs. 5-1 to 5-3);
* Table 5-2, settling time of the body, passive against semi-active
  (modified skyhook with SFM), bump and step;
* Table 5-3, decrease of the peak body displacement, velocity and
  acceleration against the passive car, without control (constant 1.5 V)
  and with control, bump, step and random roads (Figs. 5-6 to 5-8).

:func:`reproduce` runs every case of the chapter in memory, with the
thesis car (Table 3-1), the thesis's roads (section 4.2), its constant
1.5 V, its modified skyhook (``C_sky`` = 5000 N s/m, ``alpha`` = 0.5) and its
SFM (both as it set it, 12 V, and within the damper's identified 0-2.25 V),
computes the three tables with the library's metrics
(:mod:`mrsuspension.simulation.metrics`) and puts each value beside the thesis's, with
one sentence saying why they differ where they do. Nothing is tuned toward
the thesis's numbers. The random road is run over several seeds (five by
default): its column is the mean of each seed's paired decrease with its
95 % interval.

Where ours contradicts the thesis (the opposite sign, or a factor of two:
:attr:`Cell.contradiction`) the reason names a computed cause (a passive
car with its damping raised, no MR model; the overshoot instead of the
peak; another model; another reading of the settling time) or says the
cause is unknown. Switches test which contradictions are robust: the MR
damper replacing ``C_b`` instead of acting beside it
(``parallel_damping=False``), a step with a finite rise time
(``step_rise``), the bump's second sine delayed by the 0.523 s the thesis
prints (``bump_delay``, :class:`TwoSineBump`); ``sensitivity=True`` runs
each alone and reports which contradictions survive it.
:meth:`ThesisReport.write` writes ``report.md``,
``thesis.json`` and the figures ``fig5-1.png`` ... ``fig5-10.png``;
:func:`run` checks the output folder first, then does both (the
``mrsuspension thesis`` command is a thin shell over it).

Damper models of the thesis's comparison (its Table 3-2) for which the
thesis prints no parameters (MDM1, MLGM2) are not invented, and presets of
the same models fitted to other measurements (commanded by a current) are
not the thesis's damper: the report, its Table 5-1 and its loop figures
list them as not run, with that reason.

Figure numbers follow the captions in the chapter's text (its list of
figures numbers them one higher from the acceleration figure on).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from . import __version__
from .checks import BadInput, BadType, bounded_integer, finite_number, positive_number, refuse_memory
from .control.comparison import interval
from .control.feedback import DEFAULT_PERIOD, MAX_PERIODS, closed_loop, estimate_memory
from .control.laws import constant, controller, modified_skyhook, no_force, sfm, sfm_thesis
from .fileio import check_folder, json_ready, outputs
from .simulation.hysteresis import loop
from .simulation.metrics import settling_time, transient_reference
from .plotting import figure_bytes
from .model.presets import list_presets, load_damper, load_vehicle
from .roads import Road, bump, random_road, step
from .simulation.simulator import simulate
from .model.vehicle import QuarterCar

__all__ = ["reproduce", "run", "check_directory", "ThesisReport", "Table", "Row", "Cell", "ThesisModel",
           "MissingModel", "THESIS", "THESIS_MODELS", "FIGURES", "OUTPUT_FILES", "DEFAULT_DURATION",
           "CONSTANT_COMMAND", "LOOP_AMPLITUDE", "LOOP_FREQUENCY", "LOOP_COMMANDS", "MARGINS", "DEFAULT_SEEDS",
           "HALF_PERIOD", "THESIS_BUMP_DELAY", "SENSITIVITY_STEP_RISE", "TwoSineBump", "RampStep",
           "check_switches"]

#: The source of every "thesis" value in this module.
THESIS = ("'Using Magneto-Rheological (MR) Damper for Enhancement Vehicle Suspension System Response', "
          "master's thesis, University of Kerbala, 2023, chapter 5")

#: Length of each road run [s]: the thesis's passive car settles in about 3 s
#: (its Table 5-2); its run length is not stated.
DEFAULT_DURATION = 5.0
#: Output step of the open-loop runs and control period of the closed loops [s].
STEP = DEFAULT_PERIOD
#: The constant command of section 5.2.1 [V].
CONSTANT_COMMAND = 1.5
#: The loops' stroke (section 5.2.1): 0.05 m at 2 pi rad/s.
LOOP_AMPLITUDE = 0.05
LOOP_FREQUENCY = 1.0
#: Commands of the loops of Fig. 5-5 [V]: the legible entries of the
#: thesis's legend (0.1, 0.5, 1 V), its 1.5 V and the top of Spencer's range.
LOOP_COMMANDS = (0.1, 0.5, 1.0, 1.5, 2.25)
#: A difference larger than this needs a reason, per table (unit of the
#: table): the thesis prints one significant digit of 1e-4 m, times to
#: tenths of a second read off plots, percentages rounded by eye.
MARGINS = {"5-1": 1e-4, "5-2": 0.3, "5-3": 5.0}
#: Seeds of the random road by default (0 .. 4): one seed's peak is one
#: sample of a random quantity, and seed 0 alone is an outlier.
DEFAULT_SEEDS = 5
#: Delay of the bump's second sine wave [s] that makes the two cancel after
#: one half-sine: half the 1 s period of section 4.2's 2 pi rad/s.
HALF_PERIOD = 0.5
#: The delay section 4.2 prints for its bump's second sine wave [s].
THESIS_BUMP_DELAY = 0.523
#: The step's rise time in the sensitivity runs [s]: a tyre rolling onto a
#: 50 mm kerb at about 5 m/s takes some tens of milliseconds to climb it.
SENSITIVITY_STEP_RISE = 0.05

#: The output files, in the order report.md embeds the figures:
#: file name -> caption (the thesis's, with what ours shows).
FIGURES = {
    "fig5-1.png": "Fig. 5-1: body displacement without a control unit (constant 1.5 V), (a) bump, (b) step",
    "fig5-2.png": "Fig. 5-2: body velocity without a control unit, (a) bump, (b) step",
    "fig5-3.png": "Fig. 5-3: body acceleration without a control unit, (a) bump, (b) step",
    "fig5-4.png": ("Fig. 5-4: force-velocity loops at 1.5 V, sine stroke 0.05 m at 2 pi rad/s: (a) SBM, "
                   "(b) MBWM; (c) MDM1 and (d) MLGM2 not run: the thesis prints no parameters for them"),
    "fig5-5.png": ("Fig. 5-5: force-velocity loops at several commands: (a) SBM, (b) MBWM; (c) MDM1 and (d) MLGM2 "
                   "not run: the thesis prints no parameters for them"),
    "fig5-6.png": "Fig. 5-6: body displacement with the control unit, (a) bump, (b) step, (c) random, seed 0",
    "fig5-7.png": "Fig. 5-7: body velocity with the control unit, (a) bump, (b) step, (c) random, seed 0",
    "fig5-8.png": "Fig. 5-8: body acceleration with the control unit, (a) bump, (b) step, (c) random, seed 0",
    "fig5-9.png": "Fig. 5-9: command supplied to the MR damper, (a) bump, (b) step, (c) random, seed 0",
    "fig5-10.png": "Fig. 5-10: force of the MR damper with the control unit, (a) bump, (b) step, (c) random, seed 0",
}
#: Every file :meth:`ThesisReport.write` writes.
OUTPUT_FILES = ("report.md", "thesis.json", *FIGURES)


# -- the thesis's comparison and numbers -------------------------------------------------

@dataclass(frozen=True)
class ThesisModel:
    """A damper model of the thesis's comparison (its Table 3-2).

    Attributes
    ----------
    abbreviation : str
        The thesis's name for it (``'MBWM'``).
    name : str
        What it is.
    catalogue : str
        The library's catalogue name (:func:`mrsuspension.dampers.catalogue`).
    preferred : tuple of str
        Preset names to take first when several presets have this model.
    missing : str
        Why it has no parameters, said if no preset has the model.
    """

    abbreviation: str
    name: str
    catalogue: str
    preferred: tuple[str, ...] = ()
    missing: str = ""


#: Why a model of the thesis's comparison is not run: the table's reason and
#: the figures' panels say it in these words.
NO_PARAMETERS = "the thesis prints no parameters for it"

#: The four models of the thesis's chapter 5, in its order.
THESIS_MODELS = (
    ThesisModel("SBM", "simple Bingham", "bingham", ("thesis-bingham",)),
    ThesisModel("MBWM", "modified Bouc-Wen (Spencer et al. 1997)", "modified-bouc-wen", ("spencer1997",)),
    ThesisModel("MDM1", "modified Dahl (Zhou and Qu)", "modified-dahl", (),
                f"{NO_PARAMETERS} (it refers to a Table 4-3 for the modified Dahl parameters, and the table is "
                f"absent)"),
    ThesisModel("MLGM2", "modified LuGre II (Sakai et al.)", "modified-lugre-2", (),
                f"{NO_PARAMETERS} (it gives no parameter values for any of its LuGre models)"),
)

# Thesis values: (value in the table's unit, as printed). "≈ 0" is taken as 0;
# "-" and "/" (no value) as None.
_T51 = {("SBM", "bump"): (2e-4, "2 x 10^-4"), ("SBM", "step"): (0.0, "≈ 0"),
        ("MBWM", "bump"): (1e-4, "1 x 10^-4"), ("MBWM", "step"): (0.0, "≈ 0"),
        ("MDM1", "bump"): (3e-4, "3 x 10^-4"), ("MDM1", "step"): (-8e-4, "-8 x 10^-4"),
        ("MLGM2", "bump"): (4e-3, "4 x 10^-3"), ("MLGM2", "step"): (-4e-3, "-4 x 10^-3")}
_T52 = {("Passive", "bump"): (3.0, "3 s"), ("Passive", "step"): (2.5, "2.5 s"), ("Passive", "random"): (None, "-"),
        ("Semi-active", "bump"): (1.2, "1.2 s"), ("Semi-active", "step"): (1.5, "1.5 s"),
        ("Semi-active", "random"): (None, "-")}
_QUANTITIES = ("displacement", "velocity", "acceleration")
_T53_VALUES = {"Without controle": {"displacement": (10, 30, None), "velocity": (10, 10, None),
                                    "acceleration": (35, 30, None)},
               "With controle": {"displacement": (15, 50, 30), "velocity": (23, 43, 47),
                                 "acceleration": (30, 39, 10)}}
_T53 = {(row, f"{q}/{road}"): ((None, "/") if v is None else (float(v), f"{v}%"))
        for row, qs in _T53_VALUES.items() for q, vals in qs.items()
        for road, v in zip(("bump", "step", "random"), vals)}
_NONE = (None, "")


# -- the report's data -----------------------------------------------------------------

@dataclass(frozen=True)
class Cell:
    """One value of a table: ours beside the thesis's.

    Attributes
    ----------
    column : str
        The table's column (``'bump'``, ``'velocity/step'``).
    ours : float or None
        Our value in the table's unit (``None``: not computed, see ``reason``).
    thesis : float or None
        The thesis's value in the table's unit (``None``: it gives none).
    thesis_text : str
        The thesis's value as printed.
    margin : float
        Differences up to this (table's unit) are agreement.
    reason : str or None
        Why ours differs from the thesis's (set wherever :attr:`differs`).
    spread : float or None
        Half-width of the 95 % t-interval of ``ours`` over the random
        road's seeds (table's unit); ``None`` for a single run.
    seeds : int or None
        How many seeds ``ours`` is the mean of (``None``: a single run).
    """

    column: str
    ours: float | None
    thesis: float | None
    thesis_text: str
    margin: float
    reason: str | None = None
    spread: float | None = None
    seeds: int | None = None

    @property
    def difference(self) -> float | None:
        """``ours - thesis`` (table's unit), ``None`` unless both exist."""
        return None if self.ours is None or self.thesis is None else self.ours - self.thesis

    @property
    def differs(self) -> bool:
        """Only one of the two exists, or they differ by more than the margin."""
        if self.ours is None and self.thesis is None:
            return False
        if self.ours is None or self.thesis is None:
            return True
        return abs(self.ours - self.thesis) > self.margin

    @property
    def contradiction(self) -> str | None:
        """How ours contradicts the thesis's, beyond a difference of reading.

        ``'sign'``: they differ (:attr:`differs`) and have opposite signs
        (an increase where the thesis has a decrease); ``'factor'``: same
        sign, but one is more than twice the other; ``None`` otherwise,
        where either is missing or zero, and where the thesis's value is
        inside our 95 % interval over seeds (:attr:`spread`).
        """
        if not self.differs or self.ours is None or self.thesis is None or self.ours == 0 or self.thesis == 0:
            return None
        if self.spread is not None and abs(self.thesis - self.ours) <= self.spread:
            return None  # the thesis's value is inside our interval over seeds: noise, not a contradiction
        if (self.ours > 0) != (self.thesis > 0):
            return "sign"
        ratio = abs(self.ours / self.thesis)
        return "factor" if ratio > 2 or ratio < 0.5 else None

    def to_dict(self) -> dict:
        return {"column": self.column, "ours": _finite(self.ours), "thesis": _finite(self.thesis),
                "thesis_text": self.thesis_text, "difference": _finite(self.difference), "margin": self.margin,
                "differs": self.differs, "contradiction": self.contradiction, "reason": self.reason,
                "spread": _finite(self.spread), "seeds": self.seeds}


@dataclass(frozen=True)
class Row:
    """One row of a table.

    Attributes
    ----------
    label : str
        Our label (which model or controller the values are).
    thesis_row : str or None
        The thesis's row it is compared with (``None``: a row the thesis
        does not have, shown for comparison).
    source : str
        How our values were computed.
    cells : tuple of Cell
    """

    label: str
    thesis_row: str | None
    source: str
    cells: tuple[Cell, ...]

    def cell(self, column: str) -> Cell:
        for c in self.cells:
            if c.column == column:
                return c
        raise KeyError(f"row {self.label!r} has no column {column!r}; it has {[c.column for c in self.cells]}")

    def to_dict(self) -> dict:
        return {"label": self.label, "thesis_row": self.thesis_row, "source": self.source,
                "cells": [c.to_dict() for c in self.cells]}


@dataclass(frozen=True)
class Table:
    """One of the thesis's tables, ours beside it.

    Attributes
    ----------
    number : str
        ``'5-1'``, ``'5-2'`` or ``'5-3'``.
    title : str
        The thesis's caption.
    quantity : str
        What each value is, as we compute it.
    unit : str
        Unit of every value (``'m'``, ``'s'``, ``'%'``).
    columns : tuple of str
        Column keys; ``'group/road'`` for a grouped table (5-3).
    rows : tuple of Row
    notes : tuple of str
        What holds for the whole table.
    """

    number: str
    title: str
    quantity: str
    unit: str
    columns: tuple[str, ...]
    rows: tuple[Row, ...]
    notes: tuple[str, ...] = ()

    @property
    def margin(self) -> float:
        return MARGINS[self.number]

    def row(self, label: str) -> Row:
        for r in self.rows:
            if r.label == label:
                return r
        raise KeyError(f"table {self.number} has no row {label!r}; it has {[r.label for r in self.rows]}")

    def thesis_rows(self) -> list[str]:
        """The thesis's row labels this table compares with, in order."""
        return list(dict.fromkeys(r.thesis_row for r in self.rows if r.thesis_row is not None))

    def to_dict(self) -> dict:
        return {"number": self.number, "title": self.title, "quantity": self.quantity, "unit": self.unit,
                "margin": self.margin, "columns": list(self.columns), "rows": [r.to_dict() for r in self.rows],
                "notes": list(self.notes)}


@dataclass(frozen=True)
class MissingModel:
    """A model of the thesis's comparison that was not run, and why."""

    abbreviation: str
    name: str
    catalogue: str
    reason: str

    def to_dict(self) -> dict:
        return {"abbreviation": self.abbreviation, "name": self.name, "catalogue": self.catalogue,
                "reason": self.reason}


@dataclass
class ThesisReport:
    """Chapter 5 reproduced: the tables as data, the runs' metrics, the figures' data.

    Attributes
    ----------
    tables : tuple of Table
        Tables 5-1, 5-2, 5-3.
    models : list of dict
        The thesis models that were run: abbreviation, name, preset, the
        constant command used and a note.
    missing : tuple of MissingModel
        The thesis models that could not be run.
    flags : tuple of str
        What a reader must know about the runs (extrapolated commands...).
    settings : dict
        Everything the runs used: car and damper parameters [SI], roads,
        controllers, durations.
    runs : dict
        ``{run label: metrics}`` [SI] of every run.
    wall_time : float
        Time :func:`reproduce` took [s].
    series : dict
        The time series and loops the figures are drawn from (numpy
        arrays; not part of :meth:`to_dict`).
    sensitivity : dict or None
        With ``reproduce(sensitivity=True)``: each contradiction of this
        report with the thesis (a sign flip or a factor of two) and its
        value under each switch, and whether it survives the switch.
    """

    tables: tuple[Table, ...]
    models: list
    missing: tuple[MissingModel, ...]
    flags: tuple[str, ...]
    settings: dict
    runs: dict
    wall_time: float
    series: dict = field(default_factory=dict, repr=False)
    sensitivity: dict | None = None
    _pngs: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def table(self, number: str) -> Table:
        """Table ``'5-1'``, ``'5-2'`` or ``'5-3'``."""
        for t in self.tables:
            if t.number == number:
                return t
        raise KeyError(f"no table {number!r}; the report has {[t.number for t in self.tables]}")

    # -- text ---------------------------------------------------------------------

    def text(self) -> str:
        """The report as plain text: models, flags, and each table ours beside the thesis's."""
        out = [f"Thesis chapter 5 reproduced (mrsuspension {__version__}, {self.wall_time:.1f} s)",
               f"Source: {THESIS}", f"Switches: {_switches_text(self.settings['switches'])}", ""]
        out += ["Models run:"] + [f"  {m['abbreviation']:<6} {m['name']}: preset {m['preset']!r}, {m['note']}"
                                  for m in self.models]
        if self.missing:
            out += ["Models of the thesis's comparison not run:"]
            out += [f"  {m.abbreviation:<6} {m.name}: {m.reason}" for m in self.missing]
        if self.flags:
            out += ["", "Flags:"] + [f"  - {f}" for f in self.flags]
        for t in self.tables:
            out += ["", *_table_text(t)]
        if self.sensitivity is not None:
            out += ["", *_sensitivity_lines(self.sensitivity, markdown=False)]
        return "\n".join(out) + "\n"

    def markdown(self) -> str:
        """The report as Markdown, the figures embedded by relative path (``report.md``)."""
        s = self.settings
        out = ["# Thesis chapter 5, reproduced", "",
               f"Source: {THESIS}. Computed by mrsuspension {__version__} in {self.wall_time:.1f} s from the "
               f"thesis's own settings; nothing is tuned toward its numbers, which it read off its plots by "
               f"hand (section 5.2).", "",
               "## Settings", "",
               f"- Car: `{s['car']['name']}`, " + ", ".join(f"{k} = {v:g}" for k, v in s['car']['parameters'].items())
               + " (SI)",
               "- Roads: " + "; ".join(f"{k}: {v}" for k, v in s["roads"].items()),
               f"- Runs of {s['duration']:g} s, output step / control period {s['step'] * 1e3:g} ms",
               f"- Without control: constant {CONSTANT_COMMAND:g} V against the passive car (`simulate`)",
               f"- With control: modified skyhook (C_sky = {s['controller']['c_sky']:g} N s/m, alpha = "
               f"{s['controller']['alpha']:g}) and SFM (K = 1, N = 6), the thesis's V_max = 12 V "
               f"(`sfm_thesis`) and the damper's 2.25 V (`sfm`), against the passive car (`closed_loop`)",
               f"- Loops: sine stroke {LOOP_AMPLITUDE:g} m at {LOOP_FREQUENCY:g} Hz (2 pi rad/s)",
               f"- Check without any MR model: the passive car with its linear damping raised to "
               f"{s['linear_equivalent']:g} N s/m (the viscous part of Spencer's damper at {CONSTANT_COMMAND:g} V "
               f"{'added to C_b' if s['switches']['parallel_damping'] else 'in place of C_b'}), on the bump and the "
               f"step (runs `open/ROAD/linear`)",
               "- Switches: " + _switches_text(s["switches"]), "",
               "## Models", "", "| model | what | preset | run at |", "|---|---|---|---|"]
        out += [f"| {m['abbreviation']} | {m['name']} | `{m['preset']}` | {m['note']} |" for m in self.models]
        out += [f"| {m.abbreviation} | {m.name} | none | **not run**: {m.reason} |" for m in self.missing]
        if self.flags:
            out += ["", "## Flags", ""] + [f"- {f}" for f in self.flags]
        for t in self.tables:
            out += ["", *_table_markdown(t)]
        if self.sensitivity is not None:
            out += ["", *_sensitivity_lines(self.sensitivity, markdown=True)]
        out += ["", "## Figures", ""]
        for name, caption in FIGURES.items():
            out += [f"![{caption}]({name})", "", f"*{caption}.*", ""]
        return "\n".join(out)

    # -- data ---------------------------------------------------------------------

    def to_dict(self) -> dict:
        """Everything but the time series, JSON-ready (no NaN: missing values are ``None``)."""
        return {"source": THESIS, "version": __version__, "wall_time": self.wall_time,
                "settings": json_ready(self.settings), "models": json_ready(self.models),
                "missing": [m.to_dict() for m in self.missing], "flags": list(self.flags),
                "tables": [t.to_dict() for t in self.tables], "runs": json_ready(self.runs),
                "sensitivity": json_ready(self.sensitivity),
                "figures": dict(FIGURES)}

    def figures(self) -> dict[str, bytes]:
        """``{file name: PNG bytes}`` of every figure (matplotlib's Agg, no pyplot state).

        Drawn once per report (about 3 s for all ten) and kept: writing again
        does not draw again.
        """
        if set(self._pngs) != set(_DRAW):
            self._pngs = {name: figure_bytes(draw(self.series), dpi=110) for name, draw in _DRAW.items()}
        return dict(self._pngs)

    def write(self, directory, overwrite: bool = False, *, before_commit: Callable[[], None] | None = None
              ) -> list[Path]:
        """Write ``report.md``, ``thesis.json`` and the figures into ``directory``.

        All files are written together (:func:`mrsuspension.fileio.outputs`):
        all of them, or, if anything fails, none.

        Parameters
        ----------
        directory : str or os.PathLike
            Output folder; created if it does not exist.
        overwrite : bool
            Replace files of these names that exist (default: refuse).
        before_commit : callable, optional
            Called once every file is written to its temporary name and
            before any is put in place; an exception from it (a
            ``KeyboardInterrupt`` when a signal came, say) leaves nothing
            written, not even the folder.

        Returns
        -------
        list of Path
            The files written.

        Raises
        ------
        OutputPathError
            The folder cannot be written, or a file exists and ``overwrite``
            is false (:class:`~mrsuspension.fileio.OutputExistsError`);
            raised before any figure is drawn.
        """
        paths = check_directory(directory, overwrite)
        blobs = {"report.md": self.markdown().encode(),
                 "thesis.json": json.dumps(self.to_dict(), allow_nan=False, indent=1).encode(),
                 **self.figures()}
        folder = paths[OUTPUT_FILES[0]].parent
        with outputs(overwrite, before_commit=before_commit) as out:
            out.mkdir(folder)  # removed again, if created, when the files cannot all be placed
            for name in OUTPUT_FILES:
                out.write_bytes(paths[name], blobs[name])
        return [paths[name] for name in OUTPUT_FILES]


# -- entry points ----------------------------------------------------------------------

def check_directory(directory, overwrite: bool = False, label: str = "directory") -> dict[str, Path]:
    """Check, before any work, that the report can be written into ``directory``.

    Creates nothing: a folder that does not exist is made when the report
    is written (:meth:`ThesisReport.write`), in the nearest folder that
    exists, which must be writable (:func:`~mrsuspension.fileio.check_folder`).

    Parameters
    ----------
    directory : str or os.PathLike
        Output folder.
    overwrite : bool
        Whether files named as the report's (:data:`OUTPUT_FILES`) may be
        replaced; other files in the folder are never touched.
    label : str
        How messages name the folder (the command line: ``--out``).

    Returns
    -------
    dict of str to Path
        ``{file name: path}`` for every output file.

    Raises
    ------
    OutputPathError
        Not a folder, cannot be created or written, or a report file exists
        and ``overwrite`` is false (``OutputExistsError``).
    """
    folder = check_folder(directory, label, overwrite, OUTPUT_FILES)
    return {name: folder / name for name in OUTPUT_FILES}


def run(directory=None, *, overwrite: bool = False, duration: float | None = None,
        progress: Callable[[int, int, str], None] | None = None, seeds: int = DEFAULT_SEEDS,
        parallel_damping: bool | None = None, step_rise: float = 0.0, bump_delay: float = HALF_PERIOD,
        sensitivity: bool = False) -> ThesisReport:
    """Reproduce chapter 5 and, if ``directory`` is given, write the report there.

    The folder and every argument are checked (:func:`check_directory`,
    :func:`check_switches`) before anything runs, so a bad folder, a bad
    switch or an existing report fails at once.

    Parameters
    ----------
    directory : str or os.PathLike, optional
        Output folder (see :meth:`ThesisReport.write`); ``None``: in memory only.
    overwrite : bool
        Replace existing report files.
    duration, progress, seeds, parallel_damping, step_rise, bump_delay, sensitivity
        As :func:`reproduce`.

    Returns
    -------
    ThesisReport
    """
    check_duration(duration)
    check_switches(seeds=seeds, parallel_damping=parallel_damping, step_rise=step_rise, bump_delay=bump_delay)
    if directory is not None:
        check_directory(directory, overwrite)
    report = reproduce(duration=duration, progress=progress, seeds=seeds, parallel_damping=parallel_damping,
                       step_rise=step_rise, bump_delay=bump_delay, sensitivity=sensitivity)
    if directory is not None:
        report.write(directory, overwrite=overwrite)
    return report


def reproduce(*, car: QuarterCar | None = None, duration: float | None = None,
              progress: Callable[[int, int, str], None] | None = None, seeds: int = DEFAULT_SEEDS,
              parallel_damping: bool | None = None, step_rise: float = 0.0, bump_delay: float = HALF_PERIOD,
              sensitivity: bool = False) -> ThesisReport:
    """Run every case of the thesis's chapter 5 and compute its Tables 5-1 to 5-3.

    In memory, no files. The runs: each thesis model with a preset at a
    constant 1.5 V and the passive car on the bump and the step
    (:func:`~mrsuspension.simulate`); each model's force-velocity loop at
    1.5 V and at :data:`LOOP_COMMANDS` (:func:`~mrsuspension.simulation.hysteresis.loop`);
    the modified Bouc-Wen damper under modified skyhook with SFM at 12 V
    (the thesis's setting) and at 2.25 V (the damper's range), and the
    passive car, on the bump, the step and ``seeds`` random roads
    (:func:`~mrsuspension.control.feedback.closed_loop`).

    Parameters
    ----------
    car : QuarterCar, optional
        The car; default the thesis's (``load_vehicle('thesis')``, Table 3-1).
    duration : float, optional
        Length of each road run [s], a whole number of milliseconds
        (default :data:`DEFAULT_DURATION`, 5 s). Shorter runs are quicker;
        values that need the car to settle become ``None`` (with a reason)
        if it has not.
    progress : callable, optional
        ``progress(done, total, what)`` after each run (``what``: a label).
    seeds : int
        Random roads of seeds 0 .. ``seeds`` - 1 (default 5); Table 5-3's
        random column is the mean over them of each seed's decrease against
        the passive car on the same seed, with its 95 % t-interval.
    parallel_damping : bool, optional
        ``False``: the MR damper replaces the car's ``C_b`` instead of
        acting beside it (thesis eq. 3.2c, the thesis car's setting);
        the passive car keeps its ``C_b``.
    step_rise : float
        The step climbed over this time [s] instead of at once (default
        0, the thesis's ideal step), a whole number of milliseconds.
    bump_delay : float
        Delay of the bump's second sine wave [s] (:class:`TwoSineBump`):
        0.5 (default) is the exact half-sine, :data:`THESIS_BUMP_DELAY`
        (0.523) the value section 4.2 prints.
    sensitivity : bool
        Also run the chapter once per switch (C_b replaced, the step rising
        over :data:`SENSITIVITY_STEP_RISE`, the bump delayed by 0.523 s),
        seeds and duration as here, and report which of the contradictions
        with the thesis survive each (:attr:`ThesisReport.sensitivity`).

    Returns
    -------
    ThesisReport

    Raises
    ------
    ValueError
        A bad ``duration``, switch or ``progress`` (before any work).
    """
    wall = time.perf_counter()
    duration = check_duration(duration)
    switches = check_switches(seeds=seeds, parallel_damping=parallel_damping, step_rise=step_rise,
                              bump_delay=bump_delay)
    if not isinstance(sensitivity, (bool, np.bool_)):
        raise BadType(f"sensitivity must be True or False, got {sensitivity!r}"[:300])
    if progress is not None and not callable(progress):
        raise BadType(f"progress must be a callable progress(done, total, what), got {progress!r}"[:300])
    car = load_vehicle("thesis") if car is None else car
    if not isinstance(car, QuarterCar):
        raise BadType(f"car must be a QuarterCar (load_vehicle('thesis')), got {type(car).__name__}")
    if switches["parallel_damping"] is not None:
        car = replace(car, parallel_damping=switches["parallel_damping"])
    switches["parallel_damping"] = bool(car.parallel_damping)
    variants = _VARIANTS if sensitivity else {}
    report, done = _reproduce(car, duration, progress, switches, len(variants))
    if variants:
        others = {}
        for name, change in variants.items():
            def variant_progress(k, total, what, _name=name, _before=done):
                if progress is not None:
                    progress(_before + k, total, f"{_name}: {what}")
            changed = dict(switches, **change)
            others[name], runs = _reproduce(replace(car, parallel_damping=changed["parallel_damping"]), duration,
                                            variant_progress, changed, len(variants))
            done += runs
        report.sensitivity = _sensitivity(report, others)
        _annotate(report)
    report.wall_time = time.perf_counter() - wall
    return report


#: The sensitivity runs: name -> the switches each changes.
_VARIANTS = {"C_b replaced": {"parallel_damping": False},
             f"step rising over {SENSITIVITY_STEP_RISE * 1e3:g} ms": {"step_rise": SENSITIVITY_STEP_RISE},
             f"bump delay {THESIS_BUMP_DELAY:g} s": {"bump_delay": THESIS_BUMP_DELAY}}


def _reproduce(car, duration, progress, switches, variants: int) -> tuple[ThesisReport, int]:
    """One run of the chapter under ``switches`` (checked), and how many runs
    it made; it is one of 1 + ``variants`` of the same size (for the
    progress's total)."""
    wall = time.perf_counter()
    models, missing = _thesis_models()
    mbwm = next((m for m in models if m["abbreviation"] == "MBWM"), None)
    if mbwm is None:  # the controlled half of the chapter is about this model alone
        raise RuntimeError("no preset for the modified Bouc-Wen model (spencer1997): the chapter's controlled "
                           "runs need it")
    roads = _roads(switches)
    passive = load_damper("passive")
    laws = {"passive": (controller(no_force(), constant(0.0)), passive),
            "sfm": (controller(modified_skyhook(), sfm()), mbwm["damper"]),
            "sfm-thesis": (controller(modified_skyhook(), sfm_thesis()), mbwm["damper"])}
    loop_plan = [(m, c) for m in models for c in _loop_commands(m)]
    one = 2 * (2 + len(models)) + (2 + switches["seeds"]) * len(laws) + len(loop_plan)
    done = [0]

    def tick(what):
        done[0] += 1
        if progress is not None:
            progress(done[0], one * (1 + variants), what)

    open_runs: dict = {}
    for road in ("bump", "step"):
        open_runs[road] = {"passive": simulate(car, passive, roads[road], duration=duration, dt=STEP)}
        tick(f"{road}: passive")
        for m in models:
            open_runs[road][m["abbreviation"]] = simulate(car, m["damper"], roads[road], duration=duration,
                                                          dt=STEP, command=m["command"])
            tick(f"{road}: {m['abbreviation']} at {m['command']:g} {m['unit']}".rstrip())
        # an independent check of the physics: the passive car with its linear
        # damping raised by Spencer's viscous c0 at the constant command
        open_runs[road]["linear"] = simulate(car, load_damper("passive").with_values(c=_linear_equivalent(car, mbwm)),
                                             roads[road], duration=duration, dt=STEP)
        tick(f"{road}: linear equivalent")
    closed_runs: dict = {}
    random_runs: list = []
    for road in ("bump", "step", "random"):
        for k, surface in enumerate(roads[road] if road == "random" else [roads[road]]):
            runs = {}
            for label, (law, damper) in laws.items():
                runs[label] = closed_loop(car, damper, law, surface, duration=duration, period=STEP)
                tick(f"{road}{f' seed {k}' if road == 'random' else ''}: {law.name}")
            if road != "random" or k == 0:  # the figures draw seed 0; of the others only the metrics are kept
                closed_runs[road] = runs
            if road == "random":
                random_runs.append({label: dict(r.metrics) for label, r in runs.items()})
    loops: dict = {}
    for m, c in loop_plan:
        loops.setdefault(m["abbreviation"], []).append(
            loop(m["damper"], LOOP_AMPLITUDE, LOOP_FREQUENCY, c))
        tick(f"loop: {m['abbreviation']} at {c:g} {m['unit']}".rstrip())

    ctx = _Context(car, duration, roads, models, open_runs, closed_runs, random_runs, switches)
    tables = (_table_5_1(ctx, missing), _table_5_2(ctx), _table_5_3(ctx))
    return ThesisReport(
        tables=tables,
        models=[{k: v for k, v in m.items() if k != "damper"} for m in models],
        missing=tuple(missing), flags=tuple(_flags(ctx)), settings=_settings(ctx, laws),
        runs=_runs(open_runs, closed_runs, random_runs, loops, laws), wall_time=time.perf_counter() - wall,
        series=_series(ctx, loops)), done[0]


# -- the roads' switches -----------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class TwoSineBump(Road):
    """Section 4.2's bump as the thesis builds it: two sine waves, the second delayed.

    ``z_r = h sin(w t)`` from ``t = 0``, plus ``h sin(w (t - d))`` from
    ``t = d``. With ``d`` half the period (``pi / w`` = 0.5 s at the
    thesis's 2 pi rad/s) the second cancels the first after one half-sine:
    the library's :func:`~mrsuspension.roads.bump`. With any other delay
    the sum after ``d`` is a wave ``2 h cos(w d / 2) sin(w (t - d / 2))``
    that never ends: 7.2 mm at 1 Hz for the thesis's printed 0.523 s.

    Parameters
    ----------
    height : float
        Amplitude ``h`` of each wave [m].
    delay : float
        Delay ``d`` of the second wave [s].
    frequency : float
        ``w`` [rad/s].
    """

    height: float = 0.05
    delay: float = THESIS_BUMP_DELAY
    frequency: float = 2 * math.pi
    name: str = "bump"
    breakpoints: tuple = field(init=False)

    def __post_init__(self):
        positive_number("bump_delay", self.delay, "s")
        object.__setattr__(self, "breakpoints", (0.0, float(self.delay)))

    def pieces(self, t):
        h, w, d = self.height, self.frequency, self.delay
        zero = 0 * t
        first = (h * ca.sin(w * t), h * w * ca.cos(w * t))
        return [(zero, zero), first,
                (first[0] + h * ca.sin(w * (t - d)), first[1] + h * w * ca.cos(w * (t - d)))]

    def residual(self) -> float:
        """Amplitude [m] of the wave left after the delay (0 for half a period)."""
        return abs(2 * self.height * math.cos(self.frequency * self.delay / 2))

    def final_height(self):
        # a wave that never ends has no height to settle at: no settling time
        return 0.0 if self.residual() <= 1e-9 * abs(self.height) else math.nan

    def describe(self):
        tail = (f", leaving a {self.residual() * 1e3:.1f} mm wave at {self.frequency / (2 * math.pi):g} Hz for ever"
                if not math.isfinite(self.final_height()) else "")
        hz = self.frequency / (2 * math.pi)
        return f"bump: two {self.height:g} m sine waves of {hz:g} Hz, the second delayed by {self.delay:g} s{tail}"


@dataclass(frozen=True, eq=False)
class RampStep(Road):
    """A step of ``height`` [m] climbed at a constant rate over ``rise`` [s] from ``time`` [s]."""

    height: float = 0.05
    time: float = 0.5
    rise: float = SENSITIVITY_STEP_RISE
    name: str = "step"
    breakpoints: tuple = field(init=False)

    def __post_init__(self):
        positive_number("step_rise", self.rise, "s")
        object.__setattr__(self, "breakpoints", (float(self.time), float(self.time + self.rise)))

    def pieces(self, t):
        zero = 0 * t
        rate = self.height / self.rise
        return [(zero, zero), (rate * (t - self.time), zero + rate), (zero + self.height, zero)]

    def final_height(self):
        return float(self.height)

    def describe(self):
        return f"step {self.height:g} m from t = {self.time:g} s, rising over {self.rise * 1e3:g} ms"


def _on_grid(name: str, value, zero_allowed: bool) -> float:
    """``value`` [s] on the millisecond grid: a road breakpoint must fall on a
    sample of the closed loop."""
    v = finite_number(name, value, "s")
    if not (v >= 0 if zero_allowed else v > 0) or v > 2.0:
        what = "0 (an ideal step) or a positive number" if zero_allowed else "a positive number"
        raise BadInput(f"{name} must be {what} of s up to 2 (the thesis's bump and step last under a second), "
                       f"got {value!r}"[:300])
    n = round(v / STEP)
    if abs(n * STEP - v) > 1e-9 * max(1.0, v) or (n < 1 and not zero_allowed):
        raise BadInput(f"{name} must be a whole number of {STEP * 1e3:g} ms steps [s] (a road breakpoint falls "
                       f"on a control sample), got {value!r}"[:300])
    return n * STEP


def check_switches(*, seeds=DEFAULT_SEEDS, parallel_damping=None, step_rise=0.0, bump_delay=HALF_PERIOD) -> dict:
    """The sensitivity switches of :func:`reproduce`, checked before any work.

    Parameters
    ----------
    seeds : int
        Number of random-road seeds, 0 .. seeds - 1 (1 to 100).
    parallel_damping : bool or None
        ``True``: the MR damper beside the car's ``C_b`` (thesis eq. 3.2c);
        ``False``: it replaces ``C_b``; ``None``: the car's setting.
    step_rise : float
        Rise time of the step [s]: 0 for the thesis's ideal step, else a
        whole number of milliseconds up to 2 s.
    bump_delay : float
        Delay of the bump's second sine wave [s], a whole number of
        milliseconds up to 2 s: 0.5 for the exact half-sine, 0.523 as the
        thesis prints it.

    Returns
    -------
    dict
        The checked values (``step_rise`` and ``bump_delay`` rounded to
        the millisecond grid).

    Raises
    ------
    BadInput, BadType
        A value out of range or of the wrong type, naming the argument.
    """
    n = bounded_integer("seeds", seeds, 1, 100, "each seed is three closed-loop runs")
    if parallel_damping is not None and not isinstance(parallel_damping, (bool, np.bool_)):
        raise BadType(f"parallel_damping must be True (the MR damper beside C_b, eq. 3.2c), False (it replaces "
                      f"C_b) or None (the car's setting), got {parallel_damping!r}"[:300])
    rise = _on_grid("step_rise", step_rise, True)
    delay = _on_grid("bump_delay", bump_delay, False)
    return {"seeds": n, "parallel_damping": None if parallel_damping is None else bool(parallel_damping),
            "step_rise": rise, "bump_delay": delay}


def _roads(switches: dict) -> dict:
    """The chapter's roads under the switches (the library's bump and step by default)."""
    delay, rise = switches["bump_delay"], switches["step_rise"]
    return {"bump": bump() if abs(delay - HALF_PERIOD) < 1e-12 else TwoSineBump(delay=delay),
            "step": step() if rise == 0 else RampStep(rise=rise),
            "random": [random_road(seed) for seed in range(switches["seeds"])]}


# -- setting up ------------------------------------------------------------------------

#: Road runs the chapter makes and keeps (bump and step without control for
#: each model and the passive car, three controllers on three roads), an
#: upper bound for the memory estimate.
_RUNS_KEPT = 2 * (2 + 8) + 9

def _linear_equivalent(car: QuarterCar, mbwm: dict) -> float:
    """Viscous damping [N s/m] of the car with Spencer's damper at the constant
    command, its hysteresis left out: ``C_b`` (if it stays) + c0a + c0b u."""
    p = mbwm["damper"].parameters.valuesdict()
    c_b = car.parameters.valuesdict()["c_b"] if car.parallel_damping else 0.0
    return c_b + p["c0a"] + p["c0b"] * mbwm["command"]


#: Values each run keeps per sample, at most (states, signals, command).
_VALUES_PER_RUN = 25


def check_duration(duration) -> float:
    """The length of each road run [s] (``None``: :data:`DEFAULT_DURATION`),
    a whole number of steps, whose runs fit in memory; :class:`BadInput`
    or ``MemoryError`` before any work otherwise."""
    d = positive_number("duration", DEFAULT_DURATION if duration is None else duration, "s")
    if d / STEP > MAX_PERIODS:
        raise BadInput(f"duration must be at most {MAX_PERIODS * STEP:g} s ({MAX_PERIODS:.0e} steps of "
                       f"{STEP * 1e3:g} ms), got {d:g} s")
    n = round(d / STEP)
    if n < 1 or abs(n * STEP - d) > 1e-9 * max(1.0, d):
        raise BadInput(f"duration must be a whole number of {STEP * 1e3:g} ms steps, got {duration!r} s")
    refuse_memory(_RUNS_KEPT * estimate_memory(n, _VALUES_PER_RUN),
                  f"the chapter's {_RUNS_KEPT} runs of {d:g} s each, kept for its tables and figures",
                  f"give a shorter duration (default {DEFAULT_DURATION:g} s)")
    return d


def _thesis_models() -> tuple[list[dict], list[MissingModel]]:
    """The thesis's models that have a preset (with the damper and its
    constant command), and those that do not (with why)."""
    presets = [p for p in list_presets() if p.kind == "damper"]
    found, missing = [], []
    for tm in THESIS_MODELS:
        have = sorted((p for p in presets if p.model == tm.catalogue),
                      key=lambda p: (p.name not in tm.preferred, p.name))
        usable = [p for p in have if load_damper(p.name).command.kind in ("voltage", "none")]
        if not usable:
            # a preset fitted to other data (the measured sine tests, commanded in
            # amperes) is another damper, not the thesis's: say so, and do not run it
            other = [p.name for p in have]
            tail = (f"; the preset{'s' if len(other) > 1 else ''} {', '.join(repr(n) for n in other)} "
                    f"{'are' if len(other) > 1 else 'is'} fitted to other measurements and commanded by a current: "
                    f"not the thesis's damper") if other else ""
            missing.append(MissingModel(tm.abbreviation, tm.name, tm.catalogue,
                                        (tm.missing or "no preset with published or fitted parameters yet") + tail))
            continue
        have = usable
        damper = load_damper(have[0].name)
        kind = damper.command.kind
        if kind == "voltage":
            command, note = CONSTANT_COMMAND, f"constant {CONSTANT_COMMAND:g} V"
        elif kind == "none":
            # a model without a command law: its parameters are the setting (the
            # thesis set the Bingham fc by hand, Table 4-1)
            command = 0.0
            note = ("no command law: its parameters are the thesis's setting for the constant-voltage runs ("
                    + ", ".join(f"{k} = {v:g}" for k, v in damper.parameters.valuesdict().items()) + ", SI)")
        else:
            missing.append(MissingModel(tm.abbreviation, tm.name, tm.catalogue,
                                        f"preset {have[0].name!r} takes a {kind}, not the thesis's voltage"))
            continue
        found.append({"abbreviation": tm.abbreviation, "name": tm.name, "catalogue": tm.catalogue,
                      "preset": have[0].name, "command": command, "unit": damper.command.unit,
                      "command_range": damper.command.describe(), "note": note, "damper": damper})
    return found, missing


def _loop_commands(model: dict) -> list[float]:
    """Fig. 5-4's 1.5 V and Fig. 5-5's commands within the model's identified range
    (the loops are of the model, not of an extrapolation)."""
    spec = model["damper"].command
    if spec.kind == "none":
        return [0.0]
    cmds = [c for c in LOOP_COMMANDS if not spec.identified or spec.min <= c <= spec.max]
    return sorted(set(cmds) | {model["command"]})


@dataclass
class _Context:
    car: QuarterCar
    duration: float
    roads: dict
    models: list
    open: dict
    closed: dict
    random: list      # one {label: run} per seed of the random road
    switches: dict

    def has(self, abbreviation: str) -> bool:
        return any(m["abbreviation"] == abbreviation for m in self.models)


# -- the tables ------------------------------------------------------------------------

def _value(metrics: dict, name: str, scale: float = 1.0) -> float | None:
    v = metrics.get(name)
    return None if v is None or not math.isfinite(v) else float(v) * scale


def _cell(table: str, column: str, ours, thesis: tuple, reason, spread=None, seeds=None) -> Cell:
    """A cell; ``reason`` is a string or ``reason(cell)`` (called only where
    the cell differs: where they agree, none is needed)."""
    value, text = thesis
    c = Cell(column, ours, value, text, MARGINS[table], None, spread, seeds)
    if not c.differs:
        return c
    return replace(c, reason=reason(c) if callable(reason) else reason)


def _table_5_1(ctx: _Context, missing: list[MissingModel]) -> Table:
    rows = []
    car = ctx.car.parameters.valuesdict()
    why_missing = {m.abbreviation: m.reason for m in missing}
    for tm in THESIS_MODELS:
        ab = tm.abbreviation
        cells = []
        for road in ("bump", "step"):
            thesis = _T51[(ab, road)]
            if not ctx.has(ab):
                cells.append(_cell("5-1", road, None, thesis, f"not run: {why_missing[ab]}"))
                continue
            r = ctx.open[road][ab]
            # a run that ends before the road's last change has no steady state
            # (the metric would still compare the body with the final target)
            over = max(ctx.roads[road].breakpoints, default=0.0) < ctx.duration
            ours = _value(r.metrics, "steady_state_error") if over else None
            cells.append(_cell("5-1", road, ours, thesis, _reason_5_1(ctx, ab, road, r, ours, car)))
        source = (f"z_b(end) - target of a {ctx.duration:g} s simulate run at the model's constant command"
                  if ctx.has(ab) else "not run")
        rows.append(Row(ab, ab, source, tuple(cells)))
    notes = (f"Ours is z_b at the end of the {ctx.duration:g} s run minus its final target (the static "
             f"equilibrium the run started from, raised by the road's final height): the metric "
             f"steady_state_error. The thesis does not say when it read its values.",)
    return Table("5-1", "Steady state error values for the parametric models",
                 "steady-state error of the body, z_b(end) - target", "m", ("bump", "step"), tuple(rows), notes)


def _reason_5_1(ctx, ab, road, r, ours, car) -> str:
    if ours is None:
        surface = ctx.roads[road]
        if not math.isfinite(surface.final_height()):
            return f"the road never comes to rest ({surface.describe()}): no steady state"
        return f"the {ctx.duration:g} s run ends before the {road} disturbance is over: no steady state"
    p = r.parameters
    if "fc" in p:  # a Coulomb element: the body sticks wherever the spring cannot overcome it
        fc = p["fc"] + p.get("fc_b", 0.0) * float(r.signals["command"][0])
        band = fc / car["k_b"]
        return (f"Coulomb stick: the Bingham force holds the body at rest anywhere within +-{band * 1e3:.1f} mm "
                f"(fc / K_b = {fc:g} N / {car['k_b']:g} N/m) of the target, so where it stops depends on its last "
                f"swing (and the smoothed model creeps slowly on), not on the model's accuracy; the thesis's "
                f"value was read off a plot, at a time it does not say")
    ts = _value(r.metrics, "settling_time")
    where = f"{abs(ours) * 1e3:.2f} mm {'below' if ours < 0 else 'above'} the target"
    if ts is None:
        return (f"z_b had not settled to 2 % by the end of the {ctx.duration:g} s run: ours ({where}) is motion "
                f"still under way, not a steady state")
    # the error left at the end is the tail of a decaying swing: its sign is
    # the instant's, so give the range over the run's last second
    z = np.asarray(r["z_b"]) - (float(r["z_b"][-1]) - ours)
    tail = z[np.asarray(r.t) >= r.t[-1] - 1.0]
    lo, hi = float(tail.min()) * 1e3, float(tail.max()) * 1e3
    text = (f"ours, {where}, is the end of a decay still under way at t = {ctx.duration:g} s (2 % settling took "
            f"{ts:.2f} s)")
    if lo < 0 < hi:
        return (text + f": over the run's last second it swings from {lo:.2f} to {hi:.2f} mm, so its sign and size "
                f"are those of the instant it is read, and the thesis does not say when it read its value")
    return (text + f", from {lo:.2f} to {hi:.2f} mm over the last second: less than the line width of a plot of a "
            f"{ctx.roads[road].height * 1e3:g} mm response; the thesis does not say when it read its value")


# Rows of the controlled runs: (our label, run key, how it is set).
_CONTROLLED = (("With control, SFM 2.25 V", "sfm", "modified skyhook + SFM with V_max = 2.25 V (sfm), "
                                                   "within Spencer's identified 0-2.25 V"),
               ("With control, SFM 12 V (thesis)", "sfm-thesis", "modified skyhook + SFM with V_max = 12 V "
                                                                 "(sfm_thesis), the thesis's setting, outside "
                                                                 "the model's 0-2.25 V"))


def _table_5_2(ctx: _Context) -> Table:
    roads = ("bump", "step", "random")
    rows = []
    plan = [("Passive", "Passive", "passive", "closed_loop of the passive car (C_b only)")] + \
           [(label, "Semi-active", key, f"closed_loop, {how}") for label, key, how in _CONTROLLED]
    for label, thesis_row, key, source in plan:
        cells = []
        for road in roads:
            r = ctx.closed[road][key]
            ours = _value(r.metrics, "settling_time")
            cells.append(_cell("5-2", road, ours, _T52[(thesis_row, road)],
                               lambda c, road=road, r=r, key=key: _reason_5_2(ctx, road, r, c, key)))
        rows.append(Row(label, thesis_row, source, tuple(cells)))
    # without control: the thesis's text gives only the improvement (section 5.2.1)
    cells = []
    for road in roads:
        r = ctx.open[road]["MBWM"] if road in ctx.open else None
        ours = _value(r.metrics, "settling_time") if r is not None else None
        base = _value(ctx.open[road]["passive"].metrics, "settling_time") if r is not None else None
        if road == "random":
            reason = None
        elif ours is None:
            reason = f"z_b had not settled to 2 % by the end of the {ctx.duration:g} s run"
        else:
            gain = f", {100 * (base - ours) / base:.0f} % shorter than passive" if base else ""
            reason = (f"not in the thesis's table (a row for comparison{gain}); its text says the settling time "
                      f"improved by up to 50 % (velocity) and 35 % (acceleration) without control")
        cells.append(_cell("5-2", road, ours, _NONE, reason))
    rows.append(Row("Without control, MBWM 1.5 V", None, "simulate at a constant 1.5 V", tuple(cells)))
    notes = ("Ours is the metric settling_time: from the disturbance start (the bump's start at 0 s, the step "
             "at 0.5 s) until z_b stays within 2 % of the reference amplitude (the step height, or the bump's "
             "peak excursion) around its final target. The thesis defines no band or start and read its times "
             "off Fig. 5-6 by hand.",
             "A random road never settles: no settling time, in the thesis ('-') as here.")
    return Table("5-2", "Stabilization time between the passive and semi-active suspension",
                 "settling time of the body (2 % band)", "s", roads, tuple(rows), notes)


def _reason_5_2(ctx, road, r, cell: Cell, key) -> str | None:
    ours = cell.ours
    if road == "random":
        return None
    if ours is None:
        surface = ctx.roads[road]
        if not math.isfinite(surface.final_height()):
            return f"the road never comes to rest ({surface.describe()}): no settling time"
        return f"z_b had not settled to 2 % by the end of the {ctx.duration:g} s run"
    wide = _settling(r.t, r["z_b"], ctx.roads[road], float(r["z_b"][0]), 0.05)
    band = f"{wide:.2f} s in a 5 % band" if wide is not None else "unsettled in a 5 % band"
    start = ctx.roads[road].breakpoints[0]
    since = f" and counts from the step at {start:g} s" if start > 0 else ""
    if cell.contradiction is None:
        text = (f"ours uses a 2 % band ({band}){since}; the thesis states no band or start and read its "
                f"time off a plot by hand")
    else:
        # a factor of two is more than a reading: say which readings close it
        readings = [("in a 5 % band", wide)]
        if start > 0:
            readings += [(f"counted from t = 0 instead of {start:g} s", ours + start),
                         ("in a 5 % band from t = 0", None if wide is None else wide + start)]
        closing = [f"{how} ours is {v:.2f} s" for how, v in readings
                   if v is not None and 0.5 <= v / cell.thesis <= 2]
        passive = _value(ctx.closed[road]["passive"].metrics, "settling_time")
        c, z, zp = _damping(ctx)
        settled = (f"the passive car takes {passive:.2f} s here" if passive is not None else
                   "the passive car has not settled by the end of the run")
        if ours < cell.thesis:
            text = (f"ours is {cell.thesis / ours:.1f} times shorter than the thesis's {cell.thesis:g} s ({settled}): "
                    f"the MR damper {'beside C_b' if ctx.car.parallel_damping else 'in place of C_b'} gives the car "
                    f"{c:g} N s/m of viscous damping alone at {CONSTANT_COMMAND:g} V (damping ratio {z:.2f} against "
                    f"the passive car's {zp:.2f}), which stops the body's swing within about one period. ")
        else:
            text = f"ours is {ours / cell.thesis:.1f} times longer than the thesis's {cell.thesis:g} s ({settled}). "
        if closing:
            text += ("Read differently, the factor closes: " + "; ".join(closing) + " (the thesis states no band or "
                     "start); which reading the thesis used is not known")
        else:
            text += (f"No reading closes it (2 % band{since}: {ours:.2f} s; {band}; counted from t = 0: "
                     f"{ours + start:.2f} s): the cause of the thesis's value is unknown")
    return text + _extrapolated(r) if key == "sfm-thesis" else text


def _damping(ctx) -> tuple[float, float, float]:
    """Viscous damping of the car with Spencer's damper at the constant command
    [N s/m] (:func:`_linear_equivalent`), its damping ratio and the passive car's."""
    car = ctx.car.parameters.valuesdict()
    mbwm = next(m for m in ctx.models if m["abbreviation"] == "MBWM")
    c = _linear_equivalent(ctx.car, mbwm)
    critical = 2 * math.sqrt(car["k_b"] * car["m_b"])
    return c, c / critical, car["c_b"] / critical


def _extrapolated(r) -> str:
    n = int(r.metrics.get("command_range_violations", 0))
    if not n:
        return ""
    return (f"; and the command reaches {r.metrics['command_max']:g} V on {n} of {r.t.size - 1} samples, "
            f"outside the 0-2.25 V Spencer's model was identified for (an extrapolation)")


def _table_5_3(ctx: _Context) -> Table:
    roads = ("bump", "step", "random")
    columns = tuple(f"{q}/{road}" for q in _QUANTITIES for road in roads)
    peaks = {"displacement": "body_displacement_peak", "velocity": "body_velocity_peak",
             "acceleration": "body_acceleration_peak"}
    rows = []
    open_rows = [("Without control, MBWM 1.5 V", "Without controle", "MBWM")]
    if ctx.has("SBM"):
        open_rows.append(("Without control, SBM", None, "SBM"))
    for label, thesis_row, ab in open_rows:
        cells = []
        for col in columns:
            q, road = col.split("/")
            thesis = _T53[("Without controle", col)] if thesis_row else _NONE
            if road not in ctx.open:  # the thesis ran no random road without control (Figs. 5-1 to 5-3)
                cells.append(_cell("5-3", col, None, thesis, None))
                continue
            base, other = ctx.open[road]["passive"].metrics, ctx.open[road][ab].metrics
            ours = _decrease(base, other, peaks[q])
            cells.append(_cell("5-3", col, ours, thesis,
                               lambda c, q=q, road=road, base=base, other=other, thesis_row=thesis_row:
                               _reason_5_3(ctx, q, road, c, thesis_row, base, other, None)))
        rows.append(Row(label, thesis_row, f"simulate: {ab} at its constant command against the passive car",
                        tuple(cells)))
    for label, key, how in _CONTROLLED:
        cells = []
        for col in columns:
            q, road = col.split("/")
            thesis = _T53[("With controle", col)]
            run = ctx.closed[road][key]
            base = ctx.closed[road]["passive"].metrics
            if road == "random":
                # each seed against the passive car on the same seed, then the spread over seeds
                per_seed = [_decrease(seed["passive"], seed[key], peaks[q]) for seed in ctx.random]
                ours, spread = interval(per_seed)
                ours, spread = _finite(ours), _finite(spread)
                seeds = sum(v is not None for v in per_seed)
            else:
                ours, spread, seeds = _decrease(base, run.metrics, peaks[q]), None, None
            cells.append(_cell("5-3", col, ours, thesis,
                               lambda c, q=q, road=road, base=base, run=run, key=key:
                               _reason_5_3(ctx, q, road, c, "With controle", base, run.metrics, run,
                                           [_decrease(seed["passive"], seed[key], peaks[q]) for seed in ctx.random]),
                               spread, seeds))
        rows.append(Row(label, "With controle", f"closed_loop: {how}, against the passive car", tuple(cells)))
    c0a = next(m for m in ctx.models if m["abbreviation"] == "MBWM")["damper"].parameters.valuesdict()["c0a"]
    notes = ("Ours is the decrease of the peak, 100 (passive - semi-active) / passive, of |z_b - z_b,eq|, "
             "|z_b'| and |z_b''| (metrics body_displacement_peak, body_velocity_peak, body_acceleration_peak), "
             "the thesis's 'difference between the highest response' of the two; negative is an increase.",
             "The thesis's 'without control' row does not say which model it is; ours is the modified Bouc-Wen "
             "model it goes on with (SBM below for comparison). It ran no random road without control.",
             f"The random column is the mean over {len(ctx.random)} seeds (0-{len(ctx.random) - 1}) of each seed's "
             f"decrease against the passive car on the same seed, ± the half-width of its 95 % t-interval: one "
             f"seed's peak is one sample of a random quantity.",
             (f"The MR damper's force adds to the car's C_b (thesis eq. 3.2c) and Spencer's model has "
              f"c0a = {c0a:g} N s/m of viscous damping even at 0 V, so the semi-active car is always damped more "
              f"than the passive one: it can lower the body's swing but passes more force to the body on sharp "
              f"inputs." if ctx.car.parallel_damping else
              f"Sensitivity setting: the MR damper replaces the car's C_b (the thesis's eq. 3.2c keeps it); "
              f"Spencer's model still has c0a = {c0a:g} N s/m of viscous damping at 0 V, more than C_b's "
              f"{ctx.car.parameters.valuesdict()['c_b']:g} N s/m."))
    return Table("5-3", "The value of damping in semi-active suspension",
                 "decrease of the peak against the passive car", "%", columns, tuple(rows), notes)


def _decrease(base: dict, other: dict, name: str) -> float | None:
    b, o = _value(base, name), _value(other, name)
    if b is None or o is None or b == 0:
        return None
    return 100.0 * (b - o) / b


def _reason_5_3(ctx, q, road, cell: Cell, thesis_row, base: dict, other: dict, run, per_seed=()) -> str | None:
    """Why our decrease differs from the thesis's (``base``, ``other``: the
    passive and the semi-active run's metrics; ``run``: the closed loop, if
    any; ``per_seed``: the random road's decrease on each seed)."""
    ours, thesis, kind = cell.ours, cell.thesis, cell.contradiction
    if thesis_row is None:
        return "not in the thesis's table, whose 'without control' row names no model: shown for comparison"
    if ours is None:
        return "not computed: the passive peak is zero"
    peak = _PEAKS[q]
    if road == "random":
        inside = (cell.spread is not None and abs(thesis - ours) <= cell.spread)
        each = ", ".join("-" if v is None else f"{v:.0f}" for v in per_seed)
        spread = (f"{ours:.0f} ± {cell.spread:.0f} % (mean and 95 % interval over {cell.seeds} seeds, each against "
                  f"the passive car on the same seed: {each} %)" if cell.spread is not None else
                  f"{ours:.0f} % (one seed)")
        text = (f"the thesis prints no amplitudes or frequencies for its random road (eq. 4.1), so its road cannot "
                f"be rebuilt; ours ({ctx.roads['random'][0].describe().rsplit(', seed', 1)[0]}) gives {spread}, "
                f"and the thesis's {thesis:g} % is {'inside' if inside else 'outside'} that interval")
        if kind and not inside:
            text += ": on this road the contradiction is not noise; its cause is unknown"
    elif thesis_row == "Without controle" and q == "acceleration":
        text = ("the thesis's own text says the body acceleration did not decrease at constant voltage and that "
                "its settling time improved by 35 % (section 5.2.1): the table's value reads as that settling-time "
                "gain, not a decrease of the peak")
        if road == "step":
            text += "; " + _more_damping(ctx, q)
    elif road == "step" and q != "displacement" and ours < 0:
        text = ("ours is an increase, and it is what more damping does on a step: " + _more_damping(ctx, q)
                + "; the cause of the thesis's decrease is unknown (sensitivity=True tries the switches)")
    elif q == "displacement" and road == "step":
        # the thesis calls x_t the 'damping overshoot': on a step that is the
        # swing past the final height, not the peak
        alt = _decrease(base, other, "overshoot")
        height = ctx.roads["step"].final_height()
        if alt is not None and kind is not None and 0.5 <= alt / thesis <= 2:
            text = (f"the thesis calls this value the decrease of the 'damping overshoot' (section 5.2.2): measured "
                    f"on the overshoot past the final {height * 1e3:g} mm (metric overshoot) ours is {alt:.0f} %, "
                    f"near its {thesis:g} %, where the decrease of the whole peak is {ours:.0f} %")
        else:
            text = ("the thesis read its percentages off its plots by hand; ours are computed peaks of runs of the "
                    "thesis's settings" if kind is None else
                    f"ours is {ours:.0f} % from computed peaks of the thesis's settings; neither the peak nor the "
                    f"overshoot comes within a factor of two of the thesis's {thesis:g} %: the cause is unknown")
            if alt is not None:
                text += (f" (measured on the overshoot past the final {height * 1e3:g} mm, metric overshoot, ours "
                         f"is {alt:.0f} %)")
    elif thesis_row == "Without controle" and kind is not None:
        # the row names no model, and the thesis's text gives a range 'depending on the model used'
        sbm = (_decrease(ctx.open[road]["passive"].metrics, ctx.open[road]["SBM"].metrics, peak)
               if ctx.has("SBM") else None)
        if sbm is not None and abs(sbm - thesis) <= MARGINS["5-3"]:
            text = (f"the thesis's row names no model and its text gives this decrease 'depending on the model "
                    f"used' (section 5.2.1): with the simple Bingham model (SBM) ours is {sbm:.0f} %, within "
                    f"{MARGINS['5-3']:g} % of its {thesis:g} %")
        else:
            text = ("the thesis's row names no model; neither of the models run comes within a factor of two of "
                    "its value: the cause is unknown")
    elif road == "bump" and run is not None and kind == "sign" and run.controller.damper.name == "sfm-thesis":
        held = _decrease(base, ctx.closed[road]["sfm"].metrics, peak)
        text = (f"the extrapolated 12 V command is the difference: the same law held to Spencer's 2.25 V gives "
                f"{held:.0f} % here; 12 V makes the damper's linear laws pass far more force to the body on the bump")
    elif kind is not None:
        how = "the opposite sign of" if kind == "sign" else "less than half or more than twice"
        text = (f"ours is {ours:.0f} % from computed peaks of the thesis's settings, {how} the thesis's; the cause "
                f"is unknown (the sensitivity runs, sensitivity=True, show the switches that change it)")
    else:
        text = ("the thesis read its percentages off its plots by hand; ours are computed peaks of runs of the "
                "thesis's settings")
    return text + _extrapolated(run) if run is not None and run.controller.damper.name == "sfm-thesis" else text


_PEAKS = {"displacement": "body_displacement_peak", "velocity": "body_velocity_peak",
          "acceleration": "body_acceleration_peak"}


def _more_damping(ctx, q) -> str:
    """The independent check: the passive car with its damping raised, no MR
    model, on the same step."""
    c, z, zp = _damping(ctx)
    lin = _decrease(ctx.open["step"]["passive"].metrics, ctx.open["step"]["linear"].metrics, _PEAKS[q])
    return (f"the passive car with its linear damping raised from C_b = "
            f"{ctx.car.parameters.valuesdict()['c_b']:g} to {c:g} N s/m (damping ratio {zp:.2f} to {z:.2f}, the "
            f"viscous part of Spencer's damper at {CONSTANT_COMMAND:g} V "
            f"{'added' if ctx.car.parallel_damping else 'in its place'}, "
            f"no MR model) changes the peak {q} on the step by {-lin:+.0f} %: damping passes the step's force to "
            f"the body")


def _settling(t, z_b, road, z_b_eq: float, band: float) -> float | None:
    """Settling time [s] of ``z_b`` into ``band`` (a fraction) of the reference
    amplitude, as the metric ``settling_time`` defines it (which is band 0.02)."""
    ref = transient_reference(road, z_b_eq, float(road.height_before(float(t[0]))), float(t[0]))
    if ref is None:
        return None
    amplitude = abs(ref["height"]) if ref["height"] != 0 else float(np.max(np.abs(z_b - ref["target"])))
    if not amplitude > 0 or t[-1] < ref["start"]:
        return None
    v = settling_time(t, z_b, ref["target"], amplitude, ref["start"], band)
    return None if not math.isfinite(v) else v


# -- flags, settings, runs ---------------------------------------------------------------

def _flags(ctx: _Context) -> list[str]:
    out = []
    worst = [(road, ctx.closed[road]["sfm-thesis"]) for road in ctx.closed]
    counts = ", ".join(f"{road}{' seed 0' if road == 'random' else ''} "
                       f"{int(r.metrics['command_range_violations'])} of {r.t.size - 1}" for road, r in worst)
    out.append(f"The SFM as the thesis set it (sfm_thesis, V_max = 12 V) drives Spencer's model outside the "
               f"0-2.25 V it was identified for (samples above 2.25 V: {counts}): the rows 'SFM 12 V (thesis)' "
               f"are extrapolations of its linear voltage laws. The rows 'SFM 2.25 V' stay within the range.")
    for m in ctx.models:
        if m["damper"].command.kind == "none":
            out.append(f"{m['abbreviation']} ({m['preset']}) takes no command: it runs with its preset's "
                       f"parameters where the thesis applied 1.5 V (the thesis set its Coulomb force by hand), and "
                       f"Fig. 5-5 (a) shows its single loop.")
    shift = (ctx.open["bump"]["MBWM"].equilibrium["states"]["z_b"]
             - ctx.open["bump"]["passive"].equilibrium["states"]["z_b"])
    out.append(f"Displacements are from each run's static equilibrium: Spencer's accumulator force "
               f"k1 (x - x0) shifts the body's by {shift * 1e3:.1f} mm, which is not motion.")
    out.append("Figure numbers follow the captions in the chapter's text; its list of figures numbers them one "
               "higher from the acceleration figure on.")
    return out


def _settings(ctx: _Context, laws: dict) -> dict:
    sky = laws["sfm"][0].parameter_values()
    return {"car": {"name": ctx.car.name, "parameters": ctx.car.parameters.valuesdict(), "tyre": ctx.car.tyre},
            "dampers": {m["preset"]: {"model": m["catalogue"], "command": m["command_range"],
                                      "parameters": m["damper"].parameters.valuesdict()} for m in ctx.models},
            "roads": {k: (f"{r[0].describe().rsplit(', seed', 1)[0]}, seeds 0-{len(r) - 1}" if k == "random"
                          else r.describe()) for k, r in ctx.roads.items()},
            "switches": dict(ctx.switches),
            "linear_equivalent": _damping(ctx)[0],
            "duration": ctx.duration, "step": STEP, "constant_command": CONSTANT_COMMAND,
            "controller": {"c_sky": sky["c_sky"], "alpha": sky["alpha"],
                           "sfm": laws["sfm"][0].parameter_values(),
                           "sfm_thesis": laws["sfm-thesis"][0].parameter_values()},
            "loops": {"amplitude": LOOP_AMPLITUDE, "frequency": LOOP_FREQUENCY, "commands": list(LOOP_COMMANDS)},
            "margins": dict(MARGINS)}


def _sensitivity(base: ThesisReport, others: dict) -> dict:
    """Each contradiction of ``base`` with the thesis, and what becomes of it
    in each of ``others`` (``{variant name: ThesisReport}``)."""
    out = []
    for t in base.tables:
        if t.number == "5-1":  # tenths of a millimetre read off a plot: not a percentage to flip
            continue
        for r in t.rows:
            for c in r.cells:
                if c.contradiction is None:
                    continue
                under = {}
                for name, other in others.items():
                    v = other.table(t.number).row(r.label).cell(c.column)
                    under[name] = {"ours": _finite(v.ours), "spread": _finite(v.spread), "kind": v.contradiction,
                                   "survives": None if v.ours is None else v.contradiction is not None}
                out.append({"table": t.number, "row": r.label, "column": c.column, "kind": c.contradiction,
                            "unit": t.unit, "ours": _finite(c.ours), "spread": _finite(c.spread),
                            "thesis": c.thesis, "thesis_text": c.thesis_text, "under": under})
    summary = {name: {"survive": sum(x["under"][name]["survives"] is True for x in out),
                      "gone": sum(x["under"][name]["survives"] is False for x in out),
                      "no value": sum(x["under"][name]["survives"] is None for x in out),
                      "switches": {k: v for k, v in other.settings["switches"].items()
                                   if v != base.settings["switches"][k]}}
               for name, other in others.items()}
    # what a switch brings that the base run does not have: new contradictions, values lost
    for name, other in others.items():
        new, lost = [], []
        for t in base.tables:
            if t.number == "5-1":
                continue
            for r in t.rows:
                for c in r.cells:
                    v = other.table(t.number).row(r.label).cell(c.column)
                    where = f"{t.number} {r.label}, {c.column}"
                    if c.contradiction is None and v.contradiction is not None:
                        new.append(f"{where}: {_fmt(v.ours, t.unit)} against the thesis's {c.thesis_text} "
                                   f"({v.contradiction})")
                    elif c.ours is not None and v.ours is None:
                        lost.append({"cell": where, "reason": v.reason})
        summary[name].update(new=new, lost=lost)
    robust = [x for x in out if all(u["survives"] for u in x["under"].values())]
    return {"variants": summary, "contradictions": out, "robust": len(robust)}


def _sensitivity_note(item: dict) -> str:
    """One cell's fate under the switches, for its reason."""
    def value(u):
        if u["ours"] is None:
            return "no value"
        return _fmt(u["ours"], item["unit"]) + (f" ± {_fmt(u['spread'], item['unit'])}" if u["spread"] else "")
    kept = [f"{n} ({value(u)})" for n, u in item["under"].items() if u["survives"]]
    gone = [f"{n} ({value(u)})" for n, u in item["under"].items() if u["survives"] is False]
    none = [n for n, u in item["under"].items() if u["survives"] is None]
    parts = []
    if kept:
        parts.append("survives " + ", ".join(kept))
    if gone:
        parts.append("gone with " + ", ".join(gone))
    if none:
        parts.append("no value with " + ", ".join(none))
    return "sensitivity: " + "; ".join(parts)


def _annotate(report: ThesisReport) -> None:
    """Add each contradiction's fate under the switches to its reason."""
    fate = {(x["table"], x["row"], x["column"]): _sensitivity_note(x) for x in report.sensitivity["contradictions"]}
    tables = []
    for t in report.tables:
        rows = []
        for r in t.rows:
            cells = tuple(replace(c, reason=f"{c.reason}; {fate[(t.number, r.label, c.column)]}")
                          if (t.number, r.label, c.column) in fate else c for c in r.cells)
            rows.append(replace(r, cells=cells))
        tables.append(replace(t, rows=tuple(rows)))
    report.tables = tuple(tables)


def _runs(open_runs, closed_runs, random_runs, loops, laws) -> dict:
    out = {}
    for road, runs in open_runs.items():
        for label, r in runs.items():
            out[f"open/{road}/{label}"] = dict(r.metrics)
    named = [(road, {label: r.metrics for label, r in closed_runs[road].items()}) for road in ("bump", "step")]
    named += [(f"random-seed{k}", runs) for k, runs in enumerate(random_runs)]
    for road, runs in named:
        for label, metrics in runs.items():
            out[f"closed/{road}/{laws[label][0].name if label != 'passive' else 'passive'}"] = dict(metrics)
    for ab, lps in loops.items():
        for lp in lps:
            out[f"loop/{ab}/{lp.command:g}"] = {"force_min": lp.force_min, "force_max": lp.force_max,
                                               "energy_per_cycle": lp.energy()}
    return out


def _series(ctx: _Context, loops: dict) -> dict:
    """What the figures draw: displacements from each run's start equilibrium [m],
    velocities [m/s], accelerations [m/s^2], commands [V], forces [N]."""
    def body(t, z_b, v_b, a_b, z0):
        return {"t": np.asarray(t), "displacement": np.asarray(z_b) - z0, "velocity": np.asarray(v_b),
                "acceleration": np.asarray(a_b)}
    open_s = {road: {label: body(r.t, r["z_b"], r["v_b"], r["body_acceleration"],
                                 float(r.equilibrium["states"]["z_b"])) for label, r in runs.items()}
              for road, runs in ctx.open.items()}
    closed_s = {}
    for road, runs in ctx.closed.items():
        closed_s[road] = {}
        for label, r in runs.items():
            s = body(r.t, r["z_b"], r["v_b"], r["body_acceleration"], float(r["z_b"][0]))
            s.update(command=np.asarray(r["command"]), force=np.asarray(r["mr_force"]))
            closed_s[road][label] = s
    return {"open": open_s, "closed": closed_s,
            "loops": {ab: [(lp.command, lp.v, lp.force) for lp in lps] for ab, lps in loops.items()},
            "units": {m["abbreviation"]: m["unit"] for m in ctx.models},
            "missing": {m.abbreviation: (NO_PARAMETERS if m.missing else "no preset")
                        for m in THESIS_MODELS if not ctx.has(m.abbreviation)},
            "command": {m["abbreviation"]: m["command"] for m in ctx.models}}


def _finite(v):
    return None if v is None or not math.isfinite(v) else float(v)


# -- text and Markdown -------------------------------------------------------------------

def _fmt(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    if unit == "m":
        return f"{v:.1e}"
    if unit == "s":
        return f"{v:.2f}"
    return f"{v:.0f}"


def _switches_text(sw: dict) -> str:
    return "; ".join([
        "MR damper beside C_b (eq. 3.2c)" if sw["parallel_damping"] else "MR damper in place of C_b",
        "ideal step" if sw["step_rise"] == 0 else f"step rising over {sw['step_rise'] * 1e3:g} ms",
        ("bump delay 0.5 s (an exact half-sine)" if abs(sw["bump_delay"] - HALF_PERIOD) < 1e-12
         else f"bump delay {sw['bump_delay']:g} s"),
        f"random road seeds 0-{sw['seeds'] - 1}"])


def _sensitivity_lines(sens: dict, markdown: bool) -> list[str]:
    names = list(sens["variants"])
    title = "Sensitivity: which contradictions with the thesis survive each switch"
    intro = ("A contradiction is a value of ours of the opposite sign to the thesis's (sign), or less than half or "
             "more than twice it (factor), beyond the table's margin and, on the random road, outside our 95 % "
             "interval over seeds (Tables 5-2 and 5-3). Each switch is run alone, everything else as above.")

    def value(u, unit):
        if u["ours"] is None:
            return "no value"
        spread = f" ± {_fmt(u['spread'], unit)}" if u["spread"] else ""
        return f"{_fmt(u['ours'], unit)}{spread} {u['kind'] or 'gone'}"
    rows = [[f"{x['table']} {x['row']}, {x['column']}", value(x, x["unit"]), x["thesis_text"],
             *(value(x["under"][n], x["unit"]) for n in names)] for x in sens["contradictions"]]
    head = ["cell", "ours", "thesis", *names]
    tail = []
    for n, v in sens["variants"].items():
        line = f"{n}: {v['survive']} survive, {v['gone']} gone" + (f", {v['no value']} without a value"
                                                                 if v["no value"] else "")
        if v["new"]:
            line += "; new: " + "; ".join(v["new"])
        why: dict = {}
        for x in v["lost"]:
            why.setdefault(x["reason"], []).append(x["cell"])
        for reason, cells in why.items():
            line += f"; no value ({reason or 'not computed'}): " + ", ".join(cells)
        tail.append(line)
    tail.append(f"Robust (survive every switch): {sens['robust']} of {len(rows)}.")
    if markdown:
        return [f"## {title}", "", intro, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head),
                *("| " + " | ".join(r) + " |" for r in rows), "", *(f"- {line}" for line in tail)]
    widths = [max(len(h), *(len(r[j]) for r in rows)) + 2 if rows else len(h) + 2 for j, h in enumerate(head)]
    return [title, f"  {intro}", "  " + "".join(h.ljust(w) for h, w in zip(head, widths)),
            *("  " + "".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows), *(f"  {line}" for line in tail)]


def _ours(cell: Cell, unit: str) -> str:
    """Our value, with its 95 % interval over seeds where it has one."""
    text = _fmt(cell.ours, unit)
    return text if cell.spread is None or cell.ours is None else f"{text} ± {_fmt(cell.spread, unit)}"


def _groups(t: Table) -> list[tuple[str, list[str]]]:
    """Columns grouped by the part before '/' (one group of all for ungrouped tables)."""
    out: dict[str, list[str]] = {}
    for c in t.columns:
        g = c.split("/")[0] if "/" in c else ""
        out.setdefault(g, []).append(c)
    return list(out.items())


def _reasons(t: Table) -> list[str]:
    """One line per row and reason: the columns it holds for."""
    lines = []
    for r in t.rows:
        by_reason: dict[str, list[str]] = {}
        for c in r.cells:
            if c.reason:
                by_reason.setdefault(c.reason, []).append(c.column)
        lines += [f"{r.label} ({', '.join(cols)}): {why}." for why, cols in by_reason.items()]
    return lines


def _table_text(t: Table) -> list[str]:
    out = [f"Table {t.number}: {t.title}",
           f"  {t.quantity} [{t.unit}]: ours / thesis; * differs by more than {_fmt(t.margin, t.unit)} {t.unit}"]
    w = max(len(r.label) for r in t.rows) + 2
    for group, cols in _groups(t):
        if group:
            out.append(f"  {group}")
        cells = [[f"{_ours(r.cell(c), t.unit)} / {r.cell(c).thesis_text or '(none)'}"
                  + (" *" if r.cell(c).differs else "") for c in cols] for r in t.rows]
        widths = [max(len(c.split("/")[-1]), *(len(row[j]) for row in cells)) + 2 for j, c in enumerate(cols)]
        out.append("  " + " " * w + "".join(c.split("/")[-1].ljust(widths[j]) for j, c in enumerate(cols)))
        for r, row in zip(t.rows, cells):
            out.append("  " + r.label.ljust(w) + "".join(v.ljust(widths[j]) for j, v in enumerate(row)))
    out += [f"  Note: {n}" for n in t.notes]
    out += [f"  - {line}" for line in _reasons(t)]
    return out


def _table_markdown(t: Table) -> list[str]:
    out = [f"## Table {t.number}: {t.title}", "",
           f"{t.quantity} [{t.unit}], ours / thesis (as printed); **bold**: differs by more than "
           f"{_fmt(t.margin, t.unit)} {t.unit}.", ""]
    for group, cols in _groups(t):
        if group:
            out += [f"**{group}**", ""]
        out.append("| row | thesis row | " + " | ".join(c.split("/")[-1] for c in cols) + " |")
        out.append("|---|---|" + "---|" * len(cols))
        for r in t.rows:
            vals = []
            for c in cols:
                cell = r.cell(c)
                v = f"{_ours(cell, t.unit)} / {cell.thesis_text or '(none)'}"
                vals.append(f"**{v}**" if cell.differs else v)
            out.append(f"| {r.label} | {r.thesis_row or '(not in the thesis)'} | " + " | ".join(vals) + " |")
        out.append("")
    out += [f"- {n}" for n in t.notes]
    reasons = _reasons(t)
    if reasons:
        out += ["", "Why they differ:", ""] + [f"- {line}" for line in reasons]
    return out


# -- figures (matplotlib's Agg through Figure, no pyplot: no global state) ----------------

_COLOURS = {"passive": "k", "SBM": "tab:orange", "MBWM": "tab:blue", "sfm": "tab:green", "sfm-thesis": "tab:red"}
_LABELS = {"passive": "passive", "SBM": "SBM (Bingham)", "MBWM": "MBWM 1.5 V", "sfm": "SFM 2.25 V",
           "sfm-thesis": "SFM 12 V (thesis, extrapolated)"}
_QUANTITY = {"displacement": ("body displacement [mm]", 1e3), "velocity": ("body velocity [m/s]", 1.0),
             "acceleration": ("body acceleration [m/s$^2$]", 1.0), "command": ("command [V]", 1.0),
             "force": ("MR damper force [N]", 1.0)}


def _figure(ncols: int, height: float = 3.6, nrows: int = 1):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(4.6 * ncols, height * nrows), layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False, sharex="col")


def _time_panels(series: dict, quantity: str, roads: tuple[str, ...], labels: list[str], title: str,
                 stacked: bool = False):
    """One panel per road; with ``stacked``, one row of panels per label (a
    command of 12 V would hide one of 2.25 V on shared axes)."""
    groups = [[label] for label in labels] if stacked else [labels]
    fig, grid = _figure(len(roads), nrows=len(groups))
    name, scale = _QUANTITY[quantity]
    for i, (axes, group) in enumerate(zip(grid, groups)):
        for k, (ax, road) in enumerate(zip(axes, roads)):
            for label in group:
                s = series[road].get(label)
                if s is None:
                    continue
                if quantity == "command":  # held over each period: draw it as held
                    ax.step(s["t"], s[quantity], where="post", color=_COLOURS.get(label),
                            label=_LABELS.get(label, label), lw=1.0)
                else:
                    ax.plot(s["t"], scale * s[quantity], color=_COLOURS.get(label),
                            label=_LABELS.get(label, label), lw=1.1)
            if i == 0:
                ax.set_title(f"({'abc'[k]}) {road}{', seed 0' if road == 'random' else ''}")
            if i == len(groups) - 1:
                ax.set_xlabel("time [s]")
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def _loop_panels(series: dict, several: bool):
    fig, grid = _figure(4, 3.8)
    axes = grid[0]
    for k, (ax, tm) in enumerate(zip(axes, THESIS_MODELS)):
        ab = tm.abbreviation
        ax.set_title(f"({'abcd'[k]}) {ab}")
        ax.set_xlabel("velocity [mm/s]")
        ax.set_ylabel("force [N]")
        ax.grid(True, alpha=0.3)
        lps = series["loops"].get(ab)
        if not lps:
            ax.text(0.5, 0.5, "not run:\n" + series["missing"][ab].replace(" parameters", "\nparameters"),
                    ha="center", va="center", transform=ax.transAxes)
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        unit = series["units"].get(ab, "")
        chosen = lps if several else [lp for lp in lps if lp[0] == series["command"][ab]] or lps[:1]
        for command, v, force in chosen:
            ax.plot(1e3 * v, force, lw=1.1, label=f"{command:g} {unit}".strip() if unit else "no command")
        ax.legend(fontsize=7)
    fig.suptitle("Force-velocity loops, sine stroke 0.05 m at 2 pi rad/s")
    return fig


def _open_fig(quantity):
    return lambda s: _time_panels(s["open"], quantity, ("bump", "step"), ["passive", "SBM", "MBWM"],
                                  f"Without a control unit: {quantity}")


def _closed_fig(quantity, labels=("passive", "sfm", "sfm-thesis"), stacked=False):
    return lambda s: _time_panels(s["closed"], quantity, ("bump", "step", "random"), list(labels),
                                  f"Modified skyhook + SFM, MBWM: {quantity}", stacked)


_DRAW = {
    "fig5-1.png": _open_fig("displacement"),
    "fig5-2.png": _open_fig("velocity"),
    "fig5-3.png": _open_fig("acceleration"),
    "fig5-4.png": lambda s: _loop_panels(s, False),
    "fig5-5.png": lambda s: _loop_panels(s, True),
    "fig5-6.png": _closed_fig("displacement"),
    "fig5-7.png": _closed_fig("velocity"),
    "fig5-8.png": _closed_fig("acceleration"),
    "fig5-9.png": _closed_fig("command", ("sfm", "sfm-thesis"), stacked=True),
    "fig5-10.png": _closed_fig("force", ("sfm", "sfm-thesis"), stacked=True),
}
