"""``mrsuspension export``: a controller as standalone C99 for a vehicle ECU
(:func:`mrsuspension.control.export.export`)."""

from __future__ import annotations

import math

from ..checks import BadInput
from ..fileio import check_folder


def add_parser(sub) -> None:
    """Add ``mrsuspension export`` to the command line's subparsers."""
    from ..control.export import DEFAULT_DAMPER, DEFAULT_VEHICLE, EXPORTABLE_DAMPERS, EXPORTABLE_SYSTEMS

    ep = sub.add_parser("export", help="a controller as standalone C99 for a vehicle ECU")
    ep.add_argument("--controller", required=True, metavar="NAME",
                    help=f"controller to export: SYSTEM+DAMPER, SYSTEM one of {', '.join(EXPORTABLE_SYSTEMS)}, "
                         f"DAMPER one of {', '.join(EXPORTABLE_DAMPERS)} (the inverse controller, "
                         f"mpc-preview, the ideal devices, +kalman and the nonlinear MPC do not export, "
                         f"and say why)")
    ep.add_argument("--vehicle", default=DEFAULT_VEHICLE,
                    help=f"vehicle preset name or .toml path (default: {DEFAULT_VEHICLE}): LQR's design, the rest "
                         f"values")
    ep.add_argument("--damper", default=DEFAULT_DAMPER,
                    help=f"damper preset name or .toml path (default: {DEFAULT_DAMPER}): the command's range "
                         f"and unit")
    ep.add_argument("--passive-damper", choices=("keep", "replace"), default=None,
                    help="keep: the car's c_b stays beside the MR damper; replace: the MR damper replaces it "
                         "(default: the vehicle preset's setting)")
    ep.add_argument("--period", type=float, default=1e-3, help="control period [s] (default 0.001)")
    ep.add_argument("--out", required=True, metavar="DIR", help="folder to write the C sources, README and harness")
    ep.add_argument("--overwrite", action="store_true", help="write into a non-empty folder (replacing the "
                                                             "exported files, leaving others alone)")


def run(args) -> int:
    """``mrsuspension export``: 0 written; bad input is refused (exit 2, one
    line naming the flag) before anything is created."""
    from ..control.export import check_controller, check_period, export
    from ..model.presets import load_damper, load_vehicle

    check_controller(args.controller)
    if not (isinstance(args.period, float) and math.isfinite(args.period) and args.period > 0):
        raise BadInput(f"--period must be a positive number of seconds, got {args.period!r}")
    try:
        check_period(args.period)
    except BadInput as exc:  # it starts with the argument's name
        raise BadInput(f"--{exc}".replace("got period = ", "got ")) from None
    check_folder(args.out, "--out", args.overwrite)
    car, damper = load_vehicle(args.vehicle), load_damper(args.damper)
    parallel = {None: None, "keep": True, "replace": False}[args.passive_damper]
    written = export(args.controller, args.out, car=car, damper=damper, period=args.period,
                     parallel_damping=parallel, overwrite=args.overwrite)
    print(f"wrote {args.out}: {', '.join(p.name for p in written)}")
    return 0
