"""Command line: ``mrsuspension simulate | loops | compare | controllers | thesis |
identify | predict | presets | export | tune``.

A thin shell over the library: it parses, calls the same functions a
notebook would, prints, and writes files. Every argument and every output
path is checked before any simulation starts; output files are written all
or none (:func:`mrsuspension.fileio.outputs`), never over a user's file
unless ``--overwrite`` is given. Bad input ends with exit status 2 and one
line naming it, a solver failure with status 1, Ctrl-C with status 130 and SIGTERM with 143, nothing written.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import signal
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

from .. import __version__
from ..checks import BadInput
from ..interrupt import SIGNALLED, check

__all__ = ["main"]

_FIGURE_FORMATS = (".png", ".pdf", ".svg")


def _number(unit, positive=False):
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


def _positive(unit):
    return _number(unit, positive=True)


def _finite(unit):
    return _number(unit)


def _nonnegative(unit):
    finite = _number(unit)

    def parse(text):
        v = finite(text)
        if v < 0:
            raise argparse.ArgumentTypeError(f"expected a number >= 0 in {unit}, got {text!r}")
        return v
    return parse


def _seed(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return v


def _count(minimum):
    """argparse type: an integer (checked against ``minimum`` by the command,
    which names its flag in the message)."""
    def parse(text):
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
    return parse


class _Parser(argparse.ArgumentParser):
    """argparse that reads ``--command -1e3`` and ``--command -inf`` as values:
    its own test for a negative number knows no exponent and no inf, and would
    take them for flags."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-inf(inity)?$",
                                                   re.IGNORECASE)


def _parser() -> argparse.ArgumentParser:
    from ..roads import ROAD_NAMES
    from ..model.vehicle import TYRES

    ap = _Parser(prog="mrsuspension", description=(
        "Semi-active suspensions with MR dampers. All values are SI: metres, seconds, "
        "metres per second, and the damper's own command unit (V or A)."))
    ap.add_argument("--version", action="version", version=f"mrsuspension {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("simulate", help="quarter car over a road: metrics table and figure")
    s.add_argument("--vehicle", default="thesis", help="vehicle preset name or .toml path (default: thesis)")
    s.add_argument("--damper", default="spencer1997", help="damper preset name or .toml path (default: spencer1997)")
    s.add_argument("--road", default="bump", choices=ROAD_NAMES, help="road profile (default: bump)")
    s.add_argument("--speed", type=_positive("m/s"), default=20.0, help="speed for ISO roads [m/s] (default 20)")
    s.add_argument("--command", type=_finite("V or A"), default=None,
                   help="constant damper command in the damper's unit (default: 1.5 V for voltage "
                        "dampers as in thesis section 5.2.1, else the top of its range)")
    s.add_argument("--duration", type=_positive("s"), default=None, help="run length [s] (default 5, ISO 10)")
    s.add_argument("--dt", type=_positive("s"), default=1e-3, help="output step [s] (default 0.001)")
    s.add_argument("--seed", type=_seed, default=0, help="seed of random roads, an integer >= 0 (default 0)")
    s.add_argument("--rtol", type=_positive("1"), default=1e-6, help="solver relative tolerance (default 1e-6)")
    s.add_argument("--atol", type=_positive("m, m/s"), default=1e-9, help="solver absolute tolerance (default 1e-9)")
    s.add_argument("--tyre", choices=TYRES, default=None,
                   help="tyre model: 'linear' (the thesis's, default) or 'unilateral' (cannot pull the wheel down)")
    s.add_argument("--no-baseline", action="store_true", help="do not also run the passive car for comparison")
    s.add_argument("--json", metavar="PATH", help="write metrics, time and signals as JSON")
    s.add_argument("--signals", metavar="PATH",
                   help="write the time series as a table: .csv (headers 'name [unit]') or .npz, by the suffix")
    s.add_argument("--plot", metavar="PATH", help="figure path (default: a new simulate*.png in this folder)")
    s.add_argument("--no-plot", action="store_true", help="write no figure")
    s.add_argument("--overwrite", action="store_true", help="replace existing output files")

    lp = sub.add_parser("loops", help="force-velocity and force-displacement loops of a damper")
    lp.add_argument("--damper", default="spencer1997", help="damper preset name or .toml path")
    lp.add_argument("--amplitude", type=_positive("m"), default=0.015, help="stroke amplitude [m] (default 0.015)")
    lp.add_argument("--frequency", type=_positive("Hz"), default=2.5, help="stroke frequency [Hz] (default 2.5)")
    lp.add_argument("--command", type=_finite("V or A"), nargs="+", default=None,
                    help="commands in the damper's unit (default: 4 across its range)")
    lp.add_argument("--cycles", type=_count(2), default=3, help="cycles to run, the last is returned (default 3)")
    lp.add_argument("--json", metavar="PATH", help="write the loops as JSON")
    lp.add_argument("--plot", metavar="PATH", help="figure path (default: a new loops*.png in this folder)")
    lp.add_argument("--no-plot", action="store_true", help="write no figure")
    lp.add_argument("--overwrite", action="store_true", help="replace existing output files")

    cp = sub.add_parser("compare", help="controllers on the same roads: a table of metrics against passive")
    cp.add_argument("--vehicle", default="passenger-car",
                    help="vehicle preset name or .toml path (default: passenger-car, whose MR damper replaces its "
                         "passive damper; 'thesis' is the thesis's car, MR damper beside c_b)")
    cp.add_argument("--damper", default="spencer1997-passenger-car",
                    help="damper preset name or .toml path (default: spencer1997-passenger-car, Spencer's model "
                         "scaled to the passenger car)")
    cp.add_argument("--passive-damper", choices=("keep", "replace"), default=None,
                    help="keep: the car's c_b stays in parallel with the MR damper (thesis eq. 3.2c); replace: the "
                         "MR damper replaces it (default: the vehicle preset's parallel_damping)")
    cp.add_argument("--road", default="iso-C", choices=ROAD_NAMES, help="road profile (default: iso-C)")
    cp.add_argument("--speed", type=_positive("m/s"), default=20.0, help="speed for ISO roads [m/s] (default 20)")
    cp.add_argument("--duration", type=_positive("s"), default=None, help="run length [s] (default 5, random 10)")
    cp.add_argument("--seeds", type=_count(1), default=None,
                    help="seeds of a random road: 0 .. N-1 (default 5 for a random road, the table gives 95 %% "
                         "intervals over them; bump and step are not seeded: 1)")
    cp.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                    help="controllers to run (default: passive, mr-constant, active-lqr and the semi-active pairs)")
    cp.add_argument("--command", type=_finite("V or A"), default=0.0,
                    help="command of mr-constant, in the damper's unit (default 0)")
    cp.add_argument("--period", type=_positive("s"), default=1e-3, help="control period [s] (default 0.001)")
    cp.add_argument("--integration", choices=("fixed", "adaptive"), default="fixed",
                    help="fixed: implicit steps, compiled (default, fast); adaptive: IDAS to the tolerances "
                         "(about 10x slower, for checking)")
    cp.add_argument("--substeps", type=_count(1), default=1,
                    help="fixed steps per control period (default 1)")
    cp.add_argument("--estimated", action="store_true",
                    help="also run each MR controller (SYSTEM+DAMPER with sfm, hsf or inverse) on a Kalman "
                         "filter's estimates from production sensors, as SYSTEM+DAMPER+kalman beside it: the "
                         "cost of estimation")
    cp.add_argument("--workers", type=_count(1), default=1, help="processes to run in (default 1)")
    cp.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run on a Dask cluster at this scheduler address (pip install 'mrsuspension[cluster]')")
    cp.add_argument("--json", metavar="PATH", help="write every run's metrics as JSON")
    cp.add_argument("--report", metavar="DIR",
                    help="write a Markdown report with figures and the JSON into this folder")
    cp.add_argument("--overwrite", action="store_true", help="replace existing output files")

    sub.add_parser("controllers", help="list the controller names compare runs")

    fp = sub.add_parser("identify", help="fit a damper model's parameters to measured tests (Ipopt)")
    fp.add_argument("data", nargs="+", metavar="DATA",
                    help="test files (CSV with 'name [unit]' headers, or the four-column sine tests) or folders")
    fp.add_argument("--model", required=True, metavar="NAME", help="catalogue model, for example modified-bouc-wen")
    fp.add_argument("--start", metavar="PRESET", default=None,
                    help="preset name or .toml path to start from (default: the model's starting preset; "
                         "a preset in another command unit is rescaled)")
    fp.add_argument("--fix", default=None, metavar="NAME[=VALUE][,...]", action="append", type=_names,
                    help="parameters to hold besides the model's own: at VALUE [SI unit of the parameter] or at "
                         "the start's value; repeat the flag or separate by commas (--fix n --fix k0=800). Held "
                         "by default, each with its reason in the report: the model's redundant ones (A and x0 "
                         "for the Bouc-Wen family), eta when no test's command varies, and any parameter "
                         "leading a direction the data leave flat")
    fp.add_argument("--free", default=None, metavar="NAME[,...]", action="append", type=_names,
                    help="parameters to free though held by default; repeat or separate by commas")
    fp.add_argument("--skip", type=_nonnegative("s"), default=0.0,
                    help="seconds at each test's start left out of the fit [s] (default 0)")
    fp.add_argument("--max-step", type=_positive("s"), default=2.5e-4, help="internal step [s] (default 0.00025)")
    fp.add_argument("--max-iter", type=_count(1), default=200, help="Ipopt iterations per start (default 200)")
    fp.add_argument("--starts", "--multistart", dest="starts", type=_count(1), default=1, metavar="N",
                    help="starts: the given one and N-1 seeded perturbations of it (default 1)")
    fp.add_argument("--seed", type=_seed, default=0, help="seed of the extra starts (default 0)")
    fp.add_argument("--workers", type=_count(1), default=1, help="processes to run the starts in (default 1)")
    fp.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run the starts on a Dask cluster at this address (pip install 'mrsuspension[cluster]')")
    fp.add_argument("--split", type=_fraction, default=None, metavar="FRACTION",
                    help="fit the first FRACTION of each test's duration and predict the rest (validation on "
                         "long tests, a random-excitation test say); the held-out NRMSE is printed, written to "
                         "--json and recorded in the --out preset")
    fp.add_argument("--json", metavar="PATH", help="write the fitted values, standard errors and NRMSE as JSON")
    fp.add_argument("--out", metavar="PRESET.toml", help="write the fitted damper as a preset")
    fp.add_argument("--plot", metavar="PATH", help="write measured against fitted loops (.png, .pdf, .svg)")
    fp.add_argument("--overwrite", action="store_true", help="replace existing output files")

    pp = sub.add_parser("predict", help="a damper's NRMSE on measured tests")
    pp.add_argument("data", nargs="+", metavar="DATA", help="test files or folders")
    pp.add_argument("--damper", required=True, metavar="NAME_OR_PATH", help="damper preset name or .toml path")
    pp.add_argument("--skip", type=_nonnegative("s"), default=0.0,
                    help="seconds at each test's start left out of the comparison [s] (default 0)")
    pp.add_argument("--json", metavar="PATH", help="write each test's NRMSE as JSON")
    pp.add_argument("--plot", metavar="PATH", help="write measured against predicted loops (.png, .pdf, .svg)")
    pp.add_argument("--overwrite", action="store_true", help="replace existing output files")

    tp = sub.add_parser("thesis", help="reproduce the thesis's chapter 5: Tables 5-1 to 5-3 beside its values")
    tp.add_argument("--out", metavar="DIR", default=None,
                    help="write report.md, thesis.json and the figures (fig5-1.png ...) into this folder")
    tp.add_argument("--duration", type=_positive("s"), default=None, help="length of each road run [s] (default 5)")
    tp.add_argument("--seeds", type=_count(1), default=5,
                    help="random-road seeds 0 .. N-1 (default 5); Table 5-3's random column is their mean with its "
                         "95 %% interval")
    tp.add_argument("--passive-damper", choices=("keep", "replace"), default="keep",
                    help="keep (default, the thesis's eq. 3.2c): the MR damper acts beside the car's C_b; replace: "
                         "it replaces C_b")
    tp.add_argument("--step-rise", type=_finite("s"), default=0.0,
                    help="the step climbed over this time [s], whole milliseconds (default 0: the thesis's ideal "
                         "step)")
    tp.add_argument("--bump-delay", type=_finite("s"), default=0.5,
                    help="delay of the bump's second sine wave [s] (default 0.5: an exact half-sine; the thesis "
                         "prints 0.523, which leaves a 7 mm wave for ever)")
    tp.add_argument("--sensitivity", action="store_true",
                    help="also run the chapter with C_b replaced, with the step rising over 50 ms and with the "
                         "bump delayed by 0.523 s, and report which contradictions with the thesis survive each")
    tp.add_argument("--overwrite", action="store_true", help="replace existing report files")

    sub.add_parser("presets", help="list the vehicle and damper presets in models/")
    from ..control import export, tuning
    export.add_parser(sub)
    tuning.add_parser(sub)
    return ap


def _outputs(args, stem) -> dict:
    """Check every output path before any work: writable, suffix, no clobbering, no clashes."""
    from ..fileio import TABLE_SUFFIXES, check_outputs, free_path

    paths = {"--json": args.json, "--signals": getattr(args, "signals", None)}
    suffixes = {"--signals": TABLE_SUFFIXES, "--plot": _FIGURE_FORMATS}
    if not args.no_plot:
        paths["--plot"] = args.plot if args.plot is not None else free_path(stem, ".png")
    for flag in ("--json", "--signals", "--plot"):
        if paths.get(flag) == "":
            raise BadInput(f"{flag}: give a file path (an empty path names no file)")
    if not args.no_plot and args.plot is not None and Path(args.plot).suffix.lower() not in _FIGURE_FORMATS:
        raise BadInput(f"--plot {args.plot}: the figure format comes from the suffix, "
                         f"one of {', '.join(_FIGURE_FORMATS)}")
    return check_outputs(paths, args.overwrite, suffixes=suffixes)


#: Bytes a sample of every signal (19 values) takes in each format, about.
_SAMPLE_BYTES = {".json": 19 * 22, ".csv": 19 * 22, ".npz": 19 * 8}


def _check_disk(paths: dict, samples: int) -> None:
    """Refuse, before the run, files the disk has no room for (a long run's
    CSV is gigabytes)."""
    import shutil

    need: dict = {}
    for flag in ("--json", "--signals"):
        path = paths.get(flag)
        if path is not None:
            folder = path.resolve().parent
            need[folder] = need.get(folder, 0) + samples * _SAMPLE_BYTES.get(path.suffix.lower(), 19 * 22)
    for folder, size in need.items():
        free = shutil.disk_usage(folder).free
        if size > 0.9 * free:
            raise BadInput(f"the output files would take about {size / 1e9:.3g} GB but {folder} has "
                             f"{free / 1e9:.3g} GB free: use a larger --dt, a shorter --duration or another folder")


def _default_command(damper):
    c = damper.command
    if c.kind == "none":
        return 0.0
    if not c.identified:
        raise BadInput(f"damper {damper.name!r} has no identified command range: give --command")
    if c.kind == "voltage" and c.min <= 1.5 <= c.max:
        return 1.5
    return c.max


def _label(damper, command) -> str:
    return damper.name if damper.command.kind == "none" else f"{damper.name} {command:g} {damper.command.unit}"


def _simulate(args) -> int:
    from ..fileio import outputs, write_csv, write_simulation_json, write_table
    from ..simulation.metrics import METRIC_UNITS
    from ..plotting import Envelope, figure_bytes, plot_simulation
    from ..model.presets import load_damper, load_vehicle
    from ..roads import road as make_road
    from ..simulation.simulator import output_steps, signal_units, simulate
    from ..model.vehicle import QuarterCarModel

    car = load_vehicle(args.vehicle)
    if args.tyre is not None:
        car = replace(car, tyre=args.tyre)
    damper = load_damper(args.damper)
    road = make_road(args.road, speed=args.speed, seed=args.seed)
    command = _default_command(damper) if args.command is None else args.command
    duration = args.duration or (10.0 if args.road.startswith("iso") else 5.0)
    samples = output_steps(duration, args.dt) + 1
    paths = _outputs(args, "simulate")
    _check_disk(paths, samples)
    table = paths.get("--signals")
    # the signals are kept where a file needs them whole; a CSV streams as the run goes
    keep = "--json" in paths or (table is not None and table.suffix.lower() == ".npz")
    opts = dict(duration=duration, dt=args.dt, rtol=args.rtol, atol=args.atol)
    label = _label(damper, command)
    model = QuarterCarModel(car, damper)
    runs = {}
    with outputs(args.overwrite, before_commit=_stop_if_signalled) as out, contextlib.ExitStack() as files:
        main_sinks = []
        if table is not None and not keep:
            fh = files.enter_context(out.open(table))
            main_sinks.append(_csv_stream(fh, write_csv, signal_units(model)))
        envelopes = {}
        if "--plot" in paths and not keep:
            envelopes[label] = Envelope(samples)
            main_sinks.append(envelopes[label])
        with _as_flags("dt", "duration", "speed"), _road_in_flags(args, duration):
            runs[label] = simulate(model, road=road, command=command, signals=keep,
                                   on_chunk=_fan_out(main_sinks), **opts)
        if not args.no_baseline and damper.model != "passive":
            envelopes["passive"] = Envelope(samples) if "--plot" in paths else None
            runs["passive"] = simulate(car, load_damper("passive"), road, signals=False,
                                       on_chunk=_fan_out([envelopes["passive"]]), **opts)
        _stop_if_signalled()
        main = runs[label]
        _print_table(car, damper, road, duration, main, runs, METRIC_UNITS)
        if "--json" in paths:
            with out.open(paths["--json"]) as fh:
                write_simulation_json(fh, main.metrics, main.units, main.t, {**main.states, **main.signals})
        if table is not None and keep:
            with out.open(table) as fh:
                write_table(fh, table, main.columns(), "--signals")
        if "--plot" in paths:
            drawn = {k: (r if r.kept_signals else envelopes[k]) for k, r in runs.items()}
            fig = plot_simulation(drawn, f"{car.name} quarter car, {road.describe()}",
                                  equilibria={k: r.equilibrium for k, r in runs.items()})
            out.write_bytes(paths["--plot"], figure_bytes(fig, paths["--plot"].suffix[1:].lower()))
    for flag in ("--json", "--signals", "--plot"):
        if flag in paths:
            print(f"wrote {paths[flag]}")
    return 0


@contextlib.contextmanager
def _road_in_flags(args, duration):
    """simulate's refusal of a road too long to sample (it names road_step,
    which is no flag, and suggests the 'auto' it refused) in the flags of
    the command."""
    try:
        yield
    except ValueError as exc:
        m = re.match(r"road_step = \S+ s would sample the road (\S+) times", str(exc))
        if m is None:
            raise
        raise BadInput(f"--road {args.road} at --speed {args.speed:g} m/s for --duration {duration:g} s: the "
                         f"road would be sampled {m.group(1)} times over the run; lower --speed or --duration"
                         ) from None


def _fan_out(sinks):
    """One chunk sink feeding ``sinks``, stopping first if a signal came."""
    sinks = [s for s in sinks if s is not None]

    def each(t, values):
        _stop_if_signalled()
        for sink in sinks:
            sink(t, values)
    return each


def _csv_stream(fh, write_csv, units):
    """A chunk sink writing CSV rows as the run goes (the header with the first)."""
    state = {"header": True}

    def sink(t, values):
        cols = [("t", "s", t)] + [(k, units.get(k, ""), v) for k, v in values.items()]
        write_csv(fh, cols, header=state["header"])
        state["header"] = False
    return sink


def _print_table(car, damper, road, duration, main, runs, units) -> None:
    print(f"vehicle {car.name} ({car.tyre} tyre), damper {damper.name} ({damper.model}), road {road.describe()}, "
          f"{duration:g} s, {main.stats['solver'].upper()} {main.stats.get('nsteps', 0)} steps "
          f"in {main.stats['wall_time']:.3f} s")
    cols = list(runs)
    head = f"{'metric':28s} {'unit':8s} " + " ".join(f"{c[:20]:>20s}" for c in cols)
    if len(cols) == 2:
        head += f" {'change':>9s}"
    print(head)
    print("-" * len(head))
    for n, unit in units.items():
        vals = [runs[c].metrics[n] for c in cols]
        row = f"{n:28s} {unit:8s} " + " ".join(f"{v:20.5g}" for v in vals)
        if len(cols) == 2:
            a, b = vals
            # a percentage change of a signed error near zero says nothing
            meaningful = n != "steady_state_error" and math.isfinite(a) and math.isfinite(b) and b != 0
            row += f" {100 * (a - b) / abs(b):8.1f}%" if meaningful else f" {'':>9s}"
        print(row)
    if len(cols) == 2:
        print("change: (damper - passive) / passive; negative is a reduction")


def _loops(args) -> int:
    import numpy as np

    from ..fileio import outputs
    from ..simulation.hysteresis import loops
    from ..plotting import figure_bytes, plot_loops
    from ..model.presets import load_damper

    damper = load_damper(args.damper)
    if args.cycles < 2:
        raise BadInput(f"--cycles must be an integer >= 2, got {args.cycles}")
    commands = args.command
    if commands is None:
        c = damper.command
        if c.kind != "none" and not c.identified:
            raise BadInput(f"damper {damper.name!r} has no identified command range: give --command")
        commands = [0.0] if c.kind == "none" else np.linspace(c.min, c.max, 4).round(6).tolist()
    import inspect

    from ..simulation.hysteresis import loop
    per_cycle = inspect.signature(loop).parameters["points_per_cycle"].default
    if args.cycles * per_cycle > 10_000_000:
        raise BadInput(f"--cycles {args.cycles}: {args.cycles * per_cycle:.4g} samples ({per_cycle} per cycle) is "
                         f"more than a loop needs; give at most {10_000_000 // per_cycle} cycles")
    paths = _outputs(args, "loops")
    with _as_flags("amplitude", "frequency", "cycles"):
        result = loops(damper, args.amplitude, args.frequency, commands, cycles=args.cycles)
    _stop_if_signalled()
    unit = damper.command.unit
    print(f"damper {damper.name} ({damper.model}), stroke {args.amplitude * 1e3:g} mm at {args.frequency:g} Hz "
          f"(peak velocity {2 * math.pi * args.frequency * args.amplitude:.3g} m/s)")
    print(f"{'command [' + unit + ']':>14s} {'force_min [N]':>14s} {'force_max [N]':>14s} {'energy/cycle [J]':>17s}")
    for lp in result:
        print(f"{lp.command:14g} {lp.force_min:14.1f} {lp.force_max:14.1f} {lp.energy():17.3f}")
    import json
    with outputs(args.overwrite, before_commit=_stop_if_signalled) as out:
        if "--json" in paths:
            out.write_bytes(paths["--json"], json.dumps({"loops": [lp.to_dict() for lp in result]},
                                                        allow_nan=False).encode())
        if "--plot" in paths:
            fig = plot_loops(result, f"{damper.name} ({damper.model}), {args.amplitude * 1e3:g} mm, "
                                     f"{args.frequency:g} Hz")
            out.write_bytes(paths["--plot"], figure_bytes(fig, paths["--plot"].suffix[1:].lower()))
    for flag in ("--json", "--plot"):
        if flag in paths:
            print(f"wrote {paths[flag]}")
    return 0


def _compare(args) -> int:
    import json

    from ..control.comparison import compare, with_estimated
    from ..fileio import check_outputs, outputs
    from ..model.presets import load_damper, load_vehicle

    car, damper = load_vehicle(args.vehicle), load_damper(args.damper)
    if args.json == "":
        raise BadInput("--json: give a file path (an empty path names no file)")
    paths = check_outputs({"--json": args.json}, args.overwrite)

    started = time.perf_counter()
    live = sys.stderr.isatty()

    def progress(done, total):
        # a counter redrawn in place on a terminal; one line at the end in a log
        _stop_if_signalled()
        if live:
            print(f"\r{done}/{total} runs", end="" if done < total else "\n", file=sys.stderr, flush=True)
        elif done == total:
            print(f"{total} runs in {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
    if args.report == "":
        raise BadInput("--report: give a folder path (an empty path names no folder)")
    if args.report is not None:
        from ..report import check_report
        check_report(args.report, args.overwrite)
    parallel = {None: None, "keep": True, "replace": False}[args.passive_damper]
    seeds = args.seeds
    if seeds is None:
        seeds = 5 if args.road == "random" or args.road.startswith("iso-") else 1
    with _as_flags("duration", "period", "speed", "seeds", "substeps", "workers", "controllers", "scheduler",
                   "integration", "command"):
        names = with_estimated(args.controllers) if args.estimated else args.controllers
        result = compare(car, damper, args.road, speed=args.speed, duration=args.duration, seeds=seeds,
                         controllers=names, command=args.command, period=args.period,
                         integration=args.integration, substeps=args.substeps, workers=args.workers,
                         scheduler=args.scheduler, traces=args.report is not None, progress=progress,
                         parallel_damping=parallel)
    _stop_if_signalled()
    print(f"vehicle {car.name}, damper {damper.name} ({damper.model}, command {damper.command.min:g}-"
          f"{damper.command.max:g} {damper.command.unit})" if damper.command.identified else
          f"vehicle {car.name}, damper {damper.name} ({damper.model})")
    print(result.table())
    failed = [r for r in result.runs if r.error is not None]
    for r in failed:
        print(f"failed: {r.controller} on {r.road} seed {r.seed}: {r.error}", file=sys.stderr)
    written = []
    with outputs(args.overwrite, before_commit=_stop_if_signalled) as out:  # --json and --report all or none
        if "--json" in paths:
            out.write_bytes(paths["--json"], json.dumps(result.to_dict(summary=True), allow_nan=False).encode())
        if args.report is not None:
            from ..report import write_report
            _stop_if_signalled()
            written = write_report(result, args.report, title=f"vehicle {car.name}, damper {damper.name} "
                                                              f"({damper.model})", overwrite=args.overwrite, out=out)
    if "--json" in paths:
        print(f"wrote {paths['--json']}")
    if args.report is not None:
        print(f"wrote {args.report}: {', '.join(p.name for p in written)}")
    if failed:
        print(f"mrsuspension compare: error: {len(failed)} of {len(result.runs)} runs failed (above); the table and "
              f"files hold the others", file=sys.stderr)
        return 1
    return 0


@contextlib.contextmanager
def _as_flags(*names):
    """Library refusals in the command's words: an argument's name becomes
    its flag (``duration`` -> ``--duration``), so a message names only the
    command's own flags."""
    try:
        yield
    except (ValueError, MemoryError) as exc:
        text = _flag_words(str(exc), names)
        if text == str(exc) or not _is_refusal(exc):
            raise  # nothing to translate, or a bug: shown as raised
        if isinstance(exc, (BadInput, MemoryError)):
            try:
                new = type(exc)(text)
            except TypeError:  # an error type whose constructor takes more
                raise exc from None
        else:  # a refusal of a module that raises a plain ValueError yet
            new = BadInput(text)
        raise new from None


def _flag_words(text: str, names) -> str:
    text = re.sub(r"\bintegration='(\w+)'", r"--integration \1", text)
    text = text.replace("QuarterCar(..., tyre='unilateral')", "--tyre unilateral")
    if "dt" in names:  # simulate: its signals are kept only for --json or an .npz --signals
        text = text.replace("keep only the metrics (signals=False)", "keep only the metrics (no --json)")
    for name in names:
        flag = "--" + name.replace("_", "-")
        text = re.sub(rf"(?<![-\w'\"./])(?<![Dd]ask ){re.escape(name)}(?![\w'\"(\[])( = |=)?",
                      lambda m: flag + (" " if m.group(1) else ""), text)
    return text


def _thesis(args) -> int:
    from .. import thesis

    if args.out == "":
        raise BadInput("--out: give a folder path (an empty path names no folder)")
    live = sys.stderr.isatty()

    def progress(done, total, what):
        _stop_if_signalled()
        if live:
            print(f"\r{done}/{total} runs ({what})\x1b[K", end="" if done < total else "\n", file=sys.stderr,
                  flush=True)
    # everything refused before any run, and nothing created: the folder is
    # made when the report is written, all files at once
    switches = {"seeds": args.seeds, "parallel_damping": args.passive_damper == "keep",
                "step_rise": args.step_rise, "bump_delay": args.bump_delay}
    with _as_flags("duration", "seeds", "step_rise", "bump_delay"):
        duration = thesis.check_duration(args.duration)
        thesis.check_switches(**switches)
    if args.out is not None:
        thesis.check_directory(args.out, args.overwrite)
    report = thesis.reproduce(duration=duration, progress=progress, sensitivity=args.sensitivity, **switches)
    _stop_if_signalled()
    if args.out is not None:
        # matplotlib can swallow a KeyboardInterrupt while drawing ("Exception
        # ignored"): the flag set by the handler still stops the run here
        report.figures()
        _stop_if_signalled()
        report.write(args.out, overwrite=args.overwrite, before_commit=_stop_if_signalled)
    print(report.text())
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0


def _datasets(paths) -> list:
    from ..identify.data import DatasetError, read

    out = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in (".txt", ".csv"))
            if not files:
                raise DatasetError(f"{p}: a folder with no .txt or .csv test files")
            out += [read(f) for f in files]
        else:
            out.append(read(p))
    return out


def _fit_outputs(args) -> dict:
    """The identify/predict output paths, checked before any work."""
    from ..fileio import check_outputs
    paths = {"--json": args.json, "--plot": args.plot, "--out": getattr(args, "out", None)}
    for flag, path in paths.items():
        if path == "":
            raise BadInput(f"{flag}: give a file path (an empty path names no file)")
    return check_outputs(paths, args.overwrite, suffixes={"--json": (".json",), "--plot": _FIGURE_FORMATS,
                                                           "--out": (".toml",)})


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: give a fraction between 0 and 1 (0.7: fit the first 70 %)")
    return value


def _names(text: str) -> list:
    """One ``--fix``/``--free`` value: names (or NAME=VALUE) separated by commas."""
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"{text!r}: give NAME or NAME=VALUE, several separated by commas")
    return items


def _flat(groups) -> list | None:
    return None if groups is None else [k for g in groups for k in g]


def _held_flags(fix) -> dict | None:
    """``--fix A=301,n`` -> ``{"A": 301.0, "n": None}``: None holds at the start."""
    if fix is None:
        return None
    out = {}
    for item in _flat(fix):
        name, eq, value = item.partition("=")
        if not name or (eq and not value):
            raise BadInput(f"--fix {item!r}: give NAME or NAME=VALUE (VALUE in the parameter's SI unit)")
        if name in out:
            raise BadInput(f"--fix names {name} twice: give each parameter once")
        try:
            out[name] = float(value) if eq else None
        except ValueError:
            raise BadInput(f"--fix {item!r}: VALUE must be a number in the parameter's SI unit") from None
        if eq and not math.isfinite(out[name]):
            raise BadInput(f"--fix {item!r}: VALUE must be finite")
    return out


def _write_fit_outputs(out, paths, payload, figure) -> None:
    import json
    from ..plotting import figure_bytes
    if "--json" in paths:
        out.write_bytes(paths["--json"], (json.dumps(payload, indent=2) + "\n").encode())
    if "--plot" in paths:
        out.write_bytes(paths["--plot"], figure_bytes(figure(), paths["--plot"].suffix.lower().lstrip(".")))


def _fit(args) -> int:
    from ..fileio import outputs
    from ..identify.fitting import fit

    paths = _fit_outputs(args)
    data = _datasets(args.data)
    held = _held_flags(args.fix)
    verbose = sys.stderr.isatty()
    shown = {"t": -1.0}

    def progress(iteration, cost, seconds):
        # Ipopt turns a Ctrl-C inside its callbacks into a failed status and
        # goes on (the next start, the statistics): stop at the next iteration
        _stop_if_signalled()
        # a line every second or so: a fit takes from seconds to minutes
        if iteration == 0 or seconds - shown["t"] >= 1.0:
            shown["t"] = seconds
            end = "\r" if verbose else "\n"
            print(f"  iteration {iteration:4d}  cost {cost:.6g}  {seconds:6.1f} s", end=end, file=sys.stderr,
                  flush=True)

    kw = dict(start=args.start, fix=held, free=_flat(args.free), skip=args.skip, max_step=args.max_step,
              starts=args.starts, seed=args.seed, max_iter=args.max_iter,
              progress=progress if args.workers == 1 and args.scheduler is None else None,
              workers=args.workers, scheduler=args.scheduler)
    if args.split is None:
        result, later = fit(args.model, data, **kw), None
    else:
        from ..identify.validation import held_out_in_time
        for d in data:  # refused before any fitting
            d.split(args.split)
        result, later = held_out_in_time(args.model, data, args.split, **kw)
    _stop_if_signalled()  # interrupted: exit 130/143, and no file written
    if verbose:
        print(file=sys.stderr)
    print(result.report())
    if later is not None:
        print(f"\nheld out (the last {100 * (1 - args.split):.0f} % of each test, not fitted): NRMSE median "
              f"{later.median_nrmse:.2f} % (" + ", ".join(f"{k} {v:.2f} %" for k, v in later.nrmse.items()) + ")")
    payload = result.to_dict()
    if later is not None:
        payload["split"] = {"fraction": args.split, "held_out_nrmse": dict(later.nrmse),
                            "held_out_median_nrmse": later.median_nrmse}
    if not result.success:
        # a failed fit leaves nothing behind: its numbers are not a result
        print(f"mrsuspension identify: the fit did not converge (Ipopt: {result.status}); nothing written. "
              f"Try --max-iter, another --start, --starts or fewer free parameters (--fix)", file=sys.stderr)
        return 1
    with outputs(args.overwrite, before_commit=_stop_if_signalled) as out:
        _write_fit_outputs(out, paths, payload, result.plot)
        if "--out" in paths:  # the preset with the others, all or none
            result.to_preset(paths["--out"], overwrite=args.overwrite, held_out=later, out=out)
    if "--out" in paths:
        print(f"wrote {paths['--out']}")
    return 0


def _predict(args) -> int:
    from ..fileio import outputs
    from ..identify.fitting import Prediction, predict
    from ..model.presets import load_damper

    paths = _fit_outputs(args)
    damper = load_damper(args.damper)
    data = _datasets(args.data)
    pred: Prediction = predict(damper, data, skip=args.skip)
    for name, v in pred.nrmse.items():
        print(f"{name:28s} NRMSE {v:7.2f} %")
    print(f"{'median':28s} NRMSE {pred.median_nrmse:7.2f} %")
    payload = pred.to_dict(damper.name)
    with outputs(args.overwrite, before_commit=_stop_if_signalled) as out:
        _write_fit_outputs(out, paths, payload, pred.plot)
    return 0


def _controllers(args) -> int:
    from ..control.comparison import DEFAULT_CONTROLLERS, controller_names

    print("controller names for mrsuspension compare --controllers (* in the default set)")
    for name, what in controller_names():
        print(f"  {'*' if name in DEFAULT_CONTROLLERS else ' '} {name:32s} {what}")
    return 0


def _presets(args) -> int:
    from ..model.presets import list_presets, models_dir

    print(f"presets in {models_dir()}")
    presets = list_presets()
    wn = max([22] + [len(p.name) for p in presets])
    wm = max([20] + [len(p.model) for p in presets])
    for p in presets:
        quality = p.fit_quality()
        print(f"  {p.kind:8s} {p.name:{wn}s} {p.model:{wm}s} {quality or p.description[:70]}")
    return 0


#: Library argument names in each command's warnings that are its flags.
_WARNING_FLAGS = {"simulate": ("dt",)}


def _show_warnings(caught, cmd: str = "") -> None:
    """Each warning once; one that recurs for several runs (the same message
    with another damper's name) once, naming every run it is about. The
    library's argument names become the command's flags."""
    groups: dict = {}
    for w in caught:
        text = _flag_words(str(w.message), _WARNING_FLAGS.get(cmd, ()))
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


#: The signal that stopped the run (SIGINT or SIGTERM), or None: shared with
#: the library's long loops (:mod:`mrsuspension.interrupt`).
_SIGNALLED = SIGNALLED


def _interrupt_in(exc: BaseException) -> bool:
    # Ctrl-C landing in a C extension can surface as another error caused by it
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _on_signal(signum, frame):
    # Recorded as well as raised: a C extension that runs the handler (CasADi
    # checks for Ctrl-C inside the solver) can swallow the exception, and
    # then the flag still stops the run at the next chunk (_stop_if_signalled)
    _SIGNALLED["signal"] = signum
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
    (:func:`_stop_if_signalled`, at every chunk, run, iteration and before
    any file is placed).
    """
    found = False
    while frame is not None:
        if frame.f_code is main.__code__:
            return found
        found = found or frame.f_code.co_filename == "<string>"
        frame = frame.f_back
    return False  # not below main: raise as usual


_stop_if_signalled = check


def _interrupted(cmd: str) -> int:
    """The message and exit status of a run ended by a signal (128 + its number)."""
    prog = f"mrsuspension {cmd}".rstrip()
    if _SIGNALLED["signal"] == signal.SIGTERM:
        print(f"{prog}: terminated; no file written", file=sys.stderr)
        return 143
    print(f"{prog}: interrupted; no file written", file=sys.stderr)
    return 130


def _is_refusal(exc: BaseException) -> bool:
    """Whether ``exc`` is a refusal of bad input (exit 2) rather than a bug.

    Refusals are the validation layer's own types (:class:`~mrsuspension.checks.BadInput`,
    ``ParameterError``, the output-path errors, ``MemoryError`` from an
    estimate, a missing or existing file), or a ``ValueError``/``TypeError``
    raised by a ``raise`` statement of a module that does not raise
    ``BadInput`` for all its refusals yet. One raised inside numpy, CasADi or
    Python itself, by an operation of ours on a wrong value, or by a module
    of :data:`_VALIDATING` (whose refusals are all ``BadInput``), is a bug.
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
    package = str(Path(__file__).resolve().parent)
    try:
        inside = str(Path(filename).resolve()).startswith(package + os.sep)
    except OSError:
        inside = False
    if not inside or Path(filename).name in _VALIDATING:
        return False
    return linecache.getline(filename, tb.tb_lineno).lstrip().startswith("raise")


#: Modules whose every refusal of input is a ``BadInput``: any other
#: ValueError or TypeError from them is a bug.
_VALIDATING = frozenset({"checks.py", "cli.py", "datasets.py", "fileio.py", "presets.py", "fit.py",
                         "validation.py"})


def _export(args) -> int:
    from ..control.export import run
    return run(args)


def _tune(args) -> int:
    from ..control.tuning import run
    return run(args)


def main(argv=None, *, early=None) -> int:
    """Entry point of the ``mrsuspension`` command (``argv``: its words,
    by default the process's). ``early``: a list the caller's own signal
    handler appended signal numbers to until this one took over
    (:func:`mrsuspension.__main__.run`); one there ends the command at once."""
    _SIGNALLED["signal"] = None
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
            _SIGNALLED["signal"] = early[0]
            return _interrupted(_command_word(argv))
        return _run(argv)
    finally:
        sys.unraisablehook = hook
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _unraisable(info, hook) -> None:
    # A signal that lands in a finaliser (a weakref callback, a __del__)
    # raises there, where Python can only print the exception and go on.
    # The flag _on_signal set still ends the run at its next check, so the
    # interrupt is not lost: only the noise is dropped. Anything else is
    # shown as Python shows it.
    if _SIGNALLED["signal"] is not None and isinstance(info.exc_value, KeyboardInterrupt):
        return
    hook(info)


def _run(argv) -> int:
    args = None
    try:
        args = _parser().parse_args(argv)
        _stop_if_signalled()
        from ..identify.fitting import FitError
        from ..simulation.stepper import SimulationError
        from ..model.parameters import ParameterError
        _stop_if_signalled()
    except KeyboardInterrupt:
        return _interrupted(args.cmd if args is not None else _command_word(argv))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            return {"simulate": _simulate, "loops": _loops, "compare": _compare, "controllers": _controllers,
                    "thesis": _thesis, "identify": _fit, "predict": _predict, "presets": _presets,
                    "export": _export, "tune": _tune}[args.cmd](args)
        except KeyboardInterrupt:
            return _interrupted(args.cmd)
        except Exception as exc:
            # after a signal, whatever error follows is the interrupt: CasADi
            # turns a KeyboardInterrupt inside a call into its own error
            # ("Wrong number or type of arguments") or a failed solve
            if _SIGNALLED["signal"] is not None or _interrupt_in(exc):
                return _interrupted(args.cmd)
            return _failed(args.cmd, exc, (SimulationError, FitError), (ParameterError,))
        finally:
            _show_warnings([w for w in caught if issubclass(w.category, Warning)], args.cmd)


def _failed(cmd: str, exc: Exception, failures: tuple, refusals: tuple) -> int:
    """Exit status 1 for a run that failed (``failures``, or writing after
    the checks) and 2 for refused input, each with its one-line message;
    any other exception is a bug and is raised again, traceback and all."""
    if isinstance(exc, failures):
        print(f"mrsuspension {cmd}: error: {_solver_advice(cmd, str(exc))}", file=sys.stderr)
        return 1
    if isinstance(exc, refusals + (FileExistsError, FileNotFoundError, ValueError, TypeError, MemoryError)):
        if not _is_refusal(exc):
            raise exc  # a bug, shown as one: not every ValueError is the user's
        print(f"mrsuspension {cmd}: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, OSError):  # writing failed after the checks (disk full, a folder removed...)
        print(f"mrsuspension {cmd}: error: could not write the outputs, none was written: {exc}", file=sys.stderr)
        return 1
    raise exc


#: the solver settings a failure's advice may name, and the commands that have them as flags
_SOLVER_SETTINGS = {"rtol": ("simulate",), "atol": ("simulate",), "max_steps": ()}


def _solver_advice(cmd: str, text: str) -> str:
    """A solver failure's message for this command's user: the settings it
    advises that are flags of ``cmd`` named as flags, the others said to be
    arguments of the library call (the integrator's advice speaks the
    library's names; ``compare`` has no ``--rtol``)."""
    text = text.replace("rtol/atol", "rtol and atol")
    named = [k for k in _SOLVER_SETTINGS if re.search(rf"\b{k}\b", text)]
    flags = [k for k in named if cmd in _SOLVER_SETTINGS[k]]
    text = _flag_words(text, flags)
    others = [k for k in named if k not in flags]
    if others:
        what = "an argument" if len(others) == 1 else "arguments"
        text += (f" ({', '.join(others)}: {what} of the library call, mrsuspension's Python functions; "
                 f"this command has no such flag)")
    return text


def _command_word(argv) -> str:
    """The command's name in ``argv`` (before it is parsed), for a message."""
    words = sys.argv[1:] if argv is None else list(argv)
    return next((w for w in words if not w.startswith("-")), "")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
