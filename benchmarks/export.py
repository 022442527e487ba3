"""Cost per step of the exported C controllers, and their agreement with the library.

Usage: ``python benchmarks/export.py [--seconds 10] [--repeats 50]``

For each of skyhook+sfm, modified-skyhook+hsf, lqr+sfm and mpc+sfm on the
default setting (passenger-car, spencer1997-passenger-car): export the C,
compile it with the system's compiler (``CC``, default ``cc``; ``-std=c99
-O2``), record the measurements of a closed loop over ``--seconds`` of ISO
8608 class C at 20 m/s (seed 1), and run the harness on them twice: once to
compare its commands with the loop's (they must be equal at every sample),
once with ``--time`` (the mean time per step over the whole record, median
of ``--repeats`` repeats; and every step timed alone, its 99th percentile
and worst). Also the generated law's size in CasADi instructions, a
machine-independent measure of its work.

Budget (from the issue): about 10 us per step for the skyhook family on an
MCU. The host's times are not an MCU's: an MCU without a double-precision
FPU emulates every double operation.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import mrsuspension as ms
from mrsuspension.control.registry import controller_by_name
from mrsuspension.control import export as ex
from mrsuspension.control.feedback import closed_loop

CONTROLLERS = ("skyhook+sfm", "modified-skyhook+hsf", "lqr+sfm", "mpc+sfm")
BUDGET = 10e-6  # s per step, the skyhook family on an MCU


def machine() -> str:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    cc = shlex.split(os.environ.get("CC", "cc"))
    version = subprocess.run([*cc, "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent).stdout.strip() or "unknown"
    except OSError:
        commit = "unknown"
    return (f"machine: nproc={os.cpu_count()}, cpu={cpu}, load average={load}\n"
            f"compiler: {' '.join(version) or cc[0]}; python {platform.python_version()}, "
            f"mrsuspension {ms.__version__} at {commit}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the recorded run [s] (default 10)")
    ap.add_argument("--repeats", type=int, default=50, help="timed passes over the record (default 50)")
    args = ap.parse_args(argv)
    print(machine())
    car, damper = ms.load_vehicle(ex.DEFAULT_VEHICLE), ms.load_damper(ex.DEFAULT_DAMPER)
    cc = shlex.split(os.environ.get("CC", "cc"))
    failed = False
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in CONTROLLERS:
            folder = Path(tmp) / ex.c_name(name)
            ex.export(name, folder, car=car, damper=damper)
            made = ex.build(name, car, damper)
            p = made.prefix
            exe = folder / "harness"
            subprocess.run([*cc, "-std=c99", "-O2", "-o", str(exe), str(folder / "harness.c"),
                            str(folder / f"{p}.c"), str(folder / f"{p}_law.c"), "-lm"], check=True)
            c, _ = controller_by_name(name, car, damper)
            r = closed_loop(car, damper, c, ms.iso8608("C", 20.0, seed=1), duration=args.seconds)
            csv = folder / "m.csv"
            ex.write_measurements(csv, ex.measurements(r))
            with open(csv) as fh:
                out = subprocess.run([str(exe)], stdin=fh, capture_output=True, text=True, check=True).stdout
            cmd = np.array([float(v) for v in out.splitlines()[1:]])
            same = int(np.sum(cmd == r["command"][:-1]))
            with open(csv) as fh:
                err = subprocess.run([str(exe), "--time", str(args.repeats)], stdin=fh, capture_output=True,
                                     text=True, check=True).stderr
            nums = [float(x) for x in re.findall(r"([0-9.]+) ns", err)]
            mean, fastest, p99, worst = nums[0], nums[1], nums[2], nums[3]
            size = made.files[f"{p}_law.c"].decode().count("\n")
            rows.append((name, len(cmd), same, mean, fastest, p99, worst, size))
            failed |= same != len(cmd)
    print(f"\n{'controller':22s} {'samples':>7s} {'equal':>7s} {'mean/step':>10s} {'fastest':>9s} "
          f"{'p99 alone':>10s} {'worst':>10s}")
    for name, n, same, mean, fastest, p99, worst, _ in rows:
        print(f"{name:22s} {n:7d} {same:7d} {mean:8.1f}ns {fastest:7.1f}ns {p99:8.1f}ns {worst:8.1f}ns")
    sky = [r for r in rows if not r[0].startswith(("lqr", "mpc"))]
    print(f"\nbudget {BUDGET * 1e6:g} us per step for the skyhook family: worst mean "
          f"{max(r[3] for r in sky):.1f} ns on this host "
          f"({'met' if max(r[3] for r in sky) * 1e-9 <= BUDGET else 'NOT met'})")
    if failed:
        print("FAILED: some exported commands differ from the loop's", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
