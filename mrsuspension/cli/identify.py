"""``mrsuspension identify`` and ``mrsuspension predict``: a damper model
fitted to measured tests (Ipopt), and a damper's NRMSE on tests."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from .. import interrupt
from ..checks import BadInput
from .errors import FIT_FLAGS, as_flags, flag_words
from .flags import FIGURE_FORMATS, count, flat, fraction, names, nonnegative, positive, seed

def add_parser(sub) -> None:
    """Add ``mrsuspension identify`` to the command line's subparsers."""
    fp = sub.add_parser("identify", help="fit a damper model's parameters to measured tests (Ipopt)")
    fp.add_argument("data", nargs="+", metavar="DATA",
                    help="test files (CSV with 'name [unit]' headers, or the four-column sine tests) or folders")
    fp.add_argument("--model", required=True, metavar="NAME", help="catalogue model, for example modified-bouc-wen")
    fp.add_argument("--start", metavar="PRESET", default=None,
                    help="preset name or .toml path to start from (default: the model's starting preset; "
                         "a preset in another command unit is rescaled)")
    fp.add_argument("--fix", default=None, metavar="NAME[=VALUE][,...]", action="append", type=names,
                    help="parameters to hold besides the model's own: at VALUE [SI unit of the parameter] or at "
                         "the start's value; repeat the flag or separate by commas (--fix n --fix k0=800). Held "
                         "by default, each with its reason in the report: the model's redundant ones (A and x0 "
                         "for the Bouc-Wen family), eta when no test's command varies, and any parameter "
                         "leading a direction the data leave flat")
    fp.add_argument("--free", default=None, metavar="NAME[,...]", action="append", type=names,
                    help="parameters to free though held by default; repeat or separate by commas")
    fp.add_argument("--skip", type=nonnegative("s"), default=0.0,
                    help="seconds at each test's start left out of the fit [s] (default 0)")
    fp.add_argument("--max-step", type=positive("s"), default=2.5e-4, help="internal step [s] (default 0.00025)")
    fp.add_argument("--max-iter", type=count(1), default=200, help="Ipopt iterations per start (default 200)")
    fp.add_argument("--starts", "--multistart", dest="starts", type=count(1), default=1, metavar="N",
                    help="starts: the given one and N-1 seeded perturbations of it (default 1)")
    fp.add_argument("--seed", type=seed, default=0, help="seed of the extra starts (default 0)")
    fp.add_argument("--workers", type=count(1), default=1, help="processes to run the starts in (default 1)")
    fp.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run the starts on a Dask cluster at this address (pip install 'mrsuspension[cluster]')")
    fp.add_argument("--split", type=fraction, default=None, metavar="FRACTION",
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
    pp.add_argument("--skip", type=nonnegative("s"), default=0.0,
                    help="seconds at each test's start left out of the comparison [s] (default 0)")
    pp.add_argument("--json", metavar="PATH", help="write each test's NRMSE as JSON")
    pp.add_argument("--plot", metavar="PATH", help="write measured against predicted loops (.png, .pdf, .svg)")
    pp.add_argument("--overwrite", action="store_true", help="replace existing output files")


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
    return check_outputs(paths, args.overwrite, suffixes={"--json": (".json",), "--plot": FIGURE_FORMATS,
                                                           "--out": (".toml",)})


def _held_flags(fix) -> dict | None:
    """``--fix A=301,n`` -> ``{"A": 301.0, "n": None}``: None holds at the start."""
    if fix is None:
        return None
    out = {}
    for item in flat(fix):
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


def run(args) -> int:
    with as_flags(*FIT_FLAGS):
        return _run(args)


def _in_flags(result):
    """``result`` with the reasons of its holds in the command's words
    (``free it with --free``, not ``free=``): they are printed, and written
    to --json and the preset's provenance."""
    import dataclasses
    return dataclasses.replace(result, held={k: flag_words(why, FIT_FLAGS) for k, why in result.held.items()})


def _run(args) -> int:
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
        interrupt.check()
        # a line every second or so: a fit takes from seconds to minutes
        if iteration == 0 or seconds - shown["t"] >= 1.0:
            shown["t"] = seconds
            end = "\r" if verbose else "\n"
            print(f"  iteration {iteration:4d}  cost {cost:.6g}  {seconds:6.1f} s", end=end, file=sys.stderr,
                  flush=True)

    kw = dict(start=args.start, fix=held, free=flat(args.free), skip=args.skip, max_step=args.max_step,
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
    interrupt.check()  # interrupted: exit 130/143, and no file written
    result = _in_flags(result)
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
    with outputs(args.overwrite, before_commit=interrupt.check) as out:
        _write_fit_outputs(out, paths, payload, result.plot)
        if "--out" in paths:  # the preset with the others, all or none
            result.to_preset(paths["--out"], overwrite=args.overwrite, held_out=later, out=out)
    if "--out" in paths:
        print(f"wrote {paths['--out']}")
    return 0


def run_predict(args) -> int:
    with as_flags("skip"):
        return _run_predict(args)


def _run_predict(args) -> int:
    from ..fileio import outputs
    from ..identify.fitting import Prediction, predict
    from ..model.presets import load_damper

    paths = _fit_outputs(args)
    damper = load_damper(args.damper)
    data = _datasets(args.data)
    pred: Prediction = predict(damper, data, skip=args.skip)
    print(pred.report())
    payload = pred.to_dict(damper.name)
    with outputs(args.overwrite, before_commit=interrupt.check) as out:
        _write_fit_outputs(out, paths, payload, pred.plot)
    return 0
