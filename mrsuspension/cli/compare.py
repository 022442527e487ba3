"""``mrsuspension compare`` and ``mrsuspension controllers``: controllers on
the same roads and seeds, a table against passive with intervals and a
verdict, and the JSON and report asked for."""

from __future__ import annotations

import sys

from .. import interrupt
from ..checks import BadInput
from .errors import as_flags
from .flags import count, counter, finite, positive
from .tables import print_comparison, print_rows

def add_parser(sub) -> None:
    """Add ``mrsuspension compare`` to the command line's subparsers."""
    from ..roads import ROAD_NAMES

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
    cp.add_argument("--speed", type=positive("m/s"), default=20.0, help="speed for ISO roads [m/s] (default 20)")
    cp.add_argument("--duration", type=positive("s"), default=None, help="run length [s] (default 5, random 10)")
    cp.add_argument("--seeds", type=count(1), default=None,
                    help="seeds of a random road: 0 .. N-1 (default 5 for a random road, the table gives 95 %% "
                         "intervals over them; bump and step are not seeded: 1)")
    cp.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                    help="controllers to run, separated by spaces or commas (default: passive, mr-constant, "
                         "active-lqr and the semi-active pairs; 'mrsuspension controllers' lists the names)")
    cp.add_argument("--command", type=finite("V or A"), default=0.0,
                    help="command of mr-constant, in the damper's unit (default 0)")
    cp.add_argument("--period", type=positive("s"), default=1e-3, help="control period [s] (default 0.001)")
    cp.add_argument("--integration", choices=("fixed", "adaptive"), default="fixed",
                    help="fixed: implicit steps, compiled (default, fast); adaptive: IDAS to the tolerances "
                         "(about 10x slower, for checking)")
    cp.add_argument("--substeps", type=count(1), default=1,
                    help="fixed steps per control period (default 1)")
    cp.add_argument("--estimated", action="store_true",
                    help="also run each MR controller (SYSTEM+DAMPER with sfm, hsf or inverse) on a Kalman "
                         "filter's estimates from production sensors, as SYSTEM+DAMPER+kalman beside it: the "
                         "cost of estimation")
    cp.add_argument("--workers", type=count(1), default=1, help="processes to run in (default 1)")
    cp.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run on a Dask cluster at this scheduler address (pip install 'mrsuspension[cluster]')")
    cp.add_argument("--json", metavar="PATH", help="write every run's metrics as JSON")
    cp.add_argument("--report", metavar="DIR",
                    help="write a Markdown report with figures and the JSON into this folder")
    cp.add_argument("--overwrite", action="store_true", help="replace existing output files")
    sub.add_parser("controllers", help="list the controller names compare runs")


def run(args) -> int:
    import json

    from ..control.comparison import compare
    from ..control.registry import with_estimated
    from ..fileio import check_outputs, outputs
    from ..model.presets import load_damper, load_vehicle

    car, damper = load_vehicle(args.vehicle), load_damper(args.damper)
    if args.json == "":
        raise BadInput("--json: give a file path (an empty path names no file)")
    paths = check_outputs({"--json": args.json}, args.overwrite)

    progress = counter("runs")
    if args.report == "":
        raise BadInput("--report: give a folder path (an empty path names no folder)")
    if args.report is not None:
        from ..report import check_report
        check_report(args.report, args.overwrite)
    parallel = {None: None, "keep": True, "replace": False}[args.passive_damper]
    seeds = args.seeds
    if seeds is None:
        seeds = 5 if args.road == "random" or args.road.startswith("iso-") else 1
    with as_flags("duration", "period", "speed", "seeds", "substeps", "workers", "controllers", "scheduler",
                   "integration", "command"):
        given = None if args.controllers is None else [n for item in args.controllers for n in item.split(",") if n]
        names = with_estimated(given) if args.estimated else given
        result = compare(car, damper, args.road, speed=args.speed, duration=args.duration, seeds=seeds,
                         controllers=names, command=args.command, period=args.period,
                         integration=args.integration, substeps=args.substeps, workers=args.workers,
                         scheduler=args.scheduler, traces=args.report is not None, progress=progress,
                         parallel_damping=parallel)
    interrupt.check()
    print(f"vehicle {car.name}, damper {damper.name} ({damper.model}, command {damper.command.min:g}-"
          f"{damper.command.max:g} {damper.command.unit})" if damper.command.identified else
          f"vehicle {car.name}, damper {damper.name} ({damper.model})")
    print_comparison(result)  # rich tables on a terminal, the padded text elsewhere
    failed = [r for r in result.runs if r.error is not None]
    for r in failed:
        print(f"failed: {r.controller} on {r.road} seed {r.seed}: {r.error}", file=sys.stderr)
    written = []
    with outputs(args.overwrite, before_commit=interrupt.check) as out:  # --json and --report all or none
        if "--json" in paths:
            out.write_bytes(paths["--json"], json.dumps(result.to_dict(summary=True), allow_nan=False).encode())
        if args.report is not None:
            from ..report import write_report
            interrupt.check()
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


def run_controllers(args) -> int:
    from ..control.registry import DEFAULT_CONTROLLERS, controller_names

    print("controller names for mrsuspension compare --controllers (* in the default set)")
    rows = [("*" if name in DEFAULT_CONTROLLERS else " ", name, what) for name, what in controller_names()]
    # the descriptions wrap on a terminal; padded, the longest line is 172 characters
    print_rows(rows, "\n".join(f"  {mark} {name:32s} {what}" for mark, name, what in rows))
    return 0
