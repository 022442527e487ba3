"""Per-step solve time of the semi-active MPC: CasADi dense QP vs python-control (SLSQP).

Usage: ``python benchmarks/mpc.py``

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
"""

from __future__ import annotations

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


def main() -> int:
    print(machine())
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
    print(f"\nall targets: {'MET' if all(ok for _, ok in verdicts) else 'NOT all met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
