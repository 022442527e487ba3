"""Closed-loop speed: Spencer's damper, modified skyhook + SFM at 1 kHz on ISO 8608 class C.

Compares, in one process:

* ``closed_loop`` with its default fixed-step integration (one CasADi graph,
  ``mapaccum`` over blocks of periods, an implicit SDIRK step per period,
  compiled to machine code), over 10 s: the first call in the process (its
  graph built, the compiled library loaded from the cache) and a later one
  (as in a sweep, the graph reused);
* ``closed_loop`` with ``integration='adaptive'`` (IDAS restarted exactly at
  every sample, to rtol 1e-6);
* the command line: ``mrsuspension compare --controllers modified-skyhook+sfm``
  (which runs the passive reference row too) and ``--controllers passive``
  at two durations in fresh processes; the difference of wall times over
  the difference of simulated seconds is each command's cost per simulated
  second, and their difference the controlled loop's cost through the CLI;
* the reference: a Python loop over single-period ``scipy.integrate.solve_ivp``
  (LSODA) integrations of the same equations with a plain-numpy right-hand
  side and the same laws written again in Python, over the first
  ``--reference-seconds`` (default 0.5 s: it is slow).

It reports the time per simulated second of each, the real-time factors,
the ratios, and the agreement of each with the reference over its span and
of the fixed-step metrics with the adaptive ones over 10 s. Targets: >= 300x
real time through the CLI (the command, its passive row included) and for
the library's controlled loop alone, >= 10x faster than the reference, and
accurate against it.

With ``--stages`` it measures instead, interleaved in one process, what each
change of the loop's speed work gave (each stage adds one to the one before):
``before`` (the period compiled alone, CasADi's interpreter stepping a
``mapaccum`` of it, DM conversions, the road sampled per block),
``+block`` (every block compiled whole, called through a buffer into numpy
arrays), ``+road`` (the road's nodes a page at a time by one inverse FFT)
and ``+lu`` (the stage's Newton steps unrolled with an LU on the Jacobian's
pattern); the metrics of each against ``before``, and ``mrsuspension
compare`` on its defaults with ``--json`` (the whole command, its 60 runs)
as a CPU-time check.

With ``--mpc`` it times instead ``mpc+sfm`` on ``compare``'s default setting
(``passenger-car``, ``spencer1997-passenger-car``, 10 s of ISO C) with the
MPC's QP solved in C inside the compiled blocks (the default where a C
compiler is) against the same run with daqp's node (CasADi's interpreter
stepping a ``mapaccum`` around it and the compiled plant step: the loop
before, and without a compiler), interleaved, by CPU time, the run and its
blocks apart; then the two over five seeds: the first force's largest
difference, the ride metrics', and the samples whose commands are equal.

With ``--rows`` it gives instead, for each of ``compare``'s default
controllers on its default setting, the CPU time per simulated second of a
run in this process (the slope between 5 s and 20 s runs), the part in the
compiled blocks, and the periods handed to the adaptive kernel: where the
comparison's time goes, row by row.

With ``--accuracy`` it measures instead how far the default fixed step is
from an exact run, for every controller ``compare`` runs by default, on the
default setting (``passenger-car``, ``spencer1997-passenger-car``) and the
thesis's (``thesis``, ``spencer1997``), over 10 s of ISO 8608 class C at
20 m/s (seed 1) and 5 s of the bump: against the adaptive loop at rtol 1e-10
(itself checked against a loosening to 1e-8, and, with
``--scipy-seconds``, against the independent scipy loop of
``tests/reference.py`` written from the equations), at 1, 2, 4 and 8
substeps, the largest relative error of the RMS ride metrics, the energies
and the peaks, the states' largest difference over their range and the share
of samples whose command equals the reference's; then the smoothing's own
effect (the damper's ``smoothing`` 1 mm/s and 0.1 mm/s against 0.01 mm/s, all
adaptive), which is a change of the model, not an error of the step.

Run::

    python benchmarks/closed_loop.py
    python benchmarks/closed_loop.py --seconds 20 --reference-seconds 1
    python benchmarks/closed_loop.py --stages                # about a minute
    python benchmarks/closed_loop.py --mpc                   # about a minute
    python benchmarks/closed_loop.py --rows                  # about a minute
    python benchmarks/closed_loop.py --accuracy              # about half an hour on 2 cores
    python benchmarks/closed_loop.py --accuracy --scipy-seconds 1
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

import mrsuspension as ms
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import controller


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import casadi
    import scipy
    return (f"nproc {os.cpu_count()}, {cpu}, python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, casadi {casadi.__version__}, load {os.getloadavg()}")


def reference(car, damper, road, seconds, period, y0):
    """The Python loop of scipy steps; returns times, states and commands."""
    c = car.parameters.valuesdict()
    p = damper.parameters.valuesdict()
    eps = damper.smoothing
    eps_z = 1e-6 * (p["A"] / (p["beta"] + p["gamma"])) ** (1.0 / p["n"])

    def parts(y):
        zb, vb, zw, vw, z, yy, uf = y
        d, dv = zb - zw, vb - vw
        alpha, c0, c1 = p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf
        ydot = (alpha * z + c0 * dv + p["k0"] * (d - yy)) / (c0 + c1)
        q = dv - ydot
        az = math.sqrt(z * z + eps_z * eps_z)
        zdot = (-p["gamma"] * q * math.tanh(q / eps) * az ** (p["n"] - 1) * z - p["beta"] * q * az ** p["n"]
                + p["A"] * q)
        return d, dv, ydot, zdot, c1 * ydot + p["k1"] * (d - p["x0"])

    def rhs(t, y, u):
        zb, vb, zw, vw, z, yy, uf = y
        d, dv, ydot, zdot, force = parts(y)
        zr, vr = road(t)
        f_mr = force + c["c_b"] * dv
        return [vb, (-c["k_b"] * d - f_mr) / c["m_b"], vw,
                (c["k_b"] * d + f_mr + c["k_w"] * (zr - zw) + c["c_w"] * (vr - vw)) / c["m_w"],
                zdot, ydot, -p["eta"] * (uf - u)]

    def law(vb, vw, f, f_prev, c_sky=5000.0, alpha=0.5, v_max=2.25, k=1.0, n=6):
        f_d = c_sky * (alpha * vb + (1 - alpha) * (vb - vw))
        total = sum(np.sign((f_d - (1 + k * j) * f) * f) + 1 for j in range(n))
        rate = (f - f_prev) / period
        return 0.0 if (total >= 2 * n - 0.5 and f * rate <= 0) else v_max * total / (2 * n)

    steps = int(round(seconds / period))
    y = np.array(y0, dtype=float)
    f_prev = parts(y)[4]
    ys, us = [y], []
    for k in range(steps):
        f = parts(y)[4]
        u = law(y[1], y[3], f, f_prev)
        f_prev = f
        sol = solve_ivp(rhs, (k * period, (k + 1) * period), y, args=(u,), method="LSODA", rtol=1e-6, atol=1e-9)
        y = sol.y[:, -1]
        ys.append(y)
        us.append(u)
    return np.array(ys).T, np.array(us)


def cli_seconds(duration: float, repeats: int, controller: str = "modified-skyhook+sfm") -> float:
    """Median wall time [s] of the compare command over ``duration`` in fresh processes."""
    # pinned to the setting the recorded results were measured on (compare's default is now
    # the passenger car over five seeds)
    cmd = [sys.executable, "-m", "mrsuspension", "compare", "--controllers", controller,
           "--duration", f"{duration:g}", "--vehicle", "thesis", "--damper", "spencer1997", "--seeds", "1"]
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _switching(name: str) -> bool:
    """Whether a comparison row switches: HSF and SFM between command levels, the ideal
    device and clipped LQR at the dissipative set's edge, the inverse at the command
    range's ends. A state error then flips a switch now and then, and the error is not a
    smooth function of the step. Passive, a constant command and active LQR do not."""
    return name not in ("passive", "mr-constant", "active-lqr")


_RMS = ("body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio")
_ENERGIES = ("damping_energy", "energy_dissipated")
_PEAKS = ("body_acceleration_peak", "suspension_travel_peak", "body_displacement_peak", "body_velocity_peak")
_CAR = ("z_b", "v_b", "z_w", "v_w")


def _errors(r, ref) -> dict:
    """Largest relative errors of ``r`` against ``ref`` per kind of quantity."""
    def worst(keys):
        return max(abs(r.metrics[k] / ref.metrics[k] - 1) for k in keys)
    out = {"rms": worst(_RMS), "energy": worst(_ENERGIES), "peaks": worst(_PEAKS),
           "positive_work": (abs(r.metrics["positive_work"] / ref.metrics["positive_work"] - 1)
                             if ref.metrics["positive_work"] > 0 else 0.0),
           "car_states": max(float(np.max(np.abs(r[k] - ref[k])) / np.ptp(ref[k])) for k in _CAR),
           "commands_equal": float(np.mean(r["command"][:-1] == ref["command"][:-1]))}
    if "z" in ref.states:
        out["bouc_wen_z"] = float(np.max(np.abs(r["z"] - ref["z"])) / np.ptp(ref["z"]))
    return out


def _settings():
    return {"default": (ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")),
            "thesis": (ms.load_vehicle("thesis"), ms.load_damper("spencer1997"))}


def _roads():
    return {"iso-C": (ms.iso8608("C", 20.0, seed=1), 10.0), "bump": (ms.bump(), 5.0)}


def accuracy(substeps=(1, 2, 4, 8), scipy_seconds=0.0) -> None:
    """The default fixed step against a tight reference, per default controller of compare."""
    import mrsuspension.control.feedback as loop_module
    from mrsuspension.control.registry import DEFAULT_CONTROLLERS, controller_by_name
    from mrsuspension.dampers import damper as make_damper
    worst: dict = {}
    for setting, (car, damper) in _settings().items():
        for road_name, (road, T) in _roads().items():
            for name in DEFAULT_CONTROLLERS:
                c, plant = controller_by_name(name, car, damper)
                ref = closed_loop(car, plant, c, road, duration=T, integration="adaptive", rtol=1e-10, atol=1e-13)
                loose = closed_loop(car, plant, c, road, duration=T, integration="adaptive", rtol=1e-8, atol=1e-11)
                own = _errors(loose, ref)
                cells = [f"reference at rtol 1e-8: rms {100 * own['rms']:.5f} %"]
                for s in substeps:
                    e = _errors(closed_loop(car, plant, c, road, duration=T, substeps=s), ref)
                    group = "switching" if _switching(name) else "without a switch"
                    for k, v in e.items():
                        key = (group, s, k)
                        if key not in worst or (v < worst[key][0] if k == "commands_equal" else v > worst[key][0]):
                            worst[key] = (v, f"{setting} {road_name} {name}")
                    cells.append(f"sub{s}: rms {100 * e['rms']:.4f} %, energy {100 * e['energy']:.4f} %, peaks "
                                 f"{100 * e['peaks']:.4f} %, car {e['car_states']:.1e}, commands equal "
                                 f"{100 * e['commands_equal']:.1f} %")
                print(f"{setting} {road_name} {T:g} s {name}: " + "; ".join(cells), flush=True)
    print("largest error over both settings, both roads and the controllers of each group:")
    for group in ("switching", "without a switch"):
        for s in substeps:
            e = {k: worst[(group, s, k)] for k in ("rms", "energy", "peaks", "positive_work", "car_states",
                                                   "bouc_wen_z", "commands_equal") if (group, s, k) in worst}
            print(f"  {group} (sub{s}): " + "; ".join(
                f"{k} {100 * v:.3f} % ({where})" if k in ("rms", "energy", "peaks", "positive_work")
                else f"{k} {v:.2g} ({where})" for k, (v, where) in e.items()), flush=True)
    # the smoothing of |.| and of the ideal device's ramp: a model change, adaptive on both sides
    for setting, (car, damper) in _settings().items():
        for road_name, (road, T) in _roads().items():
            for name in DEFAULT_CONTROLLERS:
                if name == "passive":
                    continue
                c, plant = controller_by_name(name, car, damper)
                runs = {}
                for eps in (1e-3, 1e-4, 1e-5):
                    loop_module.make_damper = lambda nm, _e=eps: make_damper(nm).with_smoothing(_e)
                    try:
                        runs[eps] = closed_loop(car, None if plant is None else plant.with_smoothing(eps), c, road,
                                                duration=T, integration="adaptive", rtol=1e-9, atol=1e-12)
                    finally:
                        loop_module.make_damper = make_damper
                cells = []
                for eps in (1e-3, 1e-4):
                    e = _errors(runs[eps], runs[1e-5])
                    cells.append(f"smoothing {eps * 1e3:g} mm/s against 0.01 mm/s: rms {100 * e['rms']:.4f} %, "
                                 f"peaks {100 * e['peaks']:.4f} %, energy {100 * e['energy']:.4f} %")
                print(f"{setting} {road_name} {name}: " + "; ".join(cells), flush=True)
    if scipy_seconds > 0:
        scipy_check(scipy_seconds)


def scipy_check(seconds: float) -> None:
    """The tight adaptive reference against the scipy loop of tests/reference.py."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from reference import closed_loop_scipy

    from mrsuspension.control.registry import controller_by_name
    from mrsuspension.control.linear import lqr
    for setting, (car, damper) in _settings().items():
        for road_name, (road, _) in _roads().items():
            for name in ("skyhook+sfm", "groundhook+hsf", "modified-skyhook+inverse", "skyhook+ideal"):
                c, plant = controller_by_name(name, car, damper)
                ref = closed_loop(car, plant, c, road, duration=seconds, integration="adaptive", rtol=1e-10,
                                  atol=1e-13)
                keys = [k for k in ("z_b", "v_b", "z_w", "v_w", "z", "y", "u_filtered") if k in ref.states]
                Y, us = closed_loop_scipy(car, damper, name, road, seconds, [ref[k][0] for k in keys],
                                          gain=lqr(car).K.ravel())
                err = max(float(np.max(np.abs(ref[k] - Y[j])) / np.ptp(Y[j])) for j, k in enumerate(keys)
                          if np.ptp(Y[j]) > 0)
                du = float(np.max(np.abs(ref["command"][:-1] - us)))
                print(f"scipy loop against the reference, {setting} {road_name} {seconds:g} s {name}: largest "
                      f"state difference {err:.1e} of its range, commands within {du:.1e}", flush=True)


#: The loop's speed changes, in the order they were made (``--stages``).
STAGES = ("before", "+block", "+road", "+lu")


def _stage(name: str):
    """Set the closed loop's module to ``name`` of :data:`STAGES` (each stage
    keeps the changes before it); returns a function that restores it."""
    import mrsuspension.control.feedback as cl
    from mrsuspension.roads import SumOfSines
    saved = (cl.native_available, cl.buffered_call, cl.FixedLoop._block_nodes, cl.NEWTON_STEPS,
             SumOfSines.sample_uniform, cl._GRAPHS)
    k = STAGES.index(name)
    # each stage its own built graphs: they share the structure key
    cl._GRAPHS = _STAGE_GRAPHS.setdefault(name, {})
    if k < 1:
        cl.native_available = lambda: False  # the loop's own check only: the period alone still compiles

        def plain(F, args):
            return [np.asarray(r, dtype=float) for r in F(*[np.reshape(a, (1, -1)) if np.ndim(a) == 1 and
                                                            i == 1 else a for i, a in enumerate(args)])]
        cl.buffered_call = plain
    if k < 2:
        cl.FixedLoop._block_nodes = lambda self, t, m, piece: self.nodes(t, m, piece)
        SumOfSines.sample_uniform = SumOfSines.sample
    if k < 3:
        cl.NEWTON_STEPS = None

    def restore():
        (cl.native_available, cl.buffered_call, cl.FixedLoop._block_nodes, cl.NEWTON_STEPS,
         SumOfSines.sample_uniform, cl._GRAPHS) = saved
    return restore


_STAGE_GRAPHS: dict = {}


def stages(seconds: float, repeats: int) -> None:
    """Interleaved in-process timing of :data:`STAGES`, and their metrics against the first."""
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller("modified-skyhook", "sfm")

    def run(name, T):
        restore = _stage(name)
        try:
            w, cpu = time.perf_counter(), time.process_time()
            r = closed_loop(car, damper, c, road, duration=T)
            return r, time.perf_counter() - w, time.process_time() - cpu
        finally:
            restore()
    first = {nm: run(nm, 1.0)[1] for nm in STAGES}  # builds (and compiles once per machine) each stage's graph
    wall = {nm: [] for nm in STAGES}
    cpu = {nm: [] for nm in STAGES}
    res = {}
    for _ in range(repeats):
        for nm in STAGES:
            res[nm], w, c_ = run(nm, seconds)
            wall[nm].append(w)
            cpu[nm].append(c_)
    print(f"library closed_loop, thesis car + spencer1997, modified-skyhook+sfm, {seconds:g} s of ISO C (seed 1), "
          f"median of {repeats} interleaved rounds (load at end {os.getloadavg()[0]:.2f}):")
    base = res[STAGES[0]]
    prev = None
    for nm in STAGES:
        w, cp = np.median(wall[nm]) / seconds, np.median(cpu[nm]) / seconds
        per_round = [a / b for a, b in zip(wall[STAGES[0]], wall[nm])]
        step = "" if prev is None else f", {np.median([a / b for a, b in zip(wall[prev], wall[nm])]):.2f}x the stage before"
        worst = max(abs(res[nm].metrics[k] / base.metrics[k] - 1) for k in base.metrics
                    if isinstance(base.metrics[k], float) and base.metrics[k] != 0)
        print(f"  {nm:7s}: {w * 1e3:6.2f} ms per simulated second wall ({1 / w:5.0f}x real time), CPU {cp * 1e3:6.2f} "
              f"ms/s; {np.median(per_round):.2f}x before{step}; first call in the process {first[nm]:.2f} s "
              f"(1 s); metrics within {worst:.1e} of before; {res[nm].stats['adaptive_periods']} adaptive periods")
        prev = nm


def _on_bound(f: np.ndarray, f_max: float) -> np.ndarray:
    """Samples whose first force is on a semi-active bound (0 or +-F_max, within 1e-6 F_max)."""
    return (np.abs(f) <= 1e-6 * f_max) | (np.abs(f) >= f_max * (1 - 1e-6))


@contextlib.contextmanager
def blocks_timed():
    """The closed loop's compiled-block calls (``feedback.buffered_call``)
    timed while the block runs: yields ``{"blocks": CPU seconds}``, summed
    over every call made inside it."""
    import mrsuspension.control.feedback as cl
    real, spent = cl.buffered_call, {"blocks": 0.0}

    def timed(F, args):
        c0 = time.process_time()
        try:
            return real(F, args)
        finally:
            spent["blocks"] += time.process_time() - c0
    cl.buffered_call = timed
    try:
        yield spent
    finally:
        cl.buffered_call = real


def mpc_row(seconds: float, repeats: int, seeds: int) -> None:
    """``mpc+sfm`` on ``compare``'s default setting with the QP node in C
    (now) against daqp's node (before; what runs without a C compiler),
    interleaved in one process: CPU per simulated second of the run and of
    its compiled blocks, then their agreement over ``seeds`` seeds."""
    import mrsuspension.control.mpc as mpc_module
    from mrsuspension.control.registry import controller_by_name
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    real_node = mpc_module._qp_node

    def run(node, seed, T):
        mpc_module._qp_node = real_node if node == "C" else (lambda controller: None)
        try:
            with blocks_timed() as spent:
                c, plant = controller_by_name("mpc+sfm", car, damper)
                c0 = time.process_time()
                r = closed_loop(car, plant, c, ms.iso8608("C", 20.0, seed=seed), duration=T)
                return r, time.process_time() - c0, spent["blocks"]
        finally:
            mpc_module._qp_node = real_node
    for node in ("daqp", "C"):
        run(node, 0, 1.0)  # graphs built, libraries compiled (once per machine) or loaded
    cpu = {"daqp": [], "C": []}
    blocks = {"daqp": [], "C": []}
    for _ in range(repeats):
        for node in ("daqp", "C"):
            _, c_, b_ = run(node, 1, seconds)
            cpu[node].append(c_ / seconds)
            blocks[node].append(b_ / seconds)
    print(f"mpc+sfm, passenger-car + spencer1997-passenger-car, {seconds:g} s of ISO C at 20 m/s (seed 1), CPU time, "
          f"medians of {repeats} interleaved rounds (load at end {os.getloadavg()[0]:.2f}):")
    for node, label in (("daqp", "before: daqp's node, interpreted"), ("C", "now: the QP in C, compiled whole")):
        t, b = np.median(cpu[node]), np.median(blocks[node])
        print(f"  {label:34s}: {t * 1e3:6.2f} ms per simulated second ({1 / t:4.0f}x real time); in the blocks "
              f"{b * 1e3:6.2f} ms/s ({b * 1e3:.2f} us per period), outside them {(t - b) * 1e3:.2f} ms/s")
    print(f"  ratio before / now: {np.median([a / b for a, b in zip(cpu['daqp'], cpu['C'])]):.2f}x the run, "
          f"{np.median([a / b for a, b in zip(blocks['daqp'], blocks['C'])]):.2f}x its blocks")
    f_max = mpc_module.DEFAULT_FORCE_MAX
    worst_f = worst_m = 0.0
    same = free_same = free = total = 0
    for seed in range(seeds):
        a, _, _ = run("C", seed, seconds)
        b, _, _ = run("daqp", seed, seconds)
        worst_f = max(worst_f, float(np.max(np.abs(a["desired_force"] - b["desired_force"]))))
        worst_m = max(worst_m, max(abs(a.metrics[k] / b.metrics[k] - 1) for k in b.metrics
                                   if isinstance(b.metrics[k], float) and math.isfinite(b.metrics[k]) and b.metrics[k]))
        eq = a["command"] == b["command"]
        off = ~_on_bound(b["desired_force"], f_max)
        same, total = same + int(eq.sum()), total + eq.size
        free_same, free = free_same + int(eq[off].sum()), free + int(off.sum())
    print(f"  agreement over {seeds} seeds x {seconds:g} s: first force within {worst_f:.2g} N (daqp's answers are "
          f"accepted at an optimality residual of {mpc_module._KKT_TOL:g} kN), ride metrics within {worst_m:.2g} "
          f"relative; commands equal at {same}/{total} samples, {free_same}/{free} of those with the first force "
          f"off its bounds")


def rows(repeats: int, durations=(5.0, 20.0)) -> None:
    """Each of ``compare``'s default controllers on its default setting, in
    this process: the CPU time per simulated second of a run (the slope
    between two durations, so a run's set-up does not count), the part in the
    compiled blocks, and the periods handed to the adaptive kernel."""
    from mrsuspension.control.registry import DEFAULT_CONTROLLERS, controller_by_name
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    def run(name, T):
        c, plant = controller_by_name(name, car, damper)
        with blocks_timed() as spent:
            c0 = time.process_time()
            r = closed_loop(car, plant, c, ms.iso8608("C", 20.0, seed=1), duration=T)
            return time.process_time() - c0, spent["blocks"], r.stats.get("adaptive_periods", 0)
    for name in DEFAULT_CONTROLLERS:
        run(name, 1.0)  # graphs built, libraries loaded
    d1, d2 = durations
    got = {name: [] for name in DEFAULT_CONTROLLERS}
    for _ in range(repeats):
        for name in DEFAULT_CONTROLLERS:
            got[name].append((run(name, d1), run(name, d2)))
    print(f"compare's default controllers, passenger-car + spencer1997-passenger-car, ISO C at 20 m/s (seed 1), CPU "
          f"per simulated second as the slope between {d1:g} s and {d2:g} s runs, medians of {repeats} interleaved "
          f"rounds (load at end {os.getloadavg()[0]:.2f}):")
    total = 0.0
    for name in DEFAULT_CONTROLLERS:
        slope = np.median([(b[0] - a[0]) / (d2 - d1) for a, b in got[name]])
        inside = np.median([(b[1] - a[1]) / (d2 - d1) for a, b in got[name]])
        total += slope
        print(f"  {name:26s} {slope * 1e3:6.2f} ms/s ({1 / slope:5.0f}x), in the blocks {inside * 1e3:5.2f} ms/s; "
              f"{got[name][0][1][2]} adaptive periods in {d2:g} s")
    n = len(DEFAULT_CONTROLLERS)
    print(f"  mean over the {n} rows (compare's runs, without its process): {total / n * 1e3:.2f} ms per simulated "
          f"second = {n / total:.0f}x real time")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--accuracy", action="store_true",
                    help="measure the fixed step's error per default controller instead of the speed")
    ap.add_argument("--stages", action="store_true",
                    help="time what each speed change of the loop gave, interleaved in this process")
    ap.add_argument("--mpc", action="store_true",
                    help="time mpc+sfm with its QP in C against daqp's node, interleaved, and their agreement")
    ap.add_argument("--rows", action="store_true",
                    help="the CPU per simulated second of each of compare's default controllers, in this process")
    ap.add_argument("--seeds", type=int, default=5, help="with --mpc: seeds of the agreement check (default 5)")
    ap.add_argument("--scipy-seconds", type=float, default=0.0,
                    help="with --accuracy: also check the reference against the scipy loop over this many s")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds of the library loop")
    ap.add_argument("--reference-seconds", type=float, default=0.5, help="simulated seconds of the reference")
    ap.add_argument("--cli-seconds", type=float, nargs=2, default=(10.0, 120.0),
                    help="the two durations of the CLI runs (default 10 120)")
    ap.add_argument("--repeats", type=int, default=3, help="CLI runs per duration (median; default 3)")
    args = ap.parse_args()
    print(machine())
    if args.accuracy:
        accuracy(scipy_seconds=args.scipy_seconds)
        return 0
    if args.stages:
        stages(args.seconds, max(args.repeats, 3))
        return 0
    if args.mpc:
        mpc_row(args.seconds, max(args.repeats, 3), max(args.seeds, 1))
        return 0
    if args.rows:
        rows(max(args.repeats, 1))
        return 0
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    road = ms.iso8608("C", 20.0, seed=1)
    c = controller("modified-skyhook", "sfm")
    T = args.seconds
    # the first call in this process: the graph is built (and compiled once per machine)
    t = time.perf_counter()
    res = closed_loop(car, damper, c, road, duration=T)
    first = (time.perf_counter() - t) / T
    t = time.perf_counter()
    res = closed_loop(car, damper, c, road, duration=T)
    lib = (time.perf_counter() - t) / T
    closed_loop(car, damper, c, road, duration=0.1, integration="adaptive")  # warm-up: plugin loading
    t = time.perf_counter()
    ada = closed_loop(car, damper, c, road, duration=T, integration="adaptive")
    lib_ada = (time.perf_counter() - t) / T
    names = ("z_b", "v_b", "z_w", "v_w", "z", "y", "u_filtered")
    y0 = [res.states[k][0] for k in names]
    solver_road = ms.roads.sampled(road)
    t = time.perf_counter()
    Y, us = reference(car, damper, solver_road, args.reference_seconds, 1e-3, y0)
    ref = (time.perf_counter() - t) / args.reference_seconds
    d1, d2 = args.cli_seconds
    c1, c2 = cli_seconds(d1, args.repeats), cli_seconds(d2, args.repeats)
    p1, p2 = cli_seconds(d1, args.repeats, "passive"), cli_seconds(d2, args.repeats, "passive")
    both, alone = (c2 - c1) / (d2 - d1), (p2 - p1) / (d2 - d1)
    cli_row = both - alone  # the controlled loop's own cost per simulated second
    n = us.size

    def agree(r):
        same = int(np.sum(r["command"][:n] == us))
        err = max(float(np.max(np.abs(r.states[k][:n + 1] - Y[j])) / np.ptp(Y[j])) for j, k in enumerate(names[:4]))
        return same, err
    print(f"library closed_loop, fixed step (native code: {res.stats['native']}): {lib * 1e3:.1f} ms per "
          f"simulated second = {1 / lib:.0f}x real time; first call in the process {first * 1e3:.1f} ms/s = "
          f"{1 / first:.0f}x ({T:g} s, {res.stats['calls']} CasADi calls, "
          f"{res.stats['adaptive_periods']} periods handed to the adaptive kernel)")
    print(f"library closed_loop, adaptive (IDAS, rtol 1e-6): {lib_ada * 1e3:.1f} ms per simulated second = "
          f"{1 / lib_ada:.1f}x real time")
    print(f"CLI compare --controllers modified-skyhook+sfm (with its passive row): {c1:.2f} s at {d1:g} s, "
          f"{c2:.2f} s at {d2:g} s; --controllers passive: {p1:.2f} s, {p2:.2f} s (medians of {args.repeats})")
    print(f"CLI: the command (its controlled and passive rows) costs {both * 1e3:.1f} ms per simulated second = "
          f"{1 / both:.0f}x real time; the controlled loop alone {cli_row * 1e3:.1f} ms/s = {1 / cli_row:.0f}x (the "
          f"passive row {alone * 1e3:.1f} ms/s); the whole command at {d2:g} s: {c2:.2f} s for "
          f"{2 * d2:g} simulated s = {2 * d2 / c2:.0f}x, start-up included")
    print(f"reference (Python loop of scipy LSODA steps): {ref * 1e3:.1f} ms per simulated second "
          f"({args.reference_seconds:g} s)")
    print(f"ratio reference / library: fixed {ref / lib:.0f}x, adaptive {ref / lib_ada:.1f}x")
    for label, r in (("fixed", res), ("adaptive", ada)):
        same, err = agree(r)
        print(f"agreement with the reference over {args.reference_seconds:g} s, {label}: commands equal at "
              f"{same}/{n} samples; largest car-state difference {err:.2e} of its range")
    keys = ("body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio",
            "energy_dissipated", "positive_work")
    diff = ", ".join(f"{k} {100 * (res.metrics[k] / ada.metrics[k] - 1):+.3f} %" for k in keys)
    print(f"fixed against adaptive over {T:g} s: {diff}")
    ok_rt, ok_ratio, ok_lib = 1 / both >= 300, ref / lib >= 10, 1 / lib >= 300
    print(f"targets: >= 300x real time through the CLI, the passive row included: {'MET' if ok_rt else 'NOT met'}; "
          f">= 300x for the library's controlled loop: {'MET' if ok_lib else 'NOT met'}; >= 10x the reference: "
          f"{'MET' if ok_ratio else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
