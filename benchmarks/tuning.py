"""Tuning by exact gradients against derivative-free search, on the same compiled loop.

The same problem is solved twice in one process: minimise the mean
Wk-weighted body acceleration over ``--seeds`` seeds of ISO 8608 class C at
20 m/s (``--duration`` s each) on the default setting (``passenger-car``,
``spencer1997-passenger-car``), over a controller's parameters in their
tuning ranges, from the same start:

* :func:`mrsuspension.control.tuning.tune`: Ipopt with L-BFGS on the exact
  gradients (forward sensitivities through the compiled periods; switching
  laws smoothed, over the default homotopy), its answer evaluated on the
  exact law;
* scipy's ``minimize(method="Nelder-Mead")`` on ``closed_loop`` (the same
  compiled period, without sensitivities), on the exact law, on the same
  scaled parameters (each over its range; an LQR weight by its log).

Cost is counted two ways: simulated seconds (every run of the loop, its
duration times the seeds: line-search trials and the gradient tuning's
exact runs at the start and at the answer included; a run with
sensitivities counts as one run) and wall time. "Reached" is the first
evaluation at which one method's best exact value so far is within
``--match`` (relative, default 1e-3) of the other's final value; for the
gradient tuning, whose own values are the smoothed law's, each point it
evaluated is run on the exact law afterwards, outside its cost (an oracle
for both: neither knows the target). Reported both ways: Nelder-Mead's
cost to the gradient tuning's value against the gradient tuning's whole
cost, and the gradient tuning's cost to Nelder-Mead's value against
Nelder-Mead's whole cost; and both stopped by the oracle at the better of
the two final values. Wall times are noisy on a shared machine: the load
average is printed, and the ratios are within one process.

Run: ``python benchmarks/tuning.py`` (about 15 minutes; ``--problems`` for some).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from scipy.optimize import minimize

import mrsuspension as ms
from mrsuspension.control import tuning
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.tuning import LQR_WEIGHTS, tune

WEIGHTS = list(LQR_WEIGHTS)

#: The LQR law's gains, tuned directly (``lqr+sfm gains``): each over
#: its Bryson design's value plus and minus twice its magnitude.
GAINS = ("k_suspension_deflection", "k_body_velocity", "k_tyre_deflection", "k_wheel_velocity")

#: problem -> (controller, its start values, the parameters tuned: names,
#: or {name: (min, max) or None for the default range}; ``"gains"`` for the
#: LQR gains' ranges above)
PROBLEMS = {
    "skyhook+ideal": ("skyhook+ideal", {"c_sky": 8000.0}, ["c_sky"]),
    "modified-skyhook+ideal": ("modified-skyhook+ideal", {"c_sky": 8000.0, "alpha": 0.2}, ["c_sky", "alpha"]),
    "skyhook+sfm": ("skyhook+sfm", {"c_sky": 2000.0}, ["c_sky"]),
    "hybrid+sfm": ("hybrid+sfm", {"c_hyb": 5000.0, "alpha": 0.5, "k": 1.0}, ["c_hyb", "alpha", "k"]),
    "modified-skyhook+sfm": ("modified-skyhook+sfm", {"c_sky": 5000.0, "alpha": 0.5, "k": 1.0},
                             ["c_sky", "alpha", "k"]),
    "lqr+ideal": ("lqr+ideal", {}, WEIGHTS),
    "lqr+sfm": ("lqr+sfm", {"k": 1.0}, [*WEIGHTS, "k"]),
    "lqr+ideal gains": ("lqr+ideal", {}, "gains"),
    "lqr+sfm gains": ("lqr+sfm", {"k": 1.0}, "gains"),
}


def parameter_spec(ctrl, spec):
    if spec != "gains":
        return spec
    values = ctrl.parameter_values()
    out = {g: (values[g] - 2 * abs(values[g]), values[g] + 2 * abs(values[g])) for g in GAINS}
    if "k" in values:
        out["k"] = None
    return out

METRIC = "body_acceleration_wk_rms"


def controller_for(name, car, mr, start):
    from mrsuspension.control.registry import controller_by_name
    ctrl, plant = controller_by_name(name, car, mr)
    return (ctrl.with_values(**start) if start else ctrl), plant


def mean_exact(car, plant, ctrl, roads, duration):
    return float(np.mean([closed_loop(car, plant, ctrl, r, duration=duration).metrics[METRIC] for r in roads]))


def with_theta(ctrl, pz, theta):
    names = [p.name for p in ctrl.parameters]
    return ctrl.with_values(**{names[i]: float(theta[i]) for i in pz.index})


def gradient_run(car, mr, plant, ctrl, spec, roads, duration, max_iter):
    """``tune`` with every point it evaluated recorded: ``(result, wall, trace)``,
    ``trace`` the ``(theta, seconds since the start)`` of each evaluation."""
    trace = []
    t0 = time.perf_counter()
    original = tuning._Problem.evaluate

    def recording(self, theta):
        out = original(self, theta)
        trace.append((np.array(theta, dtype=float), time.perf_counter() - t0))
        return out
    tuning._Problem.evaluate = recording
    try:
        r = tune(car, mr, ctrl, roads, "comfort", parameters=spec, duration=duration, max_iter=max_iter)
    finally:
        tuning._Problem.evaluate = original
    wall = time.perf_counter() - t0
    # the last evaluation is the smoothed law at the answer (for the
    # constraints' smoothed values): with no constraint, none is made
    return r, wall, trace


def nelder_mead(car, plant, ctrl, pz, roads, duration, budget):
    trace = []
    t0 = time.perf_counter()

    def f(y):
        v = mean_exact(car, plant, with_theta(ctrl, pz, pz.theta(np.clip(y, 0.0, 1.0))), roads, duration)
        trace.append((v, time.perf_counter() - t0))
        return v
    res = minimize(f, pz.start(), method="Nelder-Mead", options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-6})
    return res, trace


def first_within(best, target, tol):
    return next((k for k, v in enumerate(best) if v <= target * (1 + tol)), None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--budget", type=int, default=400, help="most Nelder-Mead evaluations")
    ap.add_argument("--max-iter", type=int, default=50, help="most Ipopt iterations per stage (tune's default)")
    ap.add_argument("--match", type=float, default=1e-3,
                    help="relative distance to the other method's final value that counts as reached")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    car, mr = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(args.seeds)]
    per_eval = args.duration * len(roads)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.seeds} seeds x "
          f"{args.duration:g} s of ISO C at 20 m/s; reached = within {args.match:g} of the other's final value")
    out = {}
    for name in args.problems:
        family, start, spec = PROBLEMS[name]
        ctrl, plant = controller_for(family, car, mr, start)
        spec = parameter_spec(ctrl, spec)
        names = list(spec)
        lo, hi = tuning._bounds(ctrl, names, spec)
        pz = tuning._Parameters(ctrl, car, names, lo, hi)
        # a first call compiles (or loads) both graphs: not counted for either
        tune(car, mr, ctrl, roads[:1], "comfort", parameters=spec, duration=0.1, max_iter=1)
        closed_loop(car, plant, ctrl, roads[0], duration=0.1)

        r, g_wall, g_trace = gradient_run(car, mr, plant, ctrl, spec, roads, args.duration, args.max_iter)
        g_final = r.objective["tuned_exact"]
        res, nm_trace = nelder_mead(car, plant, ctrl, pz, roads, args.duration, args.budget)
        nm_best = np.minimum.accumulate([v for v, _ in nm_trace])
        nm_final = float(nm_best[-1])
        # the exact law at every point the gradient tuning evaluated (not its cost)
        g_exact = [mean_exact(car, plant, with_theta(ctrl, pz, th), roads, args.duration) for th, _ in g_trace]
        g_best = np.minimum.accumulate([r.objective["initial"], *g_exact])
        g_sim = r.simulated_seconds
        nm_sim = len(nm_trace) * per_eval
        nm_wall = nm_trace[-1][1]

        hit = first_within(nm_best, g_final, args.match)
        forward = None if hit is None else {
            "evaluations": hit + 1, "simulated_seconds": (hit + 1) * per_eval, "wall": nm_trace[hit][1],
            "simulated_ratio": (hit + 1) * per_eval / g_sim, "wall_ratio": nm_trace[hit][1] / g_wall}
        hit = first_within(g_best, nm_final, args.match)  # index 0: the start, before any evaluation
        reverse = None if hit is None else {
            "evaluations": hit, "simulated_seconds": (hit + 1) * per_eval,
            "wall": g_trace[hit - 1][1] if hit else 0.0}
        if reverse is not None:
            reverse.update(simulated_ratio=nm_sim / reverse["simulated_seconds"],
                           wall_ratio=nm_wall / reverse["wall"] if reverse["wall"] > 0 else None)
        # both stopped by the oracle at the same value: the better final one
        common = min(g_final, nm_final)
        hn, hg = first_within(nm_best, common, args.match), first_within(g_best, common, args.match)
        both = None if hn is None or hg is None else {
            "target": common, "nelder_mead_evaluations": hn + 1, "gradient_evaluations": hg,
            "simulated_ratio": (hn + 1) / (hg + 1),
            "wall_ratio": nm_trace[hn][1] / g_trace[hg - 1][1] if hg else None}
        tuned = {n: r.parameters[n]["tuned"] for n in names}
        row = {
            "parameters": names, "both_to_the_better_value": both, "start": {n: r.parameters[n]["initial"] for n in names},
            "initial_objective": r.objective["initial"],
            "gradient": {"iterations": r.iterations, "evaluations": r.evaluations,
                         "gradient_evaluations": r.gradient_evaluations, "simulated_seconds": g_sim,
                         "wall": g_wall, "objective": g_final, "objective_smoothed": r.objective["tuned"],
                         "best_exact_seen": float(g_best[-1]), "status": r.status,
                         "stages": [{k: s[k] for k in ("smoothing", "status", "iterations", "objective")}
                                    for s in r.stages], "parameters": tuned,
                         "reached_nelder_mead": reverse},
            "nelder_mead": {"iterations": int(res.nit), "evaluations": len(nm_trace), "simulated_seconds": nm_sim,
                            "wall": nm_wall, "objective": nm_final, "message": str(res.message),
                            "parameters": dict(zip(names, pz.values(np.clip(res.x, 0, 1)).tolist())),
                            "reached_gradient": forward, "trace": [[v, w] for v, w in nm_trace]},
        }
        g, nm = row["gradient"], row["nelder_mead"]
        print(f"\n{name}: {', '.join(names)} from {row['start']}, objective {row['initial_objective']:.6f} m/s^2")
        print(f"  gradient:    {g['iterations']:3d} iterations, {g['evaluations']:3d} evaluations "
              f"({g['gradient_evaluations']} gradients), {g_sim:7.1f} s simulated, {g_wall:6.1f} s wall, "
              f"objective {g_final:.6f} ({g['status']}; stages "
              f"{', '.join(str(s['iterations']) for s in r.stages)} iterations)")
        print(f"  Nelder-Mead: {nm['iterations']:3d} iterations, {nm['evaluations']:3d} evaluations, "
              f"{nm_sim:7.1f} s simulated, {nm_wall:6.1f} s wall, objective {nm_final:.6f} ({nm['message']})")
        if forward is None:
            print(f"  Nelder-Mead never within {args.match:g} of the gradient's {g_final:.6f}")
        else:
            print(f"  Nelder-Mead within {args.match:g} of the gradient's value after {forward['evaluations']} "
                  f"evaluations: {forward['simulated_seconds']:.1f} s simulated, {forward['wall']:.1f} s wall = "
                  f"{forward['simulated_ratio']:.2f} x / {forward['wall_ratio']:.2f} x the gradient tuning's whole cost")
        if reverse is None:
            print(f"  gradient never within {args.match:g} of Nelder-Mead's {nm_final:.6f} (best exact seen "
                  f"{g['best_exact_seen']:.6f})")
        else:
            wr = reverse["wall_ratio"]
            print(f"  gradient within {args.match:g} of Nelder-Mead's value after {reverse['evaluations']} "
                  f"evaluations: {reverse['simulated_seconds']:.1f} s simulated, {reverse['wall']:.1f} s wall; "
                  f"Nelder-Mead's whole cost is {reverse['simulated_ratio']:.2f} x / "
                  f"{'-' if wr is None else f'{wr:.2f}'} x that")
        if both is None:
            print(f"  to within {args.match:g} of the better final value {common:.6f}: one never got there")
        else:
            wr = both["wall_ratio"]
            print(f"  to within {args.match:g} of the better final value {common:.6f}: Nelder-Mead "
                  f"{both['nelder_mead_evaluations']} evaluations, gradient {both['gradient_evaluations']}; "
                  f"Nelder-Mead / gradient {both['simulated_ratio']:.2f} x simulated, "
                  f"{'-' if wr is None else f'{wr:.2f}'} x wall")
        print(f"  tuned: gradient {tuned}; Nelder-Mead {nm['parameters']}", flush=True)
        out[name] = row
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
