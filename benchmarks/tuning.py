"""Tuning by exact gradients against derivative-free search, on the same compiled loop.

The same problem is solved twice in one process: minimise the mean
Wk-weighted body acceleration over ``--seeds`` seeds of ISO 8608 class C at
20 m/s (``--duration`` s each) on the default setting (``passenger-car``,
``spencer1997-passenger-car``), over a controller's parameters in their
tuning ranges:

* :func:`mrsuspension.control.tuning.tune`: Ipopt with L-BFGS on the exact
  gradients (forward sensitivities through the compiled periods), its
  answer evaluated on the exact law;
* scipy's ``minimize(method="Nelder-Mead")`` on ``closed_loop`` (the same
  compiled period graph, without sensitivities), on the parameters scaled
  by their ranges, from the same start.

For each it reports the iterations, the loop evaluations, the simulated
seconds and the wall time in all, the final objective, and for Nelder-Mead
the simulated seconds and wall time until its best value first came within
each of ``--match`` (relative; default 1e-3, 1e-4 and 0) of the gradient
tuning's exact objective. The gradient tuning's simulated seconds include
its two exact evaluations (start and answer) on every road. The
ratios are Nelder-Mead's over the gradient tuning's. Wall times are noisy
on a shared machine: the load average is printed.

Run: ``python benchmarks/tuning.py`` (about two to five minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from scipy.optimize import minimize

import mrsuspension as ms
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import TUNING_RANGES, controller
from mrsuspension.control.tuning import tune

PROBLEMS = {
    "skyhook+ideal": {"c_sky": 8000.0},
    "modified-skyhook+ideal": {"c_sky": 8000.0, "alpha": 0.2},
    "skyhook+sfm": {"c_sky": 2000.0},
}


def nelder_mead(car, damper, ctrl, names, roads, duration, budget):
    lo = np.array([TUNING_RANGES[n][0] for n in names])
    hi = np.array([TUNING_RANGES[n][1] for n in names])
    start = np.array([ctrl.parameter_values()[n] for n in names])
    trace = []
    t0 = time.perf_counter()

    def f(y):
        theta = lo + (hi - lo) * np.clip(y, 0.0, 1.0)
        c = ctrl.with_values(**dict(zip(names, theta.tolist())))
        v = float(np.mean([closed_loop(car, damper, c, r, duration=duration).metrics["body_acceleration_wk_rms"]
                           for r in roads]))
        trace.append((v, time.perf_counter() - t0))
        return v
    res = minimize(f, (start - lo) / (hi - lo), method="Nelder-Mead",
                   options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-6})
    return res, trace, lo + (hi - lo) * np.clip(res.x, 0, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--budget", type=int, default=200, help="most Nelder-Mead evaluations")
    ap.add_argument("--match", type=float, nargs="+", default=[1e-3, 1e-4, 0.0],
                    help="relative distances to the gradient tuning's objective that count as reached")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    car, mr = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(args.seeds)]
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.seeds} seeds x "
          f"{args.duration:g} s of ISO C at 20 m/s")
    out = {}
    for name in args.problems:
        system, layer = name.split("+")
        start = PROBLEMS[name]
        ctrl = controller(system, layer, **start)
        names = list(start)
        # a first call compiles (or loads) both graphs: not counted for either
        tune(car, mr, ctrl, roads[:1], "comfort", parameters=names, duration=0.1, max_iter=1)
        closed_loop(car, mr, ctrl, roads[0], duration=0.1)

        t0 = time.perf_counter()
        r = tune(car, mr, ctrl, roads, "comfort", parameters=names, duration=args.duration)
        g_wall = time.perf_counter() - t0
        target = r.objective["tuned_exact"]
        res, trace, theta = nelder_mead(car, mr, ctrl, names, roads, args.duration, args.budget)
        best = np.minimum.accumulate([v for v, _ in trace])
        per_eval = args.duration * len(roads)
        reached = {}
        for tol in args.match:
            hit = next((k for k, v in enumerate(best) if v <= target * (1 + tol)), None)
            reached[tol] = None if hit is None else {"evaluations": hit + 1, "simulated_seconds": (hit + 1) * per_eval,
                                                     "wall": trace[hit][1]}
        row = {
            "gradient": {"iterations": r.iterations, "evaluations": r.evaluations,
                         "gradient_evaluations": r.gradient_evaluations, "simulated_seconds": r.simulated_seconds,
                         "wall": g_wall, "objective": target, "status": r.status,
                         "parameters": {n: r.parameters[n]["tuned"] for n in names}},
            "nelder_mead": {"iterations": int(res.nit), "evaluations": len(trace),
                            "simulated_seconds": len(trace) * per_eval, "wall": trace[-1][1],
                            "objective": float(best[-1]), "message": str(res.message),
                            "parameters": dict(zip(names, theta.tolist())),
                            "reached": {str(k): v for k, v in reached.items()},
                            "trace": [[v, w] for v, w in trace]},
        }
        g, nm = row["gradient"], row["nelder_mead"]
        print(f"\n{name} (tuning {', '.join(names)} from {start})")
        print(f"  gradient:    {g['iterations']:3d} iterations, {g['evaluations']:3d} evaluations "
              f"({g['gradient_evaluations']} gradients), {g['simulated_seconds']:7.1f} s simulated, "
              f"{g['wall']:6.1f} s wall, objective {g['objective']:.6f} m/s^2 ({g['status']}), "
              f"{g['parameters']}")
        print(f"  Nelder-Mead: {nm['iterations']:3d} iterations, {nm['evaluations']:3d} evaluations, "
              f"{nm['simulated_seconds']:7.1f} s simulated, {nm['wall']:6.1f} s wall, objective "
              f"{nm['objective']:.6f} m/s^2, {nm['parameters']}")
        for tol, m in reached.items():
            if m is None:
                print(f"  within {tol:g} of the gradient tuning's objective: Nelder-Mead did not get there in "
                      f"{len(trace)} evaluations")
            else:
                print(f"  within {tol:g} of the gradient tuning's objective: Nelder-Mead after {m['evaluations']} "
                      f"evaluations, {m['simulated_seconds']:.1f} s simulated, {m['wall']:.1f} s wall; Nelder-Mead "
                      f"/ gradient {m['simulated_seconds'] / g['simulated_seconds']:.2f} simulated, "
                      f"{m['wall'] / g['wall']:.2f} wall")
        out[name] = row
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
