"""Identification speed: the modified Bouc-Wen damper fitted to the measured sine tests.

The case: Spencer's modified Bouc-Wen model fitted jointly to the five measured
10 mm / 1 Hz sine tests (``sine_tests()``, names starting ``10mm``; 0 to 1 A,
about 11 500 samples each at 1 ms), the first 1.5 s of each test left out of
the residual (the stroke ramps up), from the preset ``spencer1997`` rescaled to
amperes (``fit._start``), with ``A``, ``n``, ``x0`` and ``eta`` held at their
starting values (eleven free parameters, the offset force ``f0`` among them). The residual is each test's simulated
minus measured force over the samples at ``t - t0 >= 1.5 s``, divided by that
test's measured force's standard deviation; the cost is half its sum of
squares.

Compares, in one process:

* ours: ``mrsuspension.identify.fitting.fit('modified-bouc-wen', tests, start='spencer1997',
  skip=1.5, fix=['A', 'n', 'x0', 'eta'])``: Ipopt with the exact gradient
  and the Gauss-Newton Hessian, the residual's Jacobian from forward
  sensitivities through a compiled CasADi simulation (the tests on threads).
  Timed after an untimed warm-up call (``max_iter=1``) that builds and loads
  the compiled blocks, which a first call on a new machine also compiles;
  the warm-up's time is printed too.
* the baseline: ``scipy.optimize.least_squares`` (``method='trf'``, its default
  ``jac='2-point'`` finite differences) on a plain-Python simulation of the
  same equations: the same two-stage L-stable SDIRK (Alexander, ``gamma = 1 -
  1/sqrt(2)``) at the same internal step (0.25 ms, four steps per 1 ms
  sample), each stage solved by Newton's method on the three states
  (``z``, ``y``, ``u_filtered``) with the analytic Jacobian, the same
  starting guesses and the same stopping rule as the library's
  ``fast_newton`` (``|G| < 1e-12`` or ``|step| < 1e-15``, at most 50
  iterations); the same smooth ``|q|`` and ``|z|`` (``q tanh(q/eps)``,
  ``sqrt(z^2 + eps_z^2)``, ``eps_z`` from the starting values, as the
  library's DAE has it); the stroke at the stage times from the same cubic
  Hermite interpolant of the measured displacement and velocity. One Python
  loop per test over scalar ``math`` (faster than numpy on three-element
  states), the tests one after the other. The same start, free parameters,
  bounds, and scaling (``x_scale`` = the starting magnitudes, and 1 N for the
  offset ``f0``, which starts at 0, as ``fit`` scales it); the offset is added
  to the force as in the library's model.

First the two simulations are checked against each other at the starting
values: the largest per-test ``100 rms(F_python - F_casadi) / std(F_measured)``
must be below 0.5 % (the script exits with status 1 otherwise).

Then ours runs and its final cost and wall time are recorded; then the
baseline runs until its cost first comes within 1 % of ours (the time of that
evaluation is its time), until it stops by itself, or until the wall-clock cap
(``--cap``), whichever comes first. The table gives each method's final cost,
overall NRMSE (root mean square of the tests' NRMSE), iterations and residual
evaluations, seconds and the ratio to ours.

Run::

    python benchmarks/identification.py                 # about 15 min: the baseline is capped at 600 s
    python benchmarks/identification.py --quick         # 2 tests, 20 Ipopt iterations, baseline capped at 120 s
    python benchmarks/identification.py --cap 3600      # let the baseline run longer
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np
from scipy.optimize import least_squares

from mrsuspension.identify import fitting as mfit
from mrsuspension.identify import problem
from mrsuspension.identify.data import sine_tests
from mrsuspension.simulation.stepper import SDIRK_GAMMA
from mrsuspension.model.parameters import ParameterError

MODEL = "modified-bouc-wen"
SKIP = 1.5
FIXED = ["A", "n", "x0", "eta"]
#: ours counts as reached when the baseline's cost is within this factor of it
REACH = 1.01


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import casadi
    import scipy
    return (f"{platform.platform()}, nproc {os.cpu_count()}, {cpu}, python {platform.python_version()}, "
            f"numpy {np.__version__}, scipy {scipy.__version__}, casadi {casadi.__version__}, "
            f"load {tuple(round(x, 2) for x in os.getloadavg())}")


class PythonSimulation:
    """One test's force along its measured stroke, in plain Python."""

    def __init__(self, dataset, names, p0, smoothing, max_step):
        self.dataset = dataset
        self.names = names
        self.ns = ns = max(1, int(math.ceil(float(np.max(np.diff(dataset.t))) / max_step - 1e-9)))
        stroke = problem.stroke_at(dataset, ns)            # 2 x 2ns x intervals
        # interval-major Python floats: the loop reads them one by one
        self.xs = stroke[0].T.ravel().tolist()
        self.vs = stroke[1].T.ravel().tolist()
        self.dt = np.diff(dataset.t).tolist()
        self.cmd = dataset.command[:-1].tolist()
        self.x_start, self.u_start = float(dataset.x[0]), float(dataset.command[0])
        v = dict(zip(names, p0))
        # as in the library's DAE: eps_z is a number taken from the starting values
        self.eps_z = 1e-6 * (v["A"] / (v["beta"] + v["gamma"])) ** (1.0 / v["n"])
        self.eps = float(smoothing)
        self.mask = dataset.t[1:] - dataset.t[0] >= SKIP
        self.measured = dataset.force[1:][self.mask]
        self.sigma = float(np.std(self.measured))

    def forces(self, p):
        """Forces at ``t_1 .. t_n`` [N] for the parameter vector ``p`` (SI)."""
        v = dict(zip(self.names, (float(a) for a in p)))
        c0a, c0b, c1a, c1b = v["c0a"], v["c0b"], v["c1a"], v["c1b"]
        k0, k1, x0, f0 = v["k0"], v["k1"], v["x0"], v.get("f0", 0.0)
        aa, ab, gam, bet, A, n, eta = v["alpha_a"], v["alpha_b"], v["gamma"], v["beta"], v["A"], v["n"], v["eta"]
        eps, ez2 = self.eps, self.eps_z ** 2
        tanh, sqrt = math.tanh, math.sqrt
        ns, g = self.ns, SDIRK_GAMMA
        ratio = (1.0 - g) / g
        xs, vs, dts, cmds = self.xs, self.vs, self.dt, self.cmd

        def stage(z, y, u, cz, cy, cu, x, vel, c, gh):
            # Newton on Y - c - gh f(Y) = 0, three states, analytic Jacobian
            for _ in range(50):
                alpha, c0, c1 = aa + ab * u, c0a + c0b * u, c1a + c1b * u
                D = c0 + c1
                yd = (alpha * z + c0 * vel + k0 * (x - y)) / D
                q = vel - yd
                th = tanh(q / eps)
                sa = q * th
                az2 = z * z + ez2
                az = sqrt(az2)
                azn1 = az ** (n - 1.0)
                azn = azn1 * az
                zd = -gam * sa * azn1 * z - bet * q * azn + A * q
                ud = -eta * (u - c)
                Gz, Gy, Gu = z - cz - gh * zd, y - cy - gh * yd, u - cu - gh * ud
                if max(abs(Gz), abs(Gy), abs(Gu)) < 1e-12:
                    break
                # partial derivatives of the rates
                fyz, fyy = alpha / D, -k0 / D
                fyu = (ab * z + c0b * vel - yd * (c0b + c1b)) / D
                dzq = -gam * (th + q * (1.0 - th * th) / eps) * azn1 * z - bet * azn + A
                fzz = (-gam * sa * azn1 * ((n - 1.0) * z * z / az2 + 1.0) - bet * q * n * azn1 * z / az
                       - dzq * fyz)
                fzy, fzu = -dzq * fyy, -dzq * fyu
                # the u row is decoupled (its rate is linear in u alone): back-substitute
                du = -Gu / (1.0 + gh * eta)
                rz, ry = -Gz + gh * fzu * du, -Gy + gh * fyu * du
                a11, a12, a21, a22 = 1.0 - gh * fzz, -gh * fzy, -gh * fyz, 1.0 - gh * fyy
                det = a11 * a22 - a12 * a21
                dz, dy = (rz * a22 - a12 * ry) / det, (a11 * ry - a21 * rz) / det
                z, y, u = z + dz, y + dy, u + du
                if max(abs(dz), abs(dy), abs(du)) < 1e-15:
                    break
            return z, y, u

        z, y, u = 0.0, self.x_start, self.u_start        # the rest state
        out = []
        k = 0
        for dt, c in zip(dts, cmds):
            h = dt / ns
            gh = g * h
            for _ in range(ns):
                x1, v1, x2, v2 = xs[k], vs[k], xs[k + 1], vs[k + 1]
                k += 2
                z1, y1, u1 = stage(z, y, u, z, y, u, x1, v1, c, gh)
                cz, cy, cu = z + ratio * (z1 - z), y + ratio * (y1 - y), u + ratio * (u1 - u)
                # stage 2 starts from stage 1's rate carried over the whole step, as the library's does
                z, y, u = stage(cz + z1 - z, cy + y1 - y, cu + u1 - u, cz, cy, cu, x2, v2, c, gh)
            c0, c1 = c0a + c0b * u, c1a + c1b * u
            yd = ((aa + ab * u) * z + c0 * v2 + k0 * (x2 - y)) / (c0 + c1)
            out.append(c1 * yd + k1 * (x2 - x0) + f0)
        return np.array(out)

    def residual(self, p):
        return (self.forces(p)[self.mask] - self.measured) / self.sigma


class Stop(Exception):
    """Raised from the residual to end the baseline's run."""


def run_baseline(sims, p0, free, lo, hi, scales, target, cap, max_nfev):
    """least_squares from ``p0``; stops at ``target`` cost or ``cap`` seconds."""
    state = {"nfev": 0, "best": math.inf, "best_p": None, "reached": None, "trace": []}
    start = time.perf_counter()

    def fun(theta):
        p = p0.copy()
        p[free] = theta
        r = np.concatenate([s.residual(p) for s in sims])
        cost = 0.5 * float(r @ r)
        now = time.perf_counter() - start
        state["nfev"] += 1
        if cost < state["best"]:
            state["best"], state["best_p"] = cost, p
            state["trace"].append((now, cost))
        if cost <= REACH * target:
            state["reached"] = now
            raise Stop
        if now > cap:
            raise Stop
        return r

    status = "stopped"
    try:
        sol = least_squares(fun, p0[free], jac="2-point", method="trf", bounds=(lo, hi), x_scale=scales,
                            max_nfev=max_nfev)
        status = f"least_squares finished: {sol.message}"
        if 0.5 * float(sol.fun @ sol.fun) < state["best"]:
            p = p0.copy()
            p[free] = sol.x
            state["best"], state["best_p"] = 0.5 * float(sol.fun @ sol.fun), p
    except Stop:
        status = "reached ours" if state["reached"] is not None else f"capped at {cap:g} s"
    state["seconds"] = time.perf_counter() - start if state["reached"] is None else state["reached"]
    state["status"] = status
    return state


def nrmse_of(sims, p):
    per = [100.0 * math.sqrt(float(np.mean(s.residual(p) ** 2))) for s in sims]
    return per, math.sqrt(float(np.mean(np.square(per))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-iter", type=int, default=None,
                    help="Ipopt's iteration limit (default fit's 200, 20 with --quick)")
    ap.add_argument("--cap", type=float, default=None,
                    help="wall-clock cap of the baseline [s] (default 600, 120 with --quick)")
    ap.add_argument("--max-nfev", type=int, default=None, help="least_squares' evaluation limit (default its own)")
    ap.add_argument("--quick", action="store_true", help="only the 0 A and 1 A tests, a shorter cap: a smoke run")
    args = ap.parse_args()
    cap = args.cap if args.cap is not None else (120.0 if args.quick else 600.0)
    max_iter = args.max_iter if args.max_iter is not None else (20 if args.quick else 200)
    print(machine())
    tests = [d for d in sine_tests() if d.name.startswith("10mm")]
    if args.quick:
        # the two ends of the command range, so the per-ampere terms are still identified
        tests = [tests[0], tests[-1]]
    print(f"tests: {', '.join(d.name for d in tests)} ({sum(d.n for d in tests)} samples), skip {SKIP:g} s, "
          f"fixed {', '.join(FIXED)}")

    # the start exactly as fit() makes it
    start = mfit.fit_start(MODEL, tests, "spencer1997")
    names = list(start.parameters)
    p0 = np.array([start.parameters[k].value for k in names], dtype=float)
    free = [i for i, k in enumerate(names) if k not in FIXED]
    lo, hi = mfit._bounds(start, None)
    lo, hi = np.array([lo[i] for i in free]), np.array([hi[i] for i in free])
    # as fit() scales them: by the starting magnitude, or by the bounds' for a start at 0 (the offset f0)
    scales = np.array([abs(p0[i]) if p0[i] != 0 else mfit._magnitude(lo_i, hi_i)
                       for i, lo_i, hi_i in zip(free, lo, hi)])
    sims = [PythonSimulation(d, names, p0, start.smoothing, mfit.DEFAULT_MAX_STEP) for d in tests]

    # agreement of the two simulations at the start
    t = time.perf_counter()
    pred = mfit.predict(start, tests, skip=SKIP)
    t_pred = time.perf_counter() - t
    t = time.perf_counter()
    py = [s.forces(p0) for s in sims]
    t_py = time.perf_counter() - t
    diffs = [100.0 * math.sqrt(float(np.mean((f[s.mask] - fc[1:][s.mask]) ** 2))) / s.sigma
             for s, f, fc in zip(sims, py, pred.force)]
    worst = max(diffs)
    print("agreement at the start: 100 rms(F_python - F_casadi) / std(F_measured) per test "
          + ", ".join(f"{d:.2e} %" for d in diffs) + f"; largest {worst:.2e} % (required < 0.5 %)")
    print(f"one simulation of every test: CasADi predict {t_pred:.2f} s (first call: graph built, library "
          f"loaded or compiled), Python {t_py:.2f} s")
    if not worst < 0.5:
        print("the two simulations disagree: no comparison")
        return 1

    # warm-up: builds (and on a new machine compiles) the sensitivity blocks
    t = time.perf_counter()
    try:
        mfit.fit(MODEL, tests, start="spencer1997", skip=SKIP, fix=FIXED, max_iter=1)
    except mfit.FitError:
        pass
    warm = time.perf_counter() - t

    trace = []

    def progress(i, c, s):
        trace.append((i, c, s, evals["n"]))  # the simulations so far: where each iteration's went
        if i % 10 == 0:
            print(f"  ours: iteration {i}, cost {c:.6g}, {s:.1f} s", flush=True)

    # count ours' residual evaluations (each with its Jacobian) and their time, as the baseline's are counted
    evals = {"n": 0, "seconds": 0.0}
    at = problem.LeastSquares.at

    def counted(self, theta):
        before, t0 = self.evaluations, time.perf_counter()
        out = at(self, theta)
        if self.evaluations > before:
            evals["n"] += 1
            evals["seconds"] += time.perf_counter() - t0
        return out

    problem.LeastSquares.at = counted
    t = time.perf_counter()
    try:
        ours = mfit.fit(MODEL, tests, start="spencer1997", skip=SKIP, fix=FIXED, max_iter=max_iter,
                        progress=progress)
    except (mfit.FitError, ParameterError) as exc:
        # no cost to race to: say where it got and stop
        last = f"; its last iteration {trace[-1][0]}, cost {trace[-1][1]:.6g}" if trace else ""
        print(f"ours failed after {time.perf_counter() - t:.1f} s: {exc}{last}")
        return 1
    t_ours = time.perf_counter() - t
    p_ours = np.array([ours.damper.parameters[k].value for k in names], dtype=float)
    # the cost from the fit's own NRMSE (the same samples and scaling as its residual)
    cost_ours = 0.5 * sum(int(s.mask.sum()) * (ours.nrmse[s.dataset.name] / 100.0) ** 2 for s in sims)
    per_py, _ = nrmse_of(sims, p_ours)
    print(f"ours: {ours.status} after {ours.iterations} iterations, {t_ours:.1f} s (warm-up call {warm:.1f} s); "
          f"cost {cost_ours:.6g} (Ipopt's last {trace[-1][1]:.6g}; the Python simulation at its optimum "
          f"{0.5 * sum(int(s.mask.sum()) * (e / 100.0) ** 2 for s, e in zip(sims, per_py)):.6g})")
    print(f"ours: {evals['n']} residuals with their Jacobians, {1e3 * evals['seconds'] / max(1, evals['n']):.0f} ms "
          f"each ({evals['seconds']:.1f} s of the {t_ours:.1f} s)")
    # each iteration's simulations beyond its accepted point are trial points the line search rejected
    per = np.diff([0] + [n for *_, n in trace])
    rejected = {i: int(k) - 1 for (i, *_), k in zip(trace[1:], per[1:]) if k > 1}
    print(f"ours: {per[0]} to the start (its scaling included), {len(trace) - 1} accepted iterates, "
          f"{sum(rejected.values())} rejected trial points (iterations "
          + (", ".join(f"{i}" + (f" x{k}" if k > 1 else "") for i, k in rejected.items()) or "none")
          + f"), {evals['n'] - trace[-1][3]} after Ipopt (the optimum on its bounds, the statistics)")
    print(f"load {tuple(round(x, 2) for x in os.getloadavg())}")

    base = run_baseline(sims, p0, free, lo, hi, scales, cost_ours, cap, args.max_nfev)
    per_b, overall_b = nrmse_of(sims, base["best_p"])
    reached = base["reached"] is not None
    print(f"baseline: {base['status']}; {base['nfev']} residual evaluations (Jacobians by {len(free)} more each)")
    if not reached:
        print(f"baseline did not reach ours in {base['seconds']:.0f} s: its cost then {base['best']:.6g} "
              f"({base['best'] / cost_ours:.2f}x ours)")
        # the other way round: when ours first got to the baseline's best cost
        first = next(((i, c, sec) for i, c, sec, _ in trace if c <= base["best"]), None)
        if first is not None:
            print(f"ours reached the baseline's best cost {base['best']:.6g} at iteration {first[0]}, "
                  f"{first[2]:.1f} s: {base['seconds'] / max(first[2], 1e-9):.1f}x faster to the same cost")
    shown = set()
    for when, cost in base["trace"]:
        if f"{cost:.4g}" not in shown:  # perturbed points improve on the last by rounding: one line per level
            shown.add(f"{cost:.4g}")
            print(f"  baseline best cost {cost:.4g} at {when:.1f} s")

    its_b = base["nfev"] // (len(free) + 1)
    rows = [("ours: fit (Ipopt, CasADi sensitivities)", cost_ours, ours.nrmse_overall,
             f"{ours.iterations} it / {evals['n']} ev", t_ours, 1.0),
            ("least_squares trf, 2-point, Python SDIRK", base["best"], overall_b,
             f"~{its_b} it / {base['nfev']} ev", base["seconds"], base["seconds"] / t_ours)]
    print()
    print(f"{'method':42s} {'final cost':>12s} {'NRMSE %':>8s} {'iterations/evals':>20s} {'seconds':>9s} "
          f"{'ratio':>8s}")
    for name, cost, nr, it, sec, ratio in rows:
        mark = "" if name.startswith("ours") or reached else " (cap: did not reach ours)"
        bound = "" if name.startswith("ours") or reached else ">"
        print(f"{name:42s} {cost:12.6g} {nr:8.3f} {it:>20s} {sec:9.1f} {bound + f'{ratio:.1f}x':>8s}{mark}")
    print("NRMSE per test, ours: " + ", ".join(f"{k} {v:.2f} %" for k, v in ours.nrmse.items()))
    print("NRMSE per test, baseline: " + ", ".join(f"{s.dataset.name} {v:.2f} %" for s, v in zip(sims, per_b)))
    print(f"load at the end {tuple(round(x, 2) for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
