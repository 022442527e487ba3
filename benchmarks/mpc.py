"""Per-step solve time of the semi-active MPCs: the linear CasADi dense QP vs python-control
(SLSQP), and the nonlinear MPC's real-time iteration vs its Ipopt-converged variant.

Usage: ``python benchmarks/mpc.py`` (both), ``python benchmarks/mpc.py --nmpc`` (the
nonlinear MPC's timings only), ``python benchmarks/mpc.py --pays`` (the nonlinear MPC against
``mpc+sfm``, ``lqr+sfm`` and ``skyhook+sfm`` in ``compare`` over five seeds of the default
scenario, with ``nmpc-predicted`` and ``nmpc-ekf`` beside it; about two minutes),
``python benchmarks/mpc.py --nmpc-preview`` (``nmpc-preview``, the nonlinear MPC with the road
ahead known over its horizon, against ``nmpc``, ``mpc-preview+sfm`` and ``mpc+sfm`` in ``compare``
over three seeds of 5 s of the default scenario, and the per-step times of the preview and flat
real-time iterations along one run; about two minutes), ``python benchmarks/mpc.py --nmpc-loop``
(each control period of ``nmpc`` inside the loop ``compare`` runs, timed one period at a time,
Python included, against the issue's median and p90 targets; about a minute).

Both controllers solve the same problem (same discrete model, horizon, cost
and semi-active bounds) at the same states: a sequence of relative states
from a simulation of the sampled linear quarter car (thesis car, ideal force
actuator) in closed loop with the CasADi semi-active MPC, on an ISO 8608
class C road at 20 m/s (``ms.iso8608('C', 20.0, seed=1)``), period 1 ms.
The CasADi MPC is timed on every step of the run (``step()`` wall time,
Python included, and the QP evaluation alone); python-control on a
consecutive stretch of the same states (it takes 0.05-3 s per step), each
warm-started from its own shifted previous solution.

Targets (from the issue): CasADi MPC median <= 0.5 ms and p90 <= 1 ms per
step, and >= 300x faster than python-control (ratio of medians on the same
states).

The nonlinear MPC (``--nmpc``): the default car and damper (``passenger-car``,
``spencer1997-passenger-car``), N = 20 at 1 ms. Its states come from a closed
loop run with it in ``closed_loop`` (ISO C at 20 m/s, seed 1, 2 s); along it
the real-time iteration is timed at every step (``NMPC.step``, Python
included; the compiled integration, linearisation and condensing alone; the
QP alone), and Ipopt to convergence on a stretch of the same states, each
warm-started from its own shifted previous plan. The loop's own time per
sample (plant step included), through ``closed_loop``, is printed beside
``mpc+sfm``'s. Targets: RTI median <= 1 ms, p90 <= 2 ms, >= 20x faster than
Ipopt (ratio of medians on the same states).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import casadi
import control
import numpy as np
import scipy

import mrsuspension as ms
from mrsuspension.control.linear import lqr
from mrsuspension.control.mpc import mpc, mpc_control

PERIOD = 1e-3
HORIZONS = (20, 50)
STEPS = 2000          # CasADi run: 2 s of road
CONTROL_START = 1000  # python-control: steps CONTROL_START .. CONTROL_START + CONTROL_STEPS - 1
CONTROL_STEPS = 40
TARGET_MEDIAN, TARGET_P90, TARGET_RATIO = 0.5e-3, 1e-3, 300.0


def machine() -> str:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return (f"machine: nproc={os.cpu_count()}, cpu={cpu}, load average={load}\n"
            f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"casadi {casadi.__version__}, control {control.__version__}, {platform.platform()}")


def closed_loop(ctrl, road, steps):
    """Simulate the sampled plant under ``ctrl``; return states, velocities, forces, info."""
    dm = ctrl.model
    q = np.zeros(4)
    qs, vs, fs, t_step, t_qp, active = [], [], [], [], [], []
    _, w_all = road(np.arange(steps) * PERIOD)
    for k in range(steps):
        v = q[1] - q[3]
        t0 = time.perf_counter()
        f, info = ctrl.step(q, v)
        t_step.append(time.perf_counter() - t0)
        t_qp.append(info["solve_time"])
        active.append(info["bound_active"])
        qs.append(q.copy())
        vs.append(v)
        fs.append(f)
        q = dm.A @ q + dm.B @ np.array([f, w_all[k]])
    return (np.array(qs), np.array(vs), np.array(fs), np.array(t_step), np.array(t_qp), np.array(active))


def fmt(t):
    return f"{t * 1e3:8.3f} ms"


NMPC_STEPS = 2000
IPOPT_START, IPOPT_STEPS = 1000, 60
NMPC_MEDIAN, NMPC_P90, NMPC_RATIO = 1e-3, 2e-3, 20.0


def nmpc_timings() -> list:
    """The nonlinear MPC's per-step times: RTI against Ipopt on the same states."""
    from mrsuspension.control.feedback import closed_loop as run_loop
    from mrsuspension.control.nmpc import nmpc, nmpc_controller
    from mrsuspension.control.registry import controller_by_name
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    road = ms.iso8608("C", 20.0, seed=1)
    t0 = time.perf_counter()
    ctrl = nmpc(car, damper, horizon=20, period=PERIOD)
    build = time.perf_counter() - t0
    duration = NMPC_STEPS * PERIOD
    loop = {}
    for name in ("nmpc", "mpc+sfm"):
        c = nmpc_controller(ctrl) if name == "nmpc" else controller_by_name(name, car, damper)[0]
        run_loop(car, damper, c, road, duration=0.05)  # builds the period's graph once
        t0 = time.perf_counter()
        res = run_loop(car, damper, c, road, duration=duration)
        loop[name] = (time.perf_counter() - t0) / NMPC_STEPS
        if name == "nmpc":
            r = res
    names = ctrl.state_names
    xs = np.array([[r.states[n][k] for n in names] for k in range(NMPC_STEPS)])
    zs = np.asarray(r["road_displacement"][:NMPC_STEPS])
    ctrl.reset()
    t_step, t_prep, t_qp, oks, cmds, t_cpu, t_wall = [], [], [], [], [], [], []
    N, nx = ctrl.horizon, ctrl.nx
    for k in range(NMPC_STEPS):
        s = ctrl.initial_memory(xs[k]) if ctrl._last is None else ctrl._last.copy()
        # the pieces, at the same warm start the step is about to use
        ta = time.perf_counter()
        prep = ctrl._prepare(xs[k], zs[k], np.reshape(s[N:], (nx, N), order="F"), s[:N].reshape(1, N))
        tb = time.perf_counter()
        ctrl._qp(h=prep[0], g=prep[1], lbx=ctrl.command_min - s[:N], ubx=ctrl.command_max - s[:N], x0=0)
        tc = time.perf_counter()
        c0, w0 = time.thread_time(), time.perf_counter()
        u, info = ctrl.step(xs[k], zs[k])
        t_cpu.append(time.thread_time() - c0)
        t_wall.append(time.perf_counter() - w0)
        t_step.append(info["solve_time"])
        t_prep.append(tb - ta)
        t_qp.append(tc - tb)
        oks.append(info["ok"])
        cmds.append(u)
    t_step, cmds = np.array(t_step), np.array(cmds)
    same = np.max(np.abs(cmds - r["command"][:NMPC_STEPS]))
    sl = slice(IPOPT_START, IPOPT_START + IPOPT_STEPS)
    t_ip, gaps, du, t_ip_cpu = [], [], [], []
    plan = None
    ctrl.reset()
    rti_plans = {}
    for k in range(NMPC_STEPS):  # the RTI's plans again, to price them against Ipopt's
        _, info = ctrl.step(xs[k], zs[k])
        rti_plans[k] = info["plan"]
    for k in range(sl.start, sl.stop):
        guess = None if plan is None else np.r_[plan[1:], plan[-1]]
        c0 = time.thread_time()
        plan, info = ctrl.solve(xs[k], zs[k], guess=guess)
        t_ip_cpu.append(time.thread_time() - c0)
        t_ip.append(info["solve_time"])
        gaps.append(ctrl.plan_cost(xs[k], zs[k], rti_plans[k]) / info["cost"] - 1.0)
        du.append(abs(plan[0] - cmds[k]))
    t_ip = np.array(t_ip)
    med, p90 = np.median(t_step), np.percentile(t_step, 90)
    ratio = np.median(t_ip) / np.median(t_step[sl])
    print(f"\nnonlinear MPC: passenger-car, spencer1997-passenger-car, N = {N}, period {PERIOD * 1e3:g} ms, "
          f"{nx} states, QP solver {ctrl.solver}, compiled {ctrl.native}; built in {build:.1f} s")
    print(f"  RTI, {NMPC_STEPS} steps:  the CasADi step median {fmt(med)}, p90 {fmt(p90)}, "
          f"max {fmt(t_step.max())} (wall)")
    print(f"    step() with its Python: wall median {fmt(np.median(t_wall))}, p90 {fmt(np.percentile(t_wall, 90))}; "
          f"its thread's CPU time median {fmt(np.median(t_cpu))}, p90 {fmt(np.percentile(t_cpu, 90))}, "
          f"max {fmt(np.max(t_cpu))}")
    print("    (CPU time: the wall time less the time other processes held the core)")
    print(f"    compiled integration + linearisation + condensing: median {fmt(np.median(t_prep))}, "
          f"p90 {fmt(np.percentile(t_prep, 90))}")
    print(f"    QP ({ctrl.solver}, {N} commands):                   median {fmt(np.median(t_qp))}, "
          f"p90 {fmt(np.percentile(t_qp, 90))}")
    print(f"    failed iterations (fallback to the previous plan): {len(oks) - sum(oks)} of {len(oks)}; "
          f"standalone commands = the loop's to {same:.2g}")
    print(f"  Ipopt to convergence, {IPOPT_STEPS} steps (warm): median {fmt(np.median(t_ip))}, "
          f"p90 {fmt(np.percentile(t_ip, 90))} (wall); CPU median {fmt(np.median(t_ip_cpu))}")
    print(f"  ratio of medians on the same {IPOPT_STEPS} states: {ratio:8.0f}x")
    print(f"  RTI plan's cost above Ipopt's optimum: median {100 * np.median(gaps):.3g} %, "
          f"max {100 * np.max(gaps):.3g} %; first command within 0.045 V at "
          f"{100 * np.mean(np.array(du) <= 0.045):.0f} % (max diff {np.max(du):.3g} V)")
    print(f"  closed loop per sample (plant step included): nmpc {fmt(loop['nmpc'])}, "
          f"mpc+sfm {fmt(loop['mpc+sfm'])}")
    return [(f"NMPC RTI median <= {NMPC_MEDIAN * 1e3:g} ms", med <= NMPC_MEDIAN),
            (f"NMPC RTI p90 <= {NMPC_P90 * 1e3:g} ms", p90 <= NMPC_P90),
            (f"NMPC RTI >= {NMPC_RATIO:g}x faster than Ipopt", ratio >= NMPC_RATIO)]


def pays(seeds: int = 5) -> None:
    """The nonlinear MPC against the linear MPC, clipped LQR and skyhook, all with the MR damper."""
    from mrsuspension.control.comparison import compare
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    names = ["nmpc", "nmpc-predicted", "nmpc-ekf", "mpc+sfm", "lqr+sfm", "skyhook+sfm"]
    t0 = time.perf_counter()
    table = compare(car, damper, "iso-C", duration=10.0, seeds=seeds, controllers=names)
    print(f"\ncompare, ISO C at 20 m/s, 10 s, seeds 0-{seeds - 1}: {time.perf_counter() - t0:.0f} s")
    print(table.table())
    road = table.roads()[0]
    for m in ("body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio"):
        for other in names[1:]:
            d, hw, n = table.difference("nmpc", other, road, m)
            base = table.stat(other, road, m).mean
            print(f"  nmpc - {other:12s} {m:26s} {d:+.4g} +- {hw:.2g} ({100 * d / base:+.2f} %, {n} seeds)")
    for name in names + ["passive"]:
        runs = [r for r in table.runs if r.controller == name and r.error is None]
        print(f"  {name:12s} wall per sample {1e3 * np.mean([r.wall_time for r in runs]) / 1e4:.3f} ms "
              f"(run, build included)")


def preview_pays(seeds: int = 3, duration: float = 5.0) -> None:
    """The nonlinear MPC with the road ahead against the one without and the linear MPC with and without."""
    from mrsuspension.control.comparison import compare
    from mrsuspension.control.feedback import closed_loop as run_loop
    from mrsuspension.control.nmpc import nmpc, nmpc_controller
    from mrsuspension.control.registry import controller_by_name
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    names = ["nmpc-preview", "nmpc", "mpc-preview+sfm", "mpc+sfm"]
    t0 = time.perf_counter()
    table = compare(car, damper, "iso-C", duration=duration, seeds=seeds, controllers=names)
    print(f"\ncompare, ISO C at 20 m/s, {duration:g} s, seeds 0-{seeds - 1}: {time.perf_counter() - t0:.0f} s")
    print(table.table())
    road = table.roads()[0]
    for m in ("body_acceleration_wk_rms", "suspension_travel_rms", "tyre_load_rms_ratio"):
        for other in names[1:]:
            d, hw, n = table.difference("nmpc-preview", other, road, m)
            base = table.stat(other, road, m).mean
            print(f"  nmpc-preview - {other:16s} {m:26s} {d:+.4g} +- {hw:.2g} ({100 * d / base:+.2f} %, "
                  f"{n} seeds)")
    samples = round(duration / PERIOD)
    for name in names:
        runs = [r for r in table.runs if r.controller == name and r.error is None]
        print(f"  {name:16s} wall per sample {1e3 * np.mean([r.wall_time for r in runs]) / samples:.3f} ms "
              f"(run, build included)")
    # per step, after each loop's graph is built: the loop (plant step included) and the RTI alone
    road = ms.iso8608("C", 20.0, seed=1)
    steps = 2000
    for name in names:
        c = controller_by_name(name, car, damper)[0]
        run_loop(car, damper, c, road, duration=0.05)
        t0 = time.perf_counter()
        res = run_loop(car, damper, c, road, duration=steps * PERIOD)
        per = (time.perf_counter() - t0) / steps
        line = f"  {name:16s} closed loop per sample {fmt(per)}"
        if name.startswith("nmpc"):
            ctrl = c.nmpc
            xs = np.array([res.states[n][:steps] for n in ctrl.state_names]).T
            zs = np.asarray(res["road_displacement"][:steps])
            ctrl.reset()
            t_rti, t_road = [], []
            for k in range(steps):
                ta = time.perf_counter()
                ahead = ctrl.road_ahead(road, k * PERIOD) if ctrl.preview else None
                t_road.append(time.perf_counter() - ta)
                t_rti.append(ctrl.step(xs[k], zs[k], ahead=ahead)[1]["solve_time"])
            line += (f"; RTI step median {fmt(np.median(t_rti))}, p90 {fmt(np.percentile(t_rti, 90))}"
                     + (f" (the road ahead evaluated in Python beside it: median {fmt(np.median(t_road))})"
                        if ctrl.preview else ""))
        print(line)


def loop_periods(seeds: int = 3, duration: float = 5.0) -> list:
    """Each control period's time inside the closed loop ``compare`` runs, for ``nmpc`` (with
    ``nmpc-preview`` and ``mpc+sfm`` beside it): the default scenario, ISO C at 20 m/s, the loop
    stepped one period per call of its compiled graph (its blocks are otherwise many periods, whose
    calls show only averages) and timed from call to call, so the Python around each call is
    counted too. The metrics equal the blocked run's (checked here)."""
    import mrsuspension.control.feedback as fb
    car, damper = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    names = ("nmpc", "nmpc-preview", "mpc+sfm")
    ctrls = {name: ms.controller(name, car=car, mr=damper) for name in names}
    starts, cpu, real, blocks = [], [], fb.buffered_call, fb.BLOCK_SIZES
    per = {name: [] for name in names}
    per_cpu = {name: [] for name in names}
    same = True

    def stamped(F, args):
        starts.append(time.perf_counter())
        cpu.append(time.thread_time())
        return real(F, args)
    for seed in range(seeds):
        road = ms.iso8608("C", 20.0, seed=seed)
        for name in names:
            blocked = ms.closed_loop(car, damper, ctrls[name], road, duration=duration).metrics
            starts.clear()
            cpu.clear()
            fb.BLOCK_SIZES, fb.buffered_call = (1,), stamped
            try:
                one = ms.closed_loop(car, damper, ctrls[name], road, duration=duration).metrics
            finally:
                fb.BLOCK_SIZES, fb.buffered_call = blocks, real
            per[name].extend(np.diff(starts))
            per_cpu[name].extend(np.diff(cpu))
            same &= all(abs(one[k] - blocked[k]) <= 1e-12 * max(1.0, abs(blocked[k]))
                        or (np.isnan(one[k]) and np.isnan(blocked[k])) for k in blocked)  # nan: no step
    print(f"\neach control period in compare's loop, {seeds} seeds x {duration:g} s of ISO C at 20 m/s, default "
          f"car and damper, one period per call, call to call (load at end {os.getloadavg()[0]:.2f}):")
    for name in names:
        d, c = np.asarray(per[name]), np.asarray(per_cpu[name])
        print(f"  {name:14s} wall: median {fmt(np.median(d))}, p90 {fmt(np.percentile(d, 90))}, "
              f"p99 {fmt(np.percentile(d, 99))}, max {fmt(d.max())} over {d.size} periods")
        print(f"  {'':14s} CPU:  median {fmt(np.median(c))}, p90 {fmt(np.percentile(c, 90))}, "
              f"p99 {fmt(np.percentile(c, 99))} (the thread's own time: what waiting for a core adds is not in it)")
    print(f"  metrics of the one-period runs equal the blocked runs' to 1e-12: {same}")
    d = np.asarray(per["nmpc"])
    return [("nmpc median <= 1 ms per period in the loop", np.median(d) <= 1e-3),
            ("nmpc p90 <= 2 ms per period in the loop", np.percentile(d, 90) <= 2e-3),
            ("one-period runs equal the blocked runs", same)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--nmpc", action="store_true", help="the nonlinear MPC's timings only (about 30 s)")
    which.add_argument("--pays", action="store_true",
                       help="the nonlinear MPC against mpc+sfm, lqr+sfm and skyhook+sfm in compare (about 2 min)")
    which.add_argument("--nmpc-preview", action="store_true",
                       help="nmpc-preview against nmpc, mpc-preview+sfm and mpc+sfm in compare (about 2 min)")
    which.add_argument("--nmpc-loop", action="store_true",
                       help="each control period of nmpc (and nmpc-preview, mpc+sfm) inside compare's loop (about 1 min)")
    args = ap.parse_args()
    print(machine())
    if args.pays:
        pays()
        return 0
    if args.nmpc_preview:
        preview_pays()
        return 0
    if args.nmpc_loop:
        for name, ok in loop_periods():
            print(f"  target {name}: {'MET' if ok else 'NOT met'}")
        return 0
    if args.nmpc:
        verdicts = nmpc_timings()
        for name, ok in verdicts:
            print(f"  target {name}: {'MET' if ok else 'NOT met'}")
        return 0
    design = lqr(ms.load_vehicle("thesis"))
    road = ms.iso8608("C", 20.0, seed=1)
    verdicts = []
    for N in HORIZONS:
        fast = mpc(design, horizon=N, period=PERIOD)
        slow = mpc_control(design, horizon=N, period=PERIOD)
        fast.step(np.zeros(4), 0.0)  # first call: CasADi sets up its memory
        fast.reset()
        qs, vs, fs, t_step, t_qp, active = closed_loop(fast, road, STEPS)
        sl = slice(CONTROL_START, CONTROL_START + CONTROL_STEPS)
        t_slow, f_slow = [], []
        for q, v in zip(qs[sl], vs[sl]):
            t0 = time.perf_counter()
            f, _ = slow.step(q, v)
            t_slow.append(time.perf_counter() - t0)
            f_slow.append(f)
        t_slow = np.array(t_slow)
        diff = np.max(np.abs(np.array(f_slow) - fs[sl]))
        med, p90 = np.median(t_step), np.percentile(t_step, 90)
        med_same = np.median(t_step[sl])
        ratio = np.median(t_slow) / med_same
        print(f"\nhorizon N = {N}, period {PERIOD * 1e3:g} ms, solver {fast.solver}, F_max {fast.force_max:g} N")
        print(f"  CasADi MPC, {STEPS} steps:       step() median {fmt(med)}, p90 {fmt(p90)}   "
              f"(QP evaluation alone: median {fmt(np.median(t_qp))}, p90 {fmt(np.percentile(t_qp, 90))})")
        print(f"  python-control, {CONTROL_STEPS} steps:   step() median {fmt(np.median(t_slow))}, "
              f"p90 {fmt(np.percentile(t_slow, 90))}")
        print(f"  ratio of medians on the same {CONTROL_STEPS} states: {ratio:8.0f}x  "
              f"(CasADi median there {fmt(med_same)})")
        print(f"  semi-active bound active (F_0 at 0 or +-F_max): {100 * active.mean():5.1f} % of CasADi steps, "
              f"{100 * active[sl].mean():5.1f} % of the compared ones")
        print(f"  max |first move difference| on the compared states: {diff:.3g} N "
              f"({100 * diff / fast.force_max:.3g} % of F_max); rms force {np.sqrt(np.mean(fs ** 2)):.1f} N")
        checks = [(f"N={N} median <= {TARGET_MEDIAN * 1e3:g} ms", med <= TARGET_MEDIAN),
                  (f"N={N} p90 <= {TARGET_P90 * 1e3:g} ms", p90 <= TARGET_P90),
                  (f"N={N} >= {TARGET_RATIO:g}x faster than python-control", ratio >= TARGET_RATIO)]
        for name, ok in checks:
            print(f"  target {name}: {'MET' if ok else 'NOT met'}")
        verdicts += checks
    more = nmpc_timings()
    for name, ok in more:
        print(f"  target {name}: {'MET' if ok else 'NOT met'}")
    verdicts += more
    print(f"\nall targets: {'MET' if all(ok for _, ok in verdicts) else 'NOT all met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
