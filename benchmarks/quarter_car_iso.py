"""Speed benchmark: Spencer quarter car over an ISO 8608 class C road.

Compares, side by side in one process, on one machine:

(a) the toolkit, ``mrsuspension.simulate`` (CasADi + IDAS/CVODES; timed as a
    whole call, model construction, road sampling and equilibrium included;
    many-sine roads are sampled by default, ``road_step='auto'``, as a cubic
    Hermite interpolant read a page at a time),
(b) ``scipy.integrate.solve_ivp`` (LSODA and Radau) on a plain-numpy
    right-hand side written here, independently of the library, from the
    equations: thesis eq. 3.2 with Spencer's modified Bouc-Wen in the corrected
    form (``c0 (x' - y')``, standard Bouc-Wen rate), with the same smooth forms
    and smoothing values as the library. The road is given to scipy either as
    the exact sum of sines (vectorised numpy over the waves) or as a
    ``scipy.interpolate.CubicSpline`` of samples (built inside the timed call).

Both start from the static equilibrium given by
``QuarterCarModel(car, damper, road).equilibrium(command)`` and return the same
output grid (dt = 1 ms over 10 s). The script checks that the results agree
(max |z_b difference| and max |body acceleration difference|, each relative to
the range of the toolkit's signal) and prints a table of wall times.

Run::

    python benchmarks/quarter_car_iso.py [--repeats N] [--quick]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import subprocess
import sys
import time

import casadi
import numpy as np
import scipy
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

import mrsuspension as ms
from mrsuspension.roads import sampled

DURATION = 10.0  # s
DT = 1e-3        # s, output grid
SPEED = 20.0     # m/s
COMMAND = 1.0    # V, constant
#: (rtol, atol) settings; atol applies to every state (m, m/s, V).
TOLERANCES = [(1e-6, 1e-9), (1e-4, 1e-7)]
#: Agreement required between the toolkit and scipy, relative to the signal's
#: range, per tolerance setting: (z_b, body acceleration).
AGREEMENT = {1e-6: (1e-4, 1e-3), 1e-4: (1e-3, 1e-2)}
#: A method whose first run takes longer than this [s] is not repeated.
SLOW = 5.0


# ----------------------------------------------------------------------------
# Independent plain-numpy model (not using the library's equations)
# ----------------------------------------------------------------------------
class NumpyQuarterCar:
    """Quarter car (thesis eq. 3.2) with Spencer's modified Bouc-Wen damper.

    States ``s = [z_b, v_b, z_w, v_w, z, y, u_f]`` (m, m/s, m, m/s, m, m, V)::

        x = z_b - z_w, v = v_b - v_w            (extension and its rate)
        alpha, c0, c1 = a_a + a_b u_f, c0a + c0b u_f, c1a + c1b u_f
        y'  = (alpha z + c0 v + k0 (x - y)) / (c0 + c1)
        q   = v - y'
        z'  = -gamma |q| |z|^(n-1) z - beta q |z|^n + A q
        u_f' = -eta (u_f - u)
        F   = c1 y' + k1 (x - x0) + c_b v       (parallel passive c_b)
        M_b z_b'' = -k_b x - F
        M_w z_w'' =  k_b x + F + k_w (z_r - z_w) + c_w (z_r' - v_w)

    with ``|q| -> q tanh(q / eps)``, ``|z| -> sqrt(z^2 + eps_z^2)``,
    ``eps`` the damper's smoothing [m/s] and
    ``eps_z = 1e-6 (A / (beta + gamma))^(1/n)`` [m].
    """

    def __init__(self, car_values: dict, damper_values: dict, smoothing: float, command: float):
        self.__dict__.update({k: float(v) for k, v in car_values.items()})
        self.__dict__.update({k: float(v) for k, v in damper_values.items()})
        self.eps = float(smoothing)
        self.eps_z = 1e-6 * (self.A / (self.beta + self.gamma)) ** (1.0 / self.n)
        self.u = float(command)
        self.road = None  # callable t -> (z_r, z_r')

    def _core(self, s, zr, zrd, tanh, sqrt):
        """Rates and body acceleration; works on floats (math) and arrays (numpy)."""
        zb, vb, zw, vw, z, y, uf = s
        x, v = zb - zw, vb - vw
        alpha = self.alpha_a + self.alpha_b * uf
        c0 = self.c0a + self.c0b * uf
        c1 = self.c1a + self.c1b * uf
        ydot = (alpha * z + c0 * v + self.k0 * (x - y)) / (c0 + c1)
        q = v - ydot
        az = sqrt(z * z + self.eps_z * self.eps_z)
        zdot = (-self.gamma * q * tanh(q / self.eps) * az ** (self.n - 1) * z
                - self.beta * q * az ** self.n + self.A * q)
        f = c1 * ydot + self.k1 * (x - self.x0) + self.c_b * v
        ab = (-self.k_b * x - f) / self.m_b
        aw = (self.k_b * x + f + self.k_w * (zr - zw) + self.c_w * (zrd - vw)) / self.m_w
        ufdot = -self.eta * (uf - self.u)
        return vb, ab, vw, aw, zdot, ydot, ufdot

    def rhs(self, t, s):
        zr, zrd = self.road(t)
        return np.array(self._core(s, zr, zrd, math.tanh, math.sqrt))

    def body_acceleration(self, t, S):
        zr, zrd = self.road(t)
        return self._core(S, zr, zrd, np.tanh, np.sqrt)[1]

    def jac(self, t, s):
        """Analytic Jacobian d rhs / d s (7 x 7)."""
        zb, vb, zw, vw, z, y, uf = s
        x, v = zb - zw, vb - vw
        alpha = self.alpha_a + self.alpha_b * uf
        c0 = self.c0a + self.c0b * uf
        c1 = self.c1a + self.c1b * uf
        D = c0 + c1
        N = alpha * z + c0 * v + self.k0 * (x - y)
        ydot = N / D
        # d ydot / d (x, v, z, y, uf)
        gy = np.array([self.k0 / D, c0 / D, alpha / D, -self.k0 / D,
                       (self.alpha_b * z + self.c0b * v) / D - N * (self.c0b + self.c1b) / D ** 2])
        # d (x, v, z, y, uf) / d s
        E = np.zeros((5, 7))
        E[0, 0], E[0, 2] = 1.0, -1.0
        E[1, 1], E[1, 3] = 1.0, -1.0
        E[2, 4] = E[3, 5] = E[4, 6] = 1.0
        dydot = gy @ E
        q = v - ydot
        dq = E[1] - dydot
        th = math.tanh(q / self.eps)
        S = q * th
        dS = th + (q / self.eps) * (1.0 - th * th)
        n = self.n
        az = math.sqrt(z * z + self.eps_z * self.eps_z)
        dzdot_dq = -self.gamma * dS * az ** (n - 1) * z - self.beta * az ** n + self.A
        dzdot_dz = (-self.gamma * S * ((n - 1) * az ** (n - 3) * z * z + az ** (n - 1))
                    - self.beta * q * n * az ** (n - 2) * z)
        dzdot = dzdot_dq * dq
        dzdot[4] += dzdot_dz
        df = c1 * dydot + self.k1 * E[0] + self.c_b * E[1]
        df[6] += self.c1b * ydot
        J = np.zeros((7, 7))
        J[0, 1] = 1.0
        J[1] = (-self.k_b * E[0] - df) / self.m_b
        J[2, 3] = 1.0
        J[3] = (self.k_b * E[0] + df) / self.m_w
        J[3, 2] -= self.k_w / self.m_w
        J[3, 3] -= self.c_w / self.m_w
        J[4] = dzdot
        J[5] = dydot
        J[6, 6] = -self.eta
        return J


STATE_NAMES = ["z_b", "v_b", "z_w", "v_w", "z", "y", "u_filtered"]


def numpy_setup(car, damper, road, command=COMMAND):
    """The plain-numpy model of ``car`` and ``damper`` and its start: the
    library's static equilibrium ``QuarterCarModel(car, damper, road).equilibrium``
    as the state list ``[z_b, v_b, z_w, v_w, z, y, u_f]``."""
    eq = ms.QuarterCarModel(car, damper, road).equilibrium(command)
    x0 = [eq["states"][k] for k in STATE_NAMES]
    model = NumpyQuarterCar(car.parameters.valuesdict(), damper.parameters.valuesdict(), damper.smoothing, command)
    return model, x0


def exact_road(road):
    """Sum of sines, vectorised over the waves: t -> (z_r, z_r')."""
    a = np.asarray(road.amplitudes)
    w = np.asarray(road.frequencies)
    ph = np.asarray(road.phases)
    aw = a * w

    def f(t):
        arg = np.multiply.outer(t, w) + ph
        return np.sin(arg) @ a, np.cos(arg) @ aw
    return f


def spline_road(road, t0, t1):
    """Cubic spline of the exact road sampled at 1/40 of its shortest period.

    Same sample step as the toolkit's ``road_step='auto'``; built with plain
    numpy, chunked to bound memory.
    """
    a = np.asarray(road.amplitudes)
    w = np.asarray(road.frequencies)
    ph = np.asarray(road.phases)
    step = 1.0 / (40.0 * np.max(np.abs(w)) / (2 * math.pi))
    tt = np.arange(t0 - 2 * step, t1 + 3 * step, step)
    zr = np.concatenate([np.sin(np.multiply.outer(c, w) + ph) @ a for c in np.array_split(tt, 1 + tt.size // 2000)])
    cs = CubicSpline(tt, zr)
    dcs = cs.derivative()

    def f(t):
        return cs(t), dcs(t)
    return f


# ----------------------------------------------------------------------------
# Runs
# ----------------------------------------------------------------------------
def run_toolkit(car, damper, road, rtol, atol, **kw):
    r = ms.simulate(car, damper, road, duration=DURATION, dt=DT, command=COMMAND, rtol=rtol, atol=atol, **kw)
    return {"t": r.t, "z_b": r["z_b"], "a_b": r["body_acceleration"],
            "steps": r.stats.get("nsteps"), "nfev": r.stats.get("nfevals"), "njev": r.stats.get("nlinsetups"),
            "integrator_time": r.stats["wall_time"]}


def run_scipy(model: NumpyQuarterCar, road, x0, method, road_kind, rtol, atol, jac):
    grid = ms.time_grid(DURATION, DT)
    model.road = exact_road(road) if road_kind == "exact" else spline_road(road, grid[0], grid[-1])
    opts = {"jac": model.jac} if jac == "analytic" else {}
    sol = solve_ivp(model.rhs, (grid[0], grid[-1]), x0, method=method, t_eval=grid, rtol=rtol, atol=atol,
                    **opts)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
    return {"t": sol.t, "z_b": sol.y[0], "a_b": model.body_acceleration(sol.t, sol.y),
            "steps": None, "nfev": sol.nfev, "njev": sol.njev, "nlu": sol.nlu}


def timed_round_robin(methods, repeats, slow=SLOW):
    """Time every method ``repeats`` times, one round over all methods per repeat.

    Interleaving spreads any background load over all methods alike. A
    method whose first run took longer than ``slow`` seconds is not repeated
    (its timing noise is small next to its length). Returns, per method,
    ``(median time, number of runs, last output)``.
    """
    times = {label: [] for label, _ in methods}
    outs = {}
    for rep in range(repeats):
        for label, fn in methods:
            if rep > 0 and times[label][0] > slow:
                continue
            t0 = time.perf_counter()
            outs[label] = fn()
            times[label].append(time.perf_counter() - t0)
    return {label: (statistics.median(times[label]), len(times[label]), outs[label]) for label, _ in methods}


def rel_diff(a, b, ref):
    return float(np.max(np.abs(a - b)) / (np.max(ref) - np.min(ref)))


def machine_facts() -> list[str]:
    def sh(cmd):
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=10).stdout.strip()
        except Exception as exc:  # the facts are informative only
            return f"({exc})"
    cpu = sh("lscpu | grep 'Model name'").split(":", 1)[-1].strip()
    return [source_fact(),
            f"nproc: {sh('nproc')}",
            f"CPU: {cpu}",
            f"OPENBLAS env: {sh('env | grep OPENBLAS') or '(none)'}",
            f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"casadi {casadi.__version__}, mrsuspension {ms.__version__}",
            f"load average at start: {load_average()}"]


def load_average() -> str:
    """The 1, 5 and 15 minute load averages (a busy machine makes every time longer)."""
    try:
        with open("/proc/loadavg") as fh:
            return " ".join(fh.read().split()[:3])
    except OSError:
        return "(unknown)"


def source_fact() -> str:
    """Which library source was measured: its folder and, in a git checkout, the commit
    (read-only git queries; 'local changes' if mrsuspension/ differs from it)."""
    import os
    pkg = os.path.dirname(os.path.abspath(ms.__file__))
    repo = os.path.dirname(pkg)
    try:
        head = subprocess.run(["git", "-C", repo, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", repo, "status", "--porcelain", "--", pkg], capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head, dirty = "", ""
    where = f"commit {head}" + (" with local changes" if dirty else "") if head else "not a git checkout"
    return f"mrsuspension {ms.__version__} from {os.path.basename(repo)}/{os.path.basename(pkg)}, {where}"


def check_jacobian(model, x0, road):
    """Analytic Jacobian against central differences at a moving state (sanity)."""
    model.road = exact_road(road)
    s = np.array(x0) + np.array([1e-3, 0.05, -5e-4, -0.2, 1e-3, 2e-3, 0.01])
    J = model.jac(0.3, s)
    Jfd = np.zeros_like(J)
    for k in range(s.size):
        h = 1e-7 * max(1.0, abs(s[k]))
        e = np.zeros_like(s)
        e[k] = h
        Jfd[:, k] = (model.rhs(0.3, s + e) - model.rhs(0.3, s - e)) / (2 * h)
    return float(np.max(np.abs(J - Jfd)) / np.max(np.abs(Jfd)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per method (median reported)")
    ap.add_argument("--quick", action="store_true",
                    help="one repeat, first tolerance setting only, no toolkit extra rows")
    ap.add_argument("--seed", type=int, default=1, help="ISO road phase seed")
    args = ap.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    tolerances = TOLERANCES[:1] if args.quick else TOLERANCES

    print("\n".join(machine_facts()))
    car = ms.load_vehicle("thesis")
    damper = ms.load_damper("spencer1997")
    road = ms.iso8608("C", SPEED, seed=args.seed)
    model, x0 = numpy_setup(car, damper, road)
    # Independent check of the starting point: at rest (z = 0, y = x, u_f = u)
    # the body balances k_b x + k1 (x - x0) = 0, and the tyre then carries no
    # dynamic load, so z_w = z_r(0) and z_b = z_w + k1 x0 / (k_b + k1).
    zr0 = exact_road(road)(0.0)[0]
    x_eq = model.k1 * model.x0 / (model.k_b + model.k1)
    mine = np.array([zr0 + x_eq, 0.0, zr0, 0.0, 0.0, x_eq, COMMAND])
    print(f"equilibrium from the library vs by hand: max |difference| {np.max(np.abs(mine - x0)):.1e} "
          f"(z_b - z_w = {x_eq * 1e3:.3f} mm from the accumulator force)")
    print(f"road: {road.describe()}, highest frequency {road.max_frequency():.1f} Hz; "
          f"{DURATION:g} s, output dt {DT * 1e3:g} ms, command {COMMAND:g} V; "
          f"damper smoothing {damper.smoothing:g} m/s, eps_z {model.eps_z:.3g} m")
    # CasADi loads its solver and interpolant plugins (shared libraries) on first
    # use; do that once, untimed in the table, so every row measures the steady cost.
    t0 = time.perf_counter()
    unavailable = {}
    for solver in ("idas", "cvodes"):
        try:
            ms.simulate(car, damper, road, duration=0.05, dt=DT, command=COMMAND, solver=solver)
        except ValueError as exc:  # a solver the library refuses for this model and road
            unavailable[solver] = str(exc)
    print(f"warm-up (first toolkit calls in this process, 0.05 s runs, plugin loading): "
          f"{time.perf_counter() - t0:.2f} s, not counted below")
    for solver, why in unavailable.items():
        print(f"toolkit {solver} on the default (sampled) road: refused by the library, no row: {why}")
    print(f"analytic Jacobian vs central differences: max rel. error {check_jacobian(model, x0, road):.1e}")
    print(f"timings: wall clock (time.perf_counter), median of {repeats} run(s) per method, interleaved "
          f"(a method slower than {SLOW:g} s on its first run is run once); 'runs' says how many\n")

    ok_all = True
    for rtol, atol in tolerances:
        methods = [("toolkit idas, sampled road (default)", {})]
        if not args.quick:
            methods += [("toolkit idas, exact road (road_step=None)", {"road_step": None})]
            if "cvodes" not in unavailable:
                methods += [("toolkit cvodes, sampled road", {"solver": "cvodes"})]
        methods = [(label, lambda kw=kw: run_toolkit(car, damper, road, rtol, atol, **kw)) for label, kw in methods]
        for method in ("LSODA", "Radau"):
            for road_kind in ("exact", "spline"):
                methods.append((f"scipy {method}, {road_kind} road, analytic jac",
                                lambda m=method, rk=road_kind: run_scipy(model, road, x0, m, rk, rtol, atol,
                                                                         "analytic")))
        # what simulate does to the road first: sample it, build the page the run
        # reads, measure the interpolant's error over the run
        methods.append(("(toolkit part: road sampling alone)",
                        lambda: sampled(road, t_check=(0.0, DURATION)).page(0.0, DURATION)))
        results = timed_round_robin(methods, repeats)
        tab_time = results.pop("(toolkit part: road sampling alone)")[0]
        rows = list(results.items())
        t_ref, _, ref = rows[0][1]
        tol_z, tol_a = AGREEMENT[rtol]
        print(f"=== rtol = {rtol:g}, atol = {atol:g} ===")
        print(f"{'method':42s} {'wall [s]':>8s} {'runs':>4s} {'steps':>6s} {'nfev':>7s} {'njev':>5s} "
              f"{'t/toolkit':>9s} {'dz_b/range':>10s} {'da_b/range':>10s}")
        for label, (med, nrun, out) in rows:
            assert np.allclose(out["t"], ref["t"])
            out["dz"] = rel_diff(out["z_b"], ref["z_b"], ref["z_b"])
            out["da"] = rel_diff(out["a_b"], ref["a_b"], ref["a_b"])
            steps = "-" if out["steps"] is None else f"{out['steps']}"
            print(f"{label:42s} {med:8.3f} {nrun:4d} {steps:>6s} {out['nfev']:7d} {out['njev']:5d} "
                  f"{med / t_ref:9.2f} {out['dz']:10.1e} {out['da']:10.1e}")
        agree = all(out["dz"] < tol_z and out["da"] < tol_a for _, (_, _, out) in rows[1:])
        best_label, (best_time, _, _) = min(((k, v) for k, v in rows if k.startswith("scipy")),
                                            key=lambda kv: kv[1][0])
        ratio = best_time / t_ref
        print(f"agreement of every row with the toolkit default (z_b < {tol_z:g}, body acceleration "
              f"< {tol_a:g} of range): {'YES' if agree else 'NO'}")
        print(f"faster scipy method: {best_label}, {best_time:.3f} s = {ratio:.1f}x the toolkit's {t_ref:.3f} s; "
              f"10x target: {'MET' if ratio >= 10 and agree else 'NOT met'}")
        print(f"toolkit default, where its time goes: road sampling and its page {tab_time:.3f} s (timed alone); "
              f"simulate's stats['wall_time'] (road sampling, equilibrium, integrator creation and run, outputs) "
              f"{ref['integrator_time']:.3f} s (last run); the rest of the call is model construction "
              f"and argument checks\n")
        ok_all &= agree
    print(f"load average at end: {load_average()}")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
