"""``mrsuspension thesis``: the thesis's chapter 5 reproduced, Tables 5-1 to
5-3 beside its printed values, with the causes of each contradiction."""

from __future__ import annotations

from .. import interrupt
from ..checks import BadInput
from .errors import as_flags
from .flags import count, counter, finite, positive

def add_parser(sub) -> None:
    """Add ``mrsuspension thesis`` to the command line's subparsers."""
    tp = sub.add_parser("thesis", help="reproduce the thesis's chapter 5: Tables 5-1 to 5-3 beside its values")
    tp.add_argument("--out", metavar="DIR", default=None,
                    help="write report.md, thesis.json and the figures (fig5-1.png ...) into this folder")
    tp.add_argument("--duration", type=positive("s"), default=None, help="length of each road run [s] (default 5)")
    tp.add_argument("--seeds", type=count(1), default=5,
                    help="random-road seeds 0 .. N-1 (default 5); Table 5-3's random column is their mean with its "
                         "95 %% interval")
    tp.add_argument("--passive-damper", choices=("keep", "replace"), default="keep",
                    help="keep (default, the thesis's eq. 3.2c): the MR damper acts beside the car's C_b; replace: "
                         "it replaces C_b")
    tp.add_argument("--step-rise", type=finite("s"), default=0.0,
                    help="the step climbed over this time [s], whole milliseconds (default 0: the thesis's ideal "
                         "step)")
    tp.add_argument("--bump-delay", type=finite("s"), default=0.5,
                    help="delay of the bump's second sine wave [s] (default 0.5: an exact half-sine; the thesis "
                         "prints 0.523, which leaves a 7 mm wave for ever)")
    tp.add_argument("--sensitivity", action="store_true",
                    help="also run the chapter with C_b replaced, with the step rising over 50 ms and with the "
                         "bump delayed by 0.523 s, and report which contradictions with the thesis survive each")
    tp.add_argument("--overwrite", action="store_true", help="replace existing report files")


def run(args) -> int:
    from .. import thesis

    if args.out == "":
        raise BadInput("--out: give a folder path (an empty path names no folder)")
    progress = counter("runs")
    # everything refused before any run, and nothing created: the folder is
    # made when the report is written, all files at once
    switches = {"seeds": args.seeds, "parallel_damping": args.passive_damper == "keep",
                "step_rise": args.step_rise, "bump_delay": args.bump_delay}
    with as_flags("duration", "seeds", "step_rise", "bump_delay"):
        duration = thesis.check_duration(args.duration)
        thesis.check_switches(**switches)
    if args.out is not None:
        thesis.check_directory(args.out, args.overwrite, "--out")
    report = thesis.reproduce(duration=duration, progress=progress, sensitivity=args.sensitivity, **switches)
    interrupt.check()
    if args.out is not None:
        # matplotlib can swallow a KeyboardInterrupt while drawing ("Exception
        # ignored"): the flag set by the handler still stops the run here
        report.figures()
        interrupt.check()
        report.write(args.out, overwrite=args.overwrite, before_commit=interrupt.check)
    print(report.text())
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0
