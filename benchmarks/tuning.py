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
  scaled parameters (each over its range; an LQR weight by its log);
* scipy's ``differential_evolution`` on the same function over the unit
  box (``--popsize`` 10 per parameter, the start in its first population,
  seeded, not polished), its generations capped so that it makes at most
  ``--budget`` evaluations (400: 39 generations on one parameter, 9 on
  four), as Nelder-Mead's ``maxfev`` caps it.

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

Each problem ends with a verdict against each baseline on the issue's
target (at least 10 times fewer simulated seconds, and less wall time, to
the same objective value): MET one way when the ratios above meet it, or
when the baseline never reached the gradient's value and stopped at its
own tolerances; "undecided" when the baseline's budget ran out first and
its whole cost is below the target; NOT met when the gradient tuning never
reached the baseline's value. A problem meets the target against a
baseline when both ways do.

Run: ``python benchmarks/tuning.py`` (about 10 minutes; ``--problems`` for some,
``--baselines nelder-mead`` for one arm).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import time

import numpy as np
from scipy.optimize import differential_evolution, minimize

import mrsuspension as ms
from mrsuspension.control import tuning
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.tuning import LQR_WEIGHTS, tune
from mrsuspension.fileio import json_ready, write_json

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

#: The derivative-free arms, by their flag names.
BASELINES = {"nelder-mead": "Nelder-Mead", "differential-evolution": "DE"}


def commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)), timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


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
    """scipy's Nelder-Mead from the start: ``(trace, iterations, message, y)``,
    ``trace`` the ``(exact value, seconds since the start)`` of each evaluation."""
    f, trace = traced_objective(car, plant, ctrl, pz, roads, duration)
    res = minimize(f, pz.start(), method="Nelder-Mead", options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-6})
    # scipy's own stop (its tolerances) rather than the evaluation budget
    return trace, int(res.nit), str(res.message), np.clip(res.x, 0.0, 1.0), bool(res.success)


def traced_objective(car, plant, ctrl, pz, roads, duration):
    """The baselines' objective over the unit box (the exact law's mean Wk),
    and the ``(value, seconds since now)`` it appends at each evaluation."""
    trace = []
    t0 = time.perf_counter()

    def f(y):
        v = mean_exact(car, plant, with_theta(ctrl, pz, pz.theta(np.clip(y, 0.0, 1.0))), roads, duration)
        trace.append((v, time.perf_counter() - t0))
        return v
    return f, trace


def evolution(car, plant, ctrl, pz, roads, duration, budget, popsize):
    """scipy's differential_evolution over the unit box, the start in its
    first population, not polished: at most ``budget`` evaluations (the
    population, ``popsize`` per parameter, times the generations plus one)."""
    f, trace = traced_objective(car, plant, ctrl, pz, roads, duration)
    n = len(pz.names)
    generations = max(budget // (popsize * n) - 1, 0)
    res = differential_evolution(f, [(0.0, 1.0)] * n, maxiter=generations, popsize=popsize, x0=pz.start(),
                                 polish=False, rng=0)
    return trace, int(res.nit), str(res.message), np.clip(res.x, 0.0, 1.0), bool(res.success)


def first_within(best, target, tol):
    return next((k for k, v in enumerate(best) if v <= target * (1 + tol)), None)


#: The issue's target: the gradient tuning reaches the same objective value
#: with at least this many times fewer simulated seconds, and in less wall time.
TARGET_SIMULATED = 10.0


def meets(sim_ratio, wall_ratio):
    return sim_ratio >= TARGET_SIMULATED and (wall_ratio is None or wall_ratio > 1.0)


def compare(label, base, grad, per_eval, match):
    """One baseline arm against the gradient tuning, both ways, with a verdict each way.

    ``base``: ``trace`` [(value, wall)], ``converged`` (stopped by its own
    tolerances, not its budget); ``grad``: ``best`` (best exact value so far,
    index 0 the start), ``trace`` [(theta, wall)], ``simulated``, ``wall``, ``final``."""
    best = np.minimum.accumulate([v for v, _ in base["trace"]])
    final, sim, wall = float(best[-1]), len(base["trace"]) * per_eval, base["trace"][-1][1]
    g_sim, g_wall, g_final, g_best = grad["simulated"], grad["wall"], grad["final"], grad["best"]
    out = {"evaluations": len(base["trace"]), "simulated_seconds": sim, "wall": wall, "objective": final}

    # the baseline's cost to the gradient tuning's value, against the gradient tuning's whole cost
    hit = first_within(best, g_final, match)
    if hit is not None:
        fw = {"evaluations": hit + 1, "simulated_seconds": (hit + 1) * per_eval, "wall": base["trace"][hit][1]}
        fw.update(simulated_ratio=fw["simulated_seconds"] / g_sim, wall_ratio=fw["wall"] / g_wall)
        fw["verdict"] = "MET" if meets(fw["simulated_ratio"], fw["wall_ratio"]) else "NOT met"
    else:
        # never got there: its whole cost is a lower bound on the ratio
        fw = {"evaluations": None, "simulated_ratio_at_least": sim / g_sim, "wall_ratio_at_least": wall / g_wall}
        if base["converged"]:
            fw["verdict"] = "MET"  # it stopped at its own tolerances above the gradient's value
        else:
            fw["verdict"] = ("MET" if meets(fw["simulated_ratio_at_least"], fw["wall_ratio_at_least"])
                             else "undecided")  # its budget ran out first
    out["reached_gradient"] = fw

    # the gradient tuning's cost to the baseline's value, against the baseline's whole cost
    hit = first_within(g_best, final, match)  # index 0: the start, before any evaluation
    if hit is not None:
        rv = {"evaluations": hit, "simulated_seconds": (hit + 1) * per_eval,
              "wall": grad["trace"][hit - 1][1] if hit else 0.0}
        rv.update(simulated_ratio=sim / rv["simulated_seconds"],
                  wall_ratio=wall / rv["wall"] if rv["wall"] > 0 else None)
        rv["verdict"] = "MET" if meets(rv["simulated_ratio"], rv["wall_ratio"]) else "NOT met"
    else:
        rv = {"evaluations": None, "verdict": "NOT met"}
    out["gradient_reached"] = rv

    # both stopped by the oracle at the same value: the better final one
    common = min(g_final, final)
    hn, hg = first_within(best, common, match), first_within(g_best, common, match)
    out["both_to_the_better_value"] = None if hn is None or hg is None else {
        "target": common, "baseline_evaluations": hn + 1, "gradient_evaluations": hg,
        "simulated_ratio": (hn + 1) / (hg + 1),
        "wall_ratio": base["trace"][hn][1] / grad["trace"][hg - 1][1] if hg else None}
    out["verdict"] = "MET" if fw["verdict"] == rv["verdict"] == "MET" else (
        "undecided" if "undecided" in (fw["verdict"], rv["verdict"]) and "NOT met" not in (fw["verdict"], rv["verdict"])
        else "NOT met")

    def wr(x):
        return "-" if x is None else f"{x:.2f}"
    lines = []
    if fw["evaluations"] is None:
        lines.append(f"{label} never within {match:g} of the gradient's {g_final:.6f} "
                     f"({'stopped at its tolerances' if base['converged'] else 'its budget ran out'}; "
                     f"its whole cost {fw['simulated_ratio_at_least']:.2f} x / {fw['wall_ratio_at_least']:.2f} x "
                     f"the gradient tuning's)")
    else:
        lines.append(f"{label} within {match:g} of the gradient's value after {fw['evaluations']} evaluations: "
                     f"{fw['simulated_seconds']:.1f} s simulated, {fw['wall']:.1f} s wall = "
                     f"{fw['simulated_ratio']:.2f} x / {fw['wall_ratio']:.2f} x the gradient tuning's whole cost")
    if rv["evaluations"] is None:
        lines.append(f"gradient never within {match:g} of {label}'s {final:.6f} (best exact seen {g_best[-1]:.6f})")
    else:
        lines.append(f"gradient within {match:g} of {label}'s value after {rv['evaluations']} evaluations: "
                     f"{rv['simulated_seconds']:.1f} s simulated, {rv['wall']:.1f} s wall; {label}'s whole cost "
                     f"is {rv['simulated_ratio']:.2f} x / {wr(rv['wall_ratio'])} x that")
    b = out["both_to_the_better_value"]
    if b is None:
        lines.append(f"to within {match:g} of the better final value {common:.6f}: one never got there")
    else:
        lines.append(f"to within {match:g} of the better final value {common:.6f}: {label} "
                     f"{b['baseline_evaluations']} evaluations, gradient {b['gradient_evaluations']}; "
                     f"{label} / gradient {b['simulated_ratio']:.2f} x simulated, {wr(b['wall_ratio'])} x wall")
    lines.append(f"verdict against {label} (>= {TARGET_SIMULATED:g} x simulated and > 1 x wall, each way): "
                 f"{label} to the gradient's value {fw['verdict']}, gradient to {label}'s value "
                 f"{rv['verdict']}: {out['verdict']}")
    return out, lines


def summary(out):
    """The results as two tables: each method's run, then each baseline's
    ratios both ways and the verdict (``out`` as the JSON holds it)."""
    def ratio(d, key):
        if d.get("evaluations") is None:
            low = d.get(f"{key}_at_least")
            return "never" if low is None else f">{low:.2f}"
        v = d[key]
        return "-" if v is None else f"{v:.2f}"
    lines = [f"{'problem':24s} {'method':12s} {'iter':>5s} {'evals':>5s} {'grads':>5s} {'sim s':>7s} {'wall s':>7s} "
             f"{'objective':>9s}"]
    for name, row in out.items():
        g = row["gradient"]
        lines.append(f"{name:24s} {'gradient':12s} {g['iterations']:5d} {g['evaluations']:5d} "
                     f"{g['gradient_evaluations']:5d} {g['simulated_seconds']:7.0f} {g['wall']:7.1f} "
                     f"{g['objective']:9.6f}")
        for b, label in BASELINES.items():
            if b in row:
                d = row[b]
                lines.append(f"{'':24s} {label:12s} {d['iterations']:5d} {d['evaluations']:5d} {'':5s} "
                             f"{d['simulated_seconds']:7.0f} {d['wall']:7.1f} {d['objective']:9.6f}")
    lines += ["", "ratios baseline / gradient (sim, wall): the baseline to the gradient's value against the gradient's "
              "whole run; the baseline's whole run against the gradient to the baseline's value (>x: the "
              "baseline never got there, its whole run x the gradient's; never: the gradient never got there)",
              f"{'problem':24s} {'baseline':12s} {'to grad sim':>11s} {'wall':>6s} {'grad to sim':>11s} "
              f"{'wall':>6s}  verdict"]
    for name, row in out.items():
        for b, label in BASELINES.items():
            if b in row:
                fw, rv = row[b]["reached_gradient"], row[b]["gradient_reached"]
                lines.append(f"{name:24s} {label:12s} {ratio(fw, 'simulated_ratio'):>11s} "
                             f"{ratio(fw, 'wall_ratio'):>6s} "
                             f"{ratio(rv, 'simulated_ratio'):>11s} {ratio(rv, 'wall_ratio'):>6s}  {row[b]['verdict']}")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--budget", type=int, default=400, help="most evaluations of each derivative-free method")
    ap.add_argument("--baselines", nargs="+", default=list(BASELINES), choices=list(BASELINES),
                    help="the derivative-free methods run (default: both)")
    ap.add_argument("--popsize", type=int, default=10,
                    help="differential evolution's population per tuned parameter")
    ap.add_argument("--max-iter", type=int, default=50, help="most Ipopt iterations per stage (tune's default)")
    ap.add_argument("--match", type=float, default=1e-3,
                    help="relative distance to the other method's final value that counts as reached")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    for flag, v in (("--seeds", args.seeds), ("--budget", args.budget), ("--popsize", args.popsize),
                    ("--max-iter", args.max_iter)):
        if v < 1:
            ap.error(f"{flag} must be a positive whole number, got {v}")
    if not (args.duration > 0 and np.isfinite(args.duration)):
        ap.error(f"--duration must be a positive number of seconds, got {args.duration:g}")
    if not (0 < args.match < 1):
        ap.error(f"--match must be a relative distance in (0, 1), got {args.match:g}")
    car, mr = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    roads = [ms.iso8608("C", 20.0, seed=k) for k in range(args.seeds)]
    per_eval = args.duration * len(roads)
    print(f"load average {tuple(round(x, 2) for x in os.getloadavg())} on {os.cpu_count()} cores; commit "
          f"{commit()}; {args.seeds} seeds x {args.duration:g} s of ISO C at 20 m/s; reached = within "
          f"{args.match:g} of the other's final value; baselines {', '.join(args.baselines)} (budget "
          f"{args.budget} evaluations each; differential evolution's population {args.popsize} per parameter)")
    out = {}
    verdicts = {b: {} for b in args.baselines}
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
        runs = {}
        for b in args.baselines:
            if b == "nelder-mead":
                runs[b] = nelder_mead(car, plant, ctrl, pz, roads, args.duration, args.budget)
            else:
                runs[b] = evolution(car, plant, ctrl, pz, roads, args.duration, args.budget, args.popsize)
        # the exact law at every point the gradient tuning evaluated (not its cost)
        g_exact = [mean_exact(car, plant, with_theta(ctrl, pz, th), roads, args.duration) for th, _ in g_trace]
        g_best = np.minimum.accumulate([r.objective["initial"], *g_exact])
        g_sim = r.simulated_seconds
        grad = {"best": g_best, "trace": g_trace, "simulated": g_sim, "wall": g_wall, "final": g_final}
        tuned = {n: r.parameters[n]["tuned"] for n in names}
        row = {
            "parameters": names, "start": {n: r.parameters[n]["initial"] for n in names},
            "initial_objective": r.objective["initial"],
            "gradient": {"iterations": r.iterations, "evaluations": r.evaluations,
                         "gradient_evaluations": r.gradient_evaluations, "simulated_seconds": g_sim,
                         "wall": g_wall, "objective": g_final, "objective_smoothed": r.objective["tuned"],
                         "best_exact_seen": float(g_best[-1]), "status": r.status,
                         "stages": [{k: s[k] for k in ("smoothing", "status", "iterations", "objective")}
                                    for s in r.stages], "parameters": tuned},
        }
        g = row["gradient"]
        print(f"\n{name}: {', '.join(names)} from {row['start']}, objective {row['initial_objective']:.6f} m/s^2")
        print(f"  gradient:    {g['iterations']:3d} iterations, {g['evaluations']:3d} evaluations "
              f"({g['gradient_evaluations']} gradients), {g_sim:7.1f} s simulated, {g_wall:6.1f} s wall "
              f"({1e3 * g_wall / max(g['evaluations'], 1):.0f} ms an evaluation), "
              f"objective {g_final:.6f} ({g['status']}; stages "
              f"{', '.join(str(s['iterations']) for s in r.stages)} iterations)")
        lines = []
        for b, (trace, nit, message, y, converged) in runs.items():
            label = BASELINES[b]
            cmp, more = compare(label, {"trace": trace, "converged": converged}, grad, per_eval, args.match)
            cmp.update(iterations=nit, message=message, stopped_by_tolerance=converged,
                       parameters=dict(zip(names, pz.values(y).tolist())), trace=[[v, w] for v, w in trace])
            row[b] = cmp
            verdicts[b][name] = cmp["verdict"]
            print(f"  {label + ':':12s} {nit:3d} iterations, {cmp['evaluations']:3d} evaluations, "
                  f"{cmp['simulated_seconds']:7.1f} s simulated, {cmp['wall']:6.1f} s wall "
                  f"({1e3 * cmp['wall'] / cmp['evaluations']:.0f} ms an evaluation), "
                  f"objective {cmp['objective']:.6f} ({message})")
            lines += more
        for line in lines:
            print(f"  {line}")
        print(f"  tuned: gradient {tuned}; " + "; ".join(f"{BASELINES[b]} {row[b]['parameters']}" for b in runs),
              flush=True)
        out[name] = row
    print("\n" + "\n".join(summary(out)))
    print(f"\nverdict (>= {TARGET_SIMULATED:g} x fewer simulated seconds and less wall time to the same value, "
          f"both ways):")
    for b, per in verdicts.items():
        met = [n for n, v in per.items() if v == "MET"]
        print(f"  against {BASELINES[b]}: {len(met)} of {len(per)} met"
              + "".join(f"\n    {n:24s} {v}" for n, v in per.items()))
    overall = all(v == "MET" for per in verdicts.values() for v in per.values())
    print(f"  overall: {'MET' if overall else 'NOT met'}")
    print(f"load average at the end {tuple(round(x, 2) for x in os.getloadavg())}")
    if args.json:
        write_json(args.json, json_ready(out), overwrite=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
