"""``mrsuspension loops``: a damper's force-displacement and
force-velocity loops at a stroke and frequency, for several commands."""

from __future__ import annotations

import math

from .. import interrupt
from ..checks import BadInput
from .errors import as_flags
from .flags import count, figure_outputs, finite, positive

def add_parser(sub) -> None:
    """Add ``mrsuspension loops`` to the command line's subparsers."""
    lp = sub.add_parser("loops", help="force-velocity and force-displacement loops of a damper")
    lp.add_argument("--damper", default="spencer1997", help="damper preset name or .toml path")
    lp.add_argument("--amplitude", type=positive("m"), default=0.015, help="stroke amplitude [m] (default 0.015)")
    lp.add_argument("--frequency", type=positive("Hz"), default=2.5, help="stroke frequency [Hz] (default 2.5)")
    lp.add_argument("--command", type=finite("V or A"), nargs="+", default=None,
                    help="commands in the damper's unit (default: 4 across its range)")
    lp.add_argument("--cycles", type=count(2), default=3, help="cycles to run, the last is returned (default 3)")
    lp.add_argument("--json", metavar="PATH", help="write the loops as JSON")
    lp.add_argument("--plot", metavar="PATH", help="figure path (default: a new loops*.png in this folder)")
    lp.add_argument("--no-plot", action="store_true", help="write no figure")
    lp.add_argument("--overwrite", action="store_true", help="replace existing output files")


def run(args) -> int:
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
    paths = figure_outputs(args, "loops")
    with as_flags("amplitude", "frequency", "cycles"):
        result = loops(damper, args.amplitude, args.frequency, commands, cycles=args.cycles)
    interrupt.check()
    unit = damper.command.unit
    print(f"damper {damper.name} ({damper.model}), stroke {args.amplitude * 1e3:g} mm at {args.frequency:g} Hz "
          f"(peak velocity {2 * math.pi * args.frequency * args.amplitude:.3g} m/s)")
    print(f"{'command [' + unit + ']':>14s} {'force_min [N]':>14s} {'force_max [N]':>14s} {'energy/cycle [J]':>17s}")
    for lp in result:
        print(f"{lp.command:14g} {lp.force_min:14.1f} {lp.force_max:14.1f} {lp.energy():17.3f}")
    import json
    with outputs(args.overwrite, before_commit=interrupt.check) as out:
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
