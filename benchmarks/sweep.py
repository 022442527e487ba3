"""Sweep throughput: a controller comparison over many seeds on 1 and 2 workers.

``compare`` runs every (controller, seed) pair of an ISO 8608 class C road
at 20 m/s as independent runs. This script times the same sweep serially,
on 2 local worker processes, and on a Dask ``LocalCluster`` of 2 worker
processes on loopback (the path ``--scheduler`` takes to a real cluster),
and checks that every result equals the serial one. It reports runs per
second and simulated seconds per wall second.

Run::

    python benchmarks/sweep.py
    python benchmarks/sweep.py --seeds 8 --duration 10
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import mrsuspension as ms
from mrsuspension.control.comparison import compare

CONTROLLERS = ["passive", "skyhook+sfm", "modified-skyhook+sfm", "groundhook+hsf", "hybrid+sfm"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="seeds of the road (default 6)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    args = ap.parse_args()
    import casadi
    import numpy
    print(f"nproc {os.cpu_count()}, python {sys.version.split()[0]}, numpy {numpy.__version__}, "
          f"casadi {casadi.__version__}, load {os.getloadavg()}")
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    kw = dict(duration=args.duration, seeds=args.seeds, controllers=CONTROLLERS)
    runs = args.seeds * len(CONTROLLERS)
    compare(car, damper, "iso-C", duration=0.1, seeds=1, controllers=CONTROLLERS)  # compile once per machine
    results = {}
    t = time.perf_counter()
    serial = compare(car, damper, "iso-C", **kw)
    results["serial, 1 process"] = time.perf_counter() - t
    t = time.perf_counter()
    local = compare(car, damper, "iso-C", workers=2, **kw)
    results["2 local worker processes"] = time.perf_counter() - t
    same = {"2 local worker processes": local.to_dict() == serial.to_dict()}
    try:
        from distributed import LocalCluster
    except ImportError:
        print("dask.distributed is not installed: pip install 'mrsuspension[cluster]' for the cluster row")
    else:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=":0") as cluster:
            compare(car, damper, "iso-C", duration=0.1, seeds=2, controllers=CONTROLLERS,
                    scheduler=cluster.scheduler_address)  # workers load the compiled graphs
            t = time.perf_counter()
            dask = compare(car, damper, "iso-C", scheduler=cluster.scheduler_address, **kw)
            results["Dask LocalCluster, 2 workers"] = time.perf_counter() - t
            same["Dask LocalCluster, 2 workers"] = dask.to_dict() == serial.to_dict()
    base = results["serial, 1 process"]
    print(f"sweep: {len(CONTROLLERS)} controllers x {args.seeds} seeds = {runs} runs of {args.duration:g} s "
          f"on ISO 8608 class C at 20 m/s")
    for name, wall in results.items():
        check = "" if name not in same else ("; results equal the serial run" if same[name] else
                                             "; RESULTS DIFFER from the serial run")
        print(f"{name:32s} {wall:6.2f} s  {runs / wall:6.1f} runs/s  {runs * args.duration / wall:7.0f} "
              f"simulated s per s  speed-up {base / wall:4.2f}{check}")
    return 0 if all(same.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
