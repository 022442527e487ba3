"""``mrsuspension simulate``: the quarter car over a road, a metrics table
against the passive car, and the figure and files asked for."""

from __future__ import annotations

import contextlib
import math
import re
from dataclasses import replace

from .. import interrupt
from ..checks import BadInput
from .errors import as_flags
from .flags import figure_outputs, finite, positive, seed

def add_parser(sub) -> None:
    """Add ``mrsuspension simulate`` to the command line's subparsers."""
    from ..model.vehicle import TYRES
    from ..roads import ROAD_NAMES

    s = sub.add_parser("simulate", help="quarter car over a road: metrics table and figure")
    s.add_argument("--vehicle", default="thesis", help="vehicle preset name or .toml path (default: thesis)")
    s.add_argument("--damper", default="spencer1997", help="damper preset name or .toml path (default: spencer1997)")
    s.add_argument("--road", default="bump", choices=ROAD_NAMES, help="road profile (default: bump)")
    s.add_argument("--speed", type=positive("m/s"), default=20.0, help="speed for ISO roads [m/s] (default 20)")
    s.add_argument("--command", type=finite("V or A"), default=None,
                   help="constant damper command in the damper's unit (default: 1.5 V for voltage "
                        "dampers as in thesis section 5.2.1, else the top of its range)")
    s.add_argument("--duration", type=positive("s"), default=None, help="run length [s] (default 5, ISO 10)")
    s.add_argument("--dt", type=positive("s"), default=1e-3, help="output step [s] (default 0.001)")
    s.add_argument("--seed", type=seed, default=0, help="seed of random roads, an integer >= 0 (default 0)")
    s.add_argument("--rtol", type=positive("1"), default=1e-6, help="solver relative tolerance (default 1e-6)")
    s.add_argument("--atol", type=positive("m, m/s"), default=1e-9, help="solver absolute tolerance (default 1e-9)")
    s.add_argument("--tyre", choices=TYRES, default=None,
                   help="tyre model: 'linear' (the thesis's, default) or 'unilateral' (cannot pull the wheel down)")
    s.add_argument("--no-baseline", action="store_true", help="do not also run the passive car for comparison")
    s.add_argument("--json", metavar="PATH", help="write metrics, time and signals as JSON")
    s.add_argument("--signals", metavar="PATH",
                   help="write the time series as a table: .csv (headers 'name [unit]') or .npz, by the suffix")
    s.add_argument("--plot", metavar="PATH", help="figure path (default: a new simulate*.png in this folder)")
    s.add_argument("--no-plot", action="store_true", help="write no figure")
    s.add_argument("--overwrite", action="store_true", help="replace existing output files")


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


def run(args) -> int:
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
    paths = figure_outputs(args, "simulate")
    _check_disk(paths, samples)
    table = paths.get("--signals")
    # the signals are kept where a file needs them whole; a CSV streams as the run goes
    keep = "--json" in paths or (table is not None and table.suffix.lower() == ".npz")
    opts = dict(duration=duration, dt=args.dt, rtol=args.rtol, atol=args.atol)
    label = _label(damper, command)
    model = QuarterCarModel(car, damper)
    runs = {}
    with outputs(args.overwrite, before_commit=interrupt.check) as out, contextlib.ExitStack() as files:
        main_sinks = []
        if table is not None and not keep:
            fh = files.enter_context(out.open(table))
            main_sinks.append(_csv_stream(fh, write_csv, signal_units(model)))
        envelopes = {}
        if "--plot" in paths and not keep:
            envelopes[label] = Envelope(samples)
            main_sinks.append(envelopes[label])
        with as_flags("dt", "duration", "speed"), _road_in_flags(args, duration):
            runs[label] = simulate(model, road=road, command=command, signals=keep,
                                   on_chunk=_fan_out(main_sinks), **opts)
        if not args.no_baseline and damper.model != "passive":
            envelopes["passive"] = Envelope(samples) if "--plot" in paths else None
            runs["passive"] = simulate(car, load_damper("passive"), road, signals=False,
                                       on_chunk=_fan_out([envelopes["passive"]]), **opts)
        interrupt.check()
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
        interrupt.check()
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
