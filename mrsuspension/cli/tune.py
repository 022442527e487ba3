"""``mrsuspension tune``: a controller's parameters tuned by exact gradients
through the compiled loop (:func:`mrsuspension.tune`), or the Pareto fronts
of controller families between two objectives (``--front A:B``,
:func:`mrsuspension.fronts`)."""

from __future__ import annotations

import json
import os
import re
import sys
import time

from .. import interrupt
from ..checks import BadInput, bounded_integer, positive_integer, positive_number
from ..fileio import check_folder, json_ready
from .flags import FIGURE_FORMATS, counter


def add_parser(sub) -> None:
    """Add ``mrsuspension tune`` to the command line's subparsers."""
    from ..control.tuning import MAX_POINTS, MAX_SEEDS, TUNABLE_METRICS

    tp = sub.add_parser("tune", help="tune a controller's parameters by exact gradients through the loop, "
                                            "or trace Pareto fronts of controller families (--front)")
    tp.add_argument("--controller", action="append", required=True, metavar="NAME",
                    help="controller name, for example skyhook+sfm, hybrid+hsf, skyhook+ideal (see "
                         "'mrsuspension controllers'; mpc+sfm, not mpc-preview or mpc-control); with --front "
                         "repeatable, one front per family")
    tp.add_argument("--objective", default=None,
                    help="comfort (Wk-weighted body acceleration), road-holding (dynamic tyre load ratio), "
                         f"travel, or a metric: {', '.join(TUNABLE_METRICS)} (default comfort)")
    tp.add_argument("--constraint", action="append", default=[], metavar="METRIC<=VALUE",
                    help="a limit on the mean of another metric over the seeds, VALUE in SI or 'passive' (the "
                         "passive car's value on the same roads); repeatable; with --front, every point meets it")
    tp.add_argument("--parameter", action="append", default=None, metavar="NAME[=MIN:MAX]",
                    help="a parameter to tune, with its range (default: the controller's tunable parameters "
                         "in their default ranges); for lqr and mpc also the output weights w_body_acceleration, "
                         "w_suspension_deflection, w_tyre_deflection (tuned by their logs, from the design's "
                         "weights over 1/100 to 100 times them); repeatable")
    tp.add_argument("--front", metavar="A:B",
                    help="trace the Pareto front between two objectives instead (comfort:road-holding, "
                         "comfort:travel, or metrics), by epsilon-constraints: minimise A with B at levels "
                         "between the two single-objective optima")
    tp.add_argument("--points", type=int, default=None,
                    help=f"points of each front, its ends included, 2 to {MAX_POINTS} (default 15; each is a "
                         f"whole tuning)")
    tp.add_argument("--workers", type=int, default=1,
                    help="with --front: local processes to run the points in (default 1)")
    tp.add_argument("--scheduler", metavar="ADDRESS",
                    help="with --front: run the points on this Dask scheduler (tcp://HOST:PORT) instead")
    tp.add_argument("--vehicle", default="passenger-car", help="vehicle preset name or .toml path "
                                                                "(default: passenger-car)")
    tp.add_argument("--damper", default="spencer1997-passenger-car",
                    help="damper preset name or .toml path (default: spencer1997-passenger-car)")
    tp.add_argument("--road", default="iso-C", help="iso-A .. iso-H or random (default iso-C)")
    tp.add_argument("--speed", type=float, default=20.0, help="speed on ISO roads [m/s] (default 20)")
    tp.add_argument("--seeds", type=int, default=3, help=f"road seeds 0 .. N-1, at most {MAX_SEEDS} (default 3)")
    tp.add_argument("--duration", type=float, default=3.0, help="length of each run [s] (default 3)")
    tp.add_argument("--max-iter", type=int, default=50, help="most Ipopt iterations per stage (default 50)")
    tp.add_argument("--json", metavar="PATH", help="write the result as JSON")
    tp.add_argument("--plot", metavar="PATH", help="with --front: draw the fronts (.png, .pdf or .svg)")
    tp.add_argument("--report", metavar="DIR",
                    help=f"with --front: write {', '.join(FRONT_REPORT_FILES)} into this folder (created if "
                         f"missing)")
    tp.add_argument("--overwrite", action="store_true", help="replace an existing output file")


#: The files ``tune --front --report DIR`` writes.
FRONT_REPORT_FILES = ("front.md", "front.json", "front.png")

def _parameter_flags(flags):
    if flags is None:
        return None
    out = {}
    for text in flags:
        name, sep, rng = text.partition("=")
        name = name.strip()
        if not name:
            raise BadInput(f"--parameter: give NAME or NAME=MIN:MAX, got {text!r}")
        if name in out:
            raise BadInput(f"--parameter {name} is given twice; give each parameter once")
        if sep:
            try:
                a, b = (float(v) for v in rng.split(":"))
            except ValueError:
                raise BadInput(f"--parameter {text!r}: the range must read MIN:MAX, two numbers in the "
                               f"parameter's unit") from None
            out[name] = (a, b)
        else:
            out[name] = None
    return out


def _flag_words(text: str) -> str:
    """A tuning refusal in the command's words: ``parameters=[a, b]`` and
    ``parameters={'a': (min, max)}`` as ``--parameter`` flags."""
    def listed(m):
        return " ".join(f"--parameter {n.strip()}" for n in m.group(1).split(","))

    def ranged(m):
        items = re.findall(r"'(\w+)': (\(min, max\)|None)", m.group(1))
        return " ".join(f"--parameter {n}{'=MIN:MAX' if r != 'None' else ''}" for n, r in items)
    text = re.sub(r"parameters=\[([^\]]*)\]", listed, text)
    text = re.sub(r"parameters=\{([^}]*)\}", ranged, text)
    return text.replace("parameters=", "--parameter")


def run(args) -> int:
    """``mrsuspension tune``: 0 done, 1 the optimiser did not converge (for
    a front: at some point; the results are still printed and written); bad
    input raises before any run."""
    from ..control.tuning import MAX_POINTS, MAX_SEEDS, tune
    from ..fileio import check_outputs, outputs
    from ..model.presets import load_damper, load_vehicle
    from ..roads import road as road_by_name

    for flag, value in (("--json", args.json), ("--plot", args.plot), ("--report", args.report)):
        if value == "":
            raise BadInput(f"{flag}: give a {'folder' if flag == '--report' else 'file'} path (an empty path "
                           f"names none)")
    if args.front is None:
        for flag, given in (("--points", args.points is not None), ("--workers", args.workers != 1),
                            ("--scheduler", args.scheduler is not None), ("--plot", args.plot is not None),
                            ("--report", args.report is not None)):
            if given:
                raise BadInput(f"{flag} belongs to --front A:B (a Pareto front); a single tuning takes none")
        if len(args.controller) > 1:
            raise BadInput(f"--controller given {len(args.controller)} times: a tuning takes one controller; "
                           f"several are for --front A:B (a front per family)")
    else:
        from ..control.pareto import objective_pair
        if args.objective is not None:
            raise BadInput("--objective: with --front A:B the front's two objectives are A and B; give one or "
                           "the other")
        pair = objective_pair(args.front)
        points = bounded_integer("--points", 15 if args.points is None else args.points, 2, MAX_POINTS,
                                 "each point is a whole tuning")
        from ..parallel import check_parallel
        check_parallel(positive_integer("--workers", args.workers), args.scheduler)
    paths = check_outputs({"--json": args.json, "--plot": args.plot}, args.overwrite,
                          suffixes={"--plot": FIGURE_FORMATS})
    report_dir = (check_folder(args.report, "--report", args.overwrite, FRONT_REPORT_FILES)
                  if args.report is not None else None)
    seeds = bounded_integer("--seeds", args.seeds, 1, MAX_SEEDS, "each seed is a run per evaluation")
    speed = positive_number("--speed", args.speed, "m/s")
    key = args.road
    if not (key == "random" or key.startswith("iso-")):
        raise BadInput(f"--road must be a random road (iso-A .. iso-H or random), got {key!r}: tuning averages "
                       f"over seeds")
    car, damper = load_vehicle(args.vehicle), load_damper(args.damper)
    roads = [road_by_name(key, speed=speed, seed=k) for k in range(seeds)]
    params = _parameter_flags(args.parameter)  # a name without a range keeps its default range
    positive_number("--duration", args.duration, "s")
    scenario = (f"vehicle {car.name}, damper {damper.name}; {key} at {speed:g} m/s, seeds 0-{seeds - 1}, "
                f"{args.duration:g} s each")
    try:
        if args.front is not None:
            return _run_front(args, car, damper, roads, pair, points, params, paths, report_dir, scenario)
        result = tune(car, damper, args.controller[0], roads, args.objective or "comfort",
                      constraints=args.constraint or None, parameters=params, duration=args.duration,
                      max_iter=args.max_iter)
    except BadInput as exc:
        text = _flag_words(str(exc))
        if text == str(exc):
            raise
        raise BadInput(text) from None
    interrupt.check()
    print(scenario)
    print(result.summary())
    if not result.success:
        print(f"mrsuspension tune: {result.message}", file=sys.stderr)
    if "--json" in paths:
        with outputs(args.overwrite, before_commit=interrupt.check) as out:
            out.write_bytes(paths["--json"], json.dumps(result.to_dict(), allow_nan=False).encode())
        print(f"wrote {paths['--json']}")
    return 0 if result.success else 1


def _run_front(args, car, damper, roads, pair, points, params, paths, report_dir, scenario) -> int:
    from ..control.pareto import fronts, plot_fronts
    from ..fileio import outputs
    from ..plotting import close, figure_bytes

    started = time.perf_counter()
    progress = counter("points")

    results = fronts(car, damper, args.controller, roads, [p[0] for p in pair], points,
                     constraints=args.constraint or None, parameters=params, duration=args.duration,
                     max_iter=args.max_iter, workers=args.workers, scheduler=args.scheduler, progress=progress)
    interrupt.check()
    print(scenario)
    for r in results:
        print(r.report())
    bad = [(r.name, i) for r in results for i, p in enumerate(r.points) if not p["success"]]
    if bad:
        print(f"mrsuspension tune: the optimiser did not converge at {len(bad)} point(s) "
              f"({', '.join(f'{n} #{i}' for n, i in bad)}); they are kept, flagged", file=sys.stderr)
    if len(results) == 1:
        payload = results[0].to_dict()
    else:
        payload = {"objectives": results[0].objectives, "references": results[0].references,
                   "fronts": [r.to_dict() for r in results], "seconds": time.perf_counter() - started}
    text = json.dumps(json_ready(payload), allow_nan=False).encode()
    images = {}
    if "--plot" in paths or report_dir is not None:
        fig = plot_fronts(results)
        formats = {paths["--plot"].suffix.lstrip(".").lower()} if "--plot" in paths else set()
        images = {fmt: figure_bytes(fig, fmt, dpi=120, keep_open=True)
                  for fmt in formats | ({"png"} if report_dir is not None else set())}
        close(fig)
    with outputs(args.overwrite, before_commit=interrupt.check) as out:
        if "--json" in paths:
            out.write_bytes(paths["--json"], text)
        if "--plot" in paths:
            out.write_bytes(paths["--plot"], images[paths["--plot"].suffix.lstrip(".").lower()])
        if report_dir is not None:
            os.makedirs(report_dir, exist_ok=True)
            out.write_bytes(report_dir / "front.json", text)
            out.write_bytes(report_dir / "front.png", images["png"])
            out.write_bytes(report_dir / "front.md", _front_markdown(results, scenario).encode())
    for flag in ("--json", "--plot"):
        if flag in paths:
            print(f"wrote {paths[flag]}")
    if report_dir is not None:
        print(f"wrote {report_dir}: {', '.join(FRONT_REPORT_FILES)}")
    return 1 if bad else 0


def _front_markdown(results, scenario) -> str:
    a, b = results[0].labels
    lines = [f"# Pareto fronts: {a} against {b}", "", scenario + ".", "",
             "Each point is a tuning (epsilon-constraint: minimise the first objective with the second at a "
             "level between the two single-objective optima), evaluated on the exact law; a dominated point is "
             "kept in the tables and left out of the figure.", "", "![fronts](front.png)", ""]
    for r in results:
        lines += [f"## {r.name}", "", "```", r.report(), "```", ""]
    return "\n".join(lines)



