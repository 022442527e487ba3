"""Speed benchmark: the command line's cost per simulated second against scipy LSODA.

The case: Spencer's damper (``spencer1997``) in the ``thesis`` car over ISO
8608 class C at 20 m/s (seed 1), constant 1.0 V, output step 1 ms, rtol 1e-6,
atol 1e-9 (the CLI's defaults).

Timed, interleaved (one round over every method per repeat), medians:

* **CLI, --no-baseline**: the whole process ``python -m mrsuspension simulate
  --road iso-C --speed 20 --seed 1 --command 1.0 --duration D --json out.json
  --no-plot --no-baseline --overwrite`` at two durations (20 s and 120 s). The
  cost per simulated second is the slope between them, so the fixed cost of a
  process (interpreter start, imports, CasADi plugin loading, the model) does
  not count; that fixed cost (the intercept) and each run's total are shown.
  Writing the JSON (every signal) is part of the time.
* **CLI, passive baseline on**: the same without ``--no-baseline`` (the CLI
  then also simulates the passive car, metrics only).
* **library**: ``simulate(car, damper, road, duration=D, command=1.0)`` in this
  process (after a warm-up), at the same two durations.
* **scipy LSODA**: ``solve_ivp(..., method='LSODA')`` on the plain-numpy
  right-hand side of ``quarter_car_iso.py`` (``NumpyQuarterCar``, imported from
  there), exact sum-of-sines road, analytic Jacobian, over 10 s in this
  process: the 'scipy LSODA, exact road, analytic jac' row of that benchmark.
  Its cost per simulated second is its wall time / 10 s.

Ratios are LSODA's seconds per simulated second over each toolkit method's,
taken round by round (LSODA and the method from the same round) and then the
median, so that a machine whose speed drifts affects both sides alike.
The requirement: >= 10x for the CLI with JSON (``--no-baseline``, the slope).
Wall clock is the measure; CPU time (user + sys of the process, or
``time.process_time`` in this process) is shown beside it, as it is less
sensitive to a busy machine.

With ``--compare`` it times instead the comparison command on its defaults
(``mrsuspension compare --json out.json``: the passenger car, twelve
controllers over five seeds of ISO 8608 class C, the passive row included)
at two durations (5 s and 20 s of each run), in fresh processes, and gives
the slope per simulated second of all its runs (60 runs: 60 simulated
seconds per second of ``--duration``), as wall and CPU time, and the
intercept: the fixed cost of the command. With ``--against DIR`` it times the
package in the source folder ``DIR`` too (a checkout of another commit, run
with ``PYTHONPATH=DIR``), round by round interleaved with this one, and gives
the ratio of the slopes.

Run::

    python benchmarks/cli_speed.py                 # 3 rounds, about 3 min
    python benchmarks/cli_speed.py --compare       # 3 rounds, about 2 min
    python benchmarks/cli_speed.py --compare --against ../other-checkout   # both, interleaved
    python benchmarks/cli_speed.py --repeats 5
    python benchmarks/cli_speed.py --quick         # 1 repeat, 5 s and 20 s: a smoke test
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import quarter_car_iso
from quarter_car_iso import COMMAND, DT, SPEED, load_average, machine_facts, numpy_setup, run_scipy

import mrsuspension as ms

SEED = 1
DURATIONS = (20.0, 120.0)
LSODA_DURATION = quarter_car_iso.DURATION  # 10 s
RTOL, ATOL = 1e-6, 1e-9
TARGET = 10.0


def cli_command(duration: float, baseline: bool) -> list[str]:
    cmd = [sys.executable, "-m", "mrsuspension", "simulate", "--road", "iso-C", "--speed", f"{SPEED:g}",
           "--seed", str(SEED), "--command", f"{COMMAND:g}", "--duration", f"{duration:g}",
           "--json", "out.json", "--no-plot", "--overwrite"]
    return cmd if baseline else cmd + ["--no-baseline"]


def run_cli(cmd: list[str], folder: str) -> dict:
    """One whole CLI process: wall and CPU time [s], and the simulate time it printed."""
    out_path = os.path.join(folder, "stdout")
    with open(out_path, "wb") as out, open(os.path.join(folder, "stderr"), "wb") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=folder, stdout=out, stderr=err, stdin=subprocess.DEVNULL)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    text = Path(out_path).read_text(encoding="utf-8", errors="replace")
    json_out = Path(folder, "out.json")
    if p.returncode != 0 or not json_out.exists() or not json_out.stat().st_size:
        err = Path(folder, "stderr").read_text(encoding="utf-8", errors="replace")
        raise RuntimeError(f"{' '.join(cmd[1:])} exited with {p.returncode}: {err.strip()[-500:]}")
    m = re.search(r"steps in ([0-9.]+) s", text)
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "simulate": float(m.group(1)) if m else float("nan")}


def run_in_process(fn) -> dict:
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}


def run_compare(duration: float, folder: str, tree: str | None = None) -> dict:
    """One ``mrsuspension compare`` process on its defaults with ``--json``: wall and CPU time [s]
    (user + sys of the process and the children it waited for: a compiler it ran, say). ``tree``:
    the source folder whose package runs (default: the one this script imported)."""
    cmd = [sys.executable, "-m", "mrsuspension", "compare", "--duration", f"{duration:g}", "--json", "out.json",
           "--overwrite"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([tree or _own_tree(), os.environ.get("PYTHONPATH", "")]))
    with open(os.path.join(folder, "stderr"), "wb") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=folder, stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL,
                             env=env)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd[1:])} failed: {Path(folder, 'stderr').read_text()[-500:]}")
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime}


def _own_tree() -> str:
    """The folder holding the package this script imported."""
    return str(Path(ms.__file__).resolve().parents[1])


def compare_speed(repeats: int, durations=(5.0, 20.0), runs: int = 60, against: str | None = None) -> int:
    """The comparison command's cost per simulated second (see the module's docstring); with
    ``against`` (another source folder of the package), that one's too, interleaved round by round."""
    print("\n".join(machine_facts()))
    trees = {"this": _own_tree()}
    if against is not None:
        if not Path(against, "mrsuspension", "__init__.py").is_file():
            raise SystemExit(f"--against must be a source folder holding the mrsuspension package, got {against!r}")
        trees = {"against": str(Path(against).resolve()), **trees}
    for label, tree in trees.items():
        print(f"{label}: {tree}")
    folder = tempfile.mkdtemp(prefix="mrs-compare-speed-")
    d1, d2 = durations
    times = {(t, d): [] for t in trees for d in durations}
    try:
        for tree in trees.values():
            run_compare(1.0, folder, tree)  # the compiled loops into the cache, if they are not yet (not timed)
        for rep in range(repeats):
            for label, tree in trees.items():
                for d in durations:
                    times[label, d].append(run_compare(d, folder, tree))
            print(f"  round {rep + 1}/{repeats} done (load {load_average()})", flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    slopes = {}
    for label in trees:
        for what in ("wall", "cpu"):
            per_round = [(b[what] - a[what]) / ((d2 - d1) * runs) for a, b in zip(times[label, d1], times[label, d2])]
            slope = slopes[label, what] = statistics.median(per_round)
            fixed = statistics.median(a[what] for a in times[label, d1]) - slope * d1 * runs
            total = statistics.median(b[what] for b in times[label, d2])
            print(f"{label}: compare defaults --json, {what}: {slope * 1e3:.2f} ms per simulated second = "
                  f"{1 / slope:.0f}x real time (slope between {d1:g} s and {d2:g} s, {runs} runs; per round "
                  f"{', '.join(f'{x * 1e3:.2f}' for x in per_round)}); fixed {fixed:.2f} s; the {d2:g} s command "
                  f"{total:.2f} s for {runs * d2:g} simulated s = {runs * d2 / total:.0f}x")
    if against is not None:
        for what in ("wall", "cpu"):
            ratio = statistics.median(
                ((b0[what] - a0[what]) / (b1[what] - a1[what]))
                for a0, b0, a1, b1 in zip(times["against", d1], times["against", d2], times["this", d1],
                                          times["this", d2]))
            print(f"against / this, {what} slope: {ratio:.2f}x (median of the per-round ratios)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--compare", action="store_true",
                    help="time the compare command on its defaults instead (its cost per simulated second)")
    ap.add_argument("--against", metavar="DIR",
                    help="with --compare: also time the package in source folder DIR (a checkout of another "
                         "commit), interleaved round by round, and give the ratio")
    ap.add_argument("--repeats", type=int, default=3, help="rounds over every method (medians reported; >= 3)")
    ap.add_argument("--durations", type=float, nargs=2, default=DURATIONS, metavar=("D1", "D2"),
                    help="the two CLI / library durations [s] (default 20 120)")
    ap.add_argument("--quick", action="store_true", help="1 repeat at 5 s and 20 s (a smoke test, not a result)")
    args = ap.parse_args(argv)
    if args.compare:
        return compare_speed(max(1, args.repeats), against=args.against)
    d1, d2 = (5.0, 20.0) if args.quick else sorted(args.durations)
    repeats = 1 if args.quick else max(1, args.repeats)
    if not d2 > d1:
        ap.error("the two durations must differ")

    print("\n".join(machine_facts()))
    car = ms.load_vehicle("thesis")
    damper = ms.load_damper("spencer1997")
    road = ms.iso8608("C", SPEED, seed=SEED)
    model, x0 = numpy_setup(car, damper, road)
    print(f"case: {car.name} car + {damper.name}, {road.describe()}, {COMMAND:g} V, dt {DT * 1e3:g} ms, "
          f"rtol {RTOL:g}, atol {ATOL:g}; CLI at {d1:g} s and {d2:g} s, LSODA over {LSODA_DURATION:g} s")
    # warm-up: CasADi plugins, numpy/scipy code paths (not timed)
    ms.simulate(car, damper, road, duration=0.05, dt=DT, command=COMMAND)
    run_scipy(model, road, x0, "LSODA", "exact", 1e-3, 1e-6, "analytic")

    folder = tempfile.mkdtemp(prefix="mrs-cli-speed-")
    methods = []
    for base, tag in ((False, "cli"), (True, "cli+passive")):
        for d in (d1, d2):
            methods.append(((tag, d), lambda d=d, base=base: run_cli(cli_command(d, base), folder)))
    for d in (d1, d2):
        methods.append((("library", d), lambda d=d: run_in_process(
            lambda: ms.simulate(car, damper, road, duration=d, dt=DT, command=COMMAND, rtol=RTOL, atol=ATOL))))
    methods.append((("lsoda", LSODA_DURATION), lambda: run_in_process(
        lambda: run_scipy(model, road, x0, "LSODA", "exact", RTOL, ATOL, "analytic"))))
    times: dict = {key: [] for key, _ in methods}
    try:
        for rep in range(repeats):
            for key, fn in methods:
                times[key].append(fn())
            print(f"  round {rep + 1}/{repeats} done (load {load_average()})", flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"load average at end: {load_average()}\n")

    def med(key, what):
        return statistics.median(r[what] for r in times[key])

    def slope(tag, what):
        """Median over rounds of the per-round slope between the two durations [s per simulated s]."""
        return statistics.median((b[what] - a[what]) / (d2 - d1) for a, b in zip(times[(tag, d1)], times[(tag, d2)]))

    def paired(tag, what, total=False):
        """Median over rounds of LSODA's cost per simulated second over the method's, both from the
        same round (so a machine whose speed drifts between rounds affects both alike)."""
        out = []
        for a, b, ls in zip(times[(tag, d1)], times[(tag, d2)], times[("lsoda", LSODA_DURATION)]):
            per = b[what] / d2 if total else (b[what] - a[what]) / (d2 - d1)
            out.append(ls[what] / LSODA_DURATION / per)
        return statistics.median(out)

    lsoda = {w: med(("lsoda", LSODA_DURATION), w) / LSODA_DURATION for w in ("wall", "cpu")}
    labels = {"cli": "CLI --json, --no-baseline",
              "cli+passive": "CLI --json, passive baseline on",
              "library": "library simulate() in-process"}
    head = (f"{'method':34s} {'total ' + format(d1, 'g') + ' s':>10s} {'total ' + format(d2, 'g') + ' s':>11s} "
            f"{'fixed':>7s} {'per sim s':>10s} {'LSODA/it':>9s} {'total/D2':>9s} {'LSODA/it':>9s} "
            f"{'cpu/sim s':>10s} {'LSODA/it':>9s}")
    print(f"wall clock [s], median of {repeats}; 'per sim s' is the slope between {d1:g} s and {d2:g} s (median "
          f"of the per-round slopes), 'fixed' its intercept;\n'total/D2' is the whole {d2:g} s run over {d2:g}; "
          f"'cpu/sim s' is the CPU-time slope; 'LSODA/it' = LSODA's cost per simulated second over the method's,\n"
          f"the median of the per-round ratios (LSODA and the method timed in the same round)")
    print(head)
    print("-" * len(head))
    result = {}
    for tag in ("cli", "cli+passive", "library"):
        t1, t2 = med((tag, d1), "wall"), med((tag, d2), "wall")
        s = slope(tag, "wall")
        sc = slope(tag, "cpu")
        result[tag] = paired(tag, "wall")
        print(f"{labels[tag]:34s} {t1:10.3f} {t2:11.3f} {t1 - s * d1:7.3f} {s:10.4f} {result[tag]:8.1f}x "
              f"{t2 / d2:9.4f} {paired(tag, 'wall', total=True):8.1f}x {sc:10.4f} {paired(tag, 'cpu'):8.1f}x")
    lt = med(("lsoda", LSODA_DURATION), "wall")
    print(f"{'scipy LSODA, exact road, anal. jac':34s} {'(' + format(LSODA_DURATION, 'g') + ' s run: ' + format(lt, '.3f') + ' s)':>30s} "
          f"{lsoda['wall']:10.4f} {1.0:8.1f}x {'':9s} {'':9s} {lsoda['cpu']:10.4f} {1.0:8.1f}x")
    inside = med(("cli", d2), "simulate")
    print(f"\ninside the CLI at {d2:g} s (--no-baseline): simulate's own stats['wall_time'] {inside:.3f} s of the "
          f"process's {med(('cli', d2), 'wall'):.3f} s (the rest: start-up, imports, model, JSON writing)")
    spread = {k: (min(r['wall'] for r in v), max(r['wall'] for r in v)) for k, v in times.items()}
    print("min-max wall per method: " + "; ".join(f"{k[0]} {k[1]:g} s {a:.2f}-{b:.2f}" for k, (a, b) in spread.items()))
    met = result["cli"] >= TARGET
    print(f"\nrequirement: the CLI with JSON (--no-baseline) >= {TARGET:g}x faster than scipy LSODA per simulated "
          f"second: {result['cli']:.1f}x, {'MET' if met else 'NOT met'}"
          f" (with the passive baseline on: {result['cli+passive']:.1f}x; the library call alone: "
          f"{result['library']:.1f}x)")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
