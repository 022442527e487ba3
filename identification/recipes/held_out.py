"""Group-held-out validation of a damper model on the measured sine tests.

Fits the model to one group of tests (10 mm / 1 Hz, or 5 mm / 3 Hz, all five
currents) and predicts the other group, then the other way round; prints the
NRMSE of every test, fitted and held out, and writes each fit as a preset
with its provenance into ``identification/results/``.

Run::

    python identification/recipes/held_out.py
    python identification/recipes/held_out.py --model modified-bouc-wen --start spencer1997 --starts 3

What counts is the held-out NRMSE: a model that fits its own tests but
predicts other strokes and frequencies poorly is not a good model.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from mrsuspension.identify.data import sine_tests
from mrsuspension.identify.fitting import fit, predict

ROOT = Path(__file__).resolve().parents[1]
#: Seconds left out at each test's start: the stroke ramps up over about
#: 1.1-1.5 s (1 Hz) and 0.6-0.7 s (3 Hz) and the model starts at rest.
SKIP = {"10mm": 1.5, "5mm": 0.7}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="modified-bouc-wen")
    ap.add_argument("--start", default="spencer1997", help="preset to start from")
    ap.add_argument("--fix", nargs="+", default=None, help="parameters to hold besides the model's own")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--max-step", type=float, default=2.5e-4)
    ap.add_argument("--max-iter", type=int, default=60, help="Ipopt iterations per fit (default 60)")
    ap.add_argument("--train", choices=("10mm", "5mm"), nargs="+", default=["10mm", "5mm"],
                    help="the group(s) to fit (the other is held out)")
    ap.add_argument("--write", action="store_true", help="write the fitted presets into identification/results/")
    args = ap.parse_args()
    tests = sine_tests()
    groups = {g: [d for d in tests if d.name.startswith(g)] for g in ("10mm", "5mm")}
    rows = []
    for train, held in (("10mm", "5mm"), ("5mm", "10mm")):
        if train not in args.train:
            continue
        wall = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            r = fit(args.model, groups[train], start=args.start, fix=args.fix, skip=SKIP[train],
                    max_step=args.max_step, starts=args.starts, max_iter=args.max_iter)
        p = predict(r.damper, groups[held], skip=SKIP[held], max_step=args.max_step)
        print(f"--- fitted to the {train} group in {time.perf_counter() - wall:.0f} s: {r.status}, "
              f"{r.iterations} iterations")
        print(r.report())
        for name, v in r.nrmse.items():
            rows.append((args.model, train, name, "fitted", v))
        for name, v in p.nrmse.items():
            rows.append((args.model, train, name, "held out", v))
        if args.write and not r.success:
            print(f"the fit to the {train} group did not converge ({r.status}): no preset written")
        elif args.write:
            out = ROOT / "results" / f"{args.model}-{train}.toml"
            out.parent.mkdir(exist_ok=True)
            r.to_preset(out, name=f"{args.model}-{train}", overwrite=True, held_out=p,
                        description=f"{args.model} fitted to the {train} group of the measured sine tests")
            print(f"wrote {out}")
    print()
    print(f"{'model':20s} {'fitted to':9s} {'test':16s} {'':9s} NRMSE [%]")
    for row in rows:
        print(f"{row[0]:20s} {row[1]:9s} {row[2]:16s} {row[3]:9s} {row[4]:8.2f}")
    held = [r[4] for r in rows if r[3] == "held out"]
    print(f"median held-out NRMSE {np.median(held):.2f} %, largest {np.max(held):.2f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
