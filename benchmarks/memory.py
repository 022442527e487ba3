"""Memory benchmark: peak memory per output sample of long quarter-car runs.

Each case runs in a fresh process, one process per (case, duration), so no
run's peak mixes with another's. The peak is the operating system's own
account of the finished process: its maximum resident set size, as
``os.wait4`` (the per-child form of ``getrusage(RUSAGE_CHILDREN)``) and
``/usr/bin/time`` report it. On Linux a child's peak starts from its
parent's resident size at the time it is started (500 MB in the parent gives
a ``python -c pass`` child a 514 MB peak), so this driver imports nothing but
the standard library and stays near 10 MB, below every child's peak.

The case: Spencer's damper (``spencer1997``) in the ``thesis`` car over ISO
8608 class C at 20 m/s (seed 1), constant 1.0 V, output step dt = 1 ms.

Cases:

(a) ``lib``: ``simulate(car, damper, road, duration=D, command=1.0)``,
    every signal kept;
(b) ``lib-metrics``: the same with ``signals=False`` (metrics only);
(c) ``cli-json``: ``python -m mrsuspension simulate --road iso-C --speed 20
    --seed 1 --command 1.0 --duration D --json out.json --no-plot`` (the
    passive baseline run on, as by default);
(d) ``cli-csv``: the same with ``--signals out.csv --no-plot`` instead of
    ``--json`` (the CSV is streamed as the run goes).

Reported per case and duration: the peak, the peak above the import baseline
(a process that only imports mrsuspension), and bytes per output sample,
``(peak(D) - peak(D_small)) / (samples(D) - samples(D_small))`` with
``D_small`` the shortest duration (2 s), so that imports, the model and the
solver's fixed cost do not count. ``marginal`` is the same between
consecutive durations: what each further sample costs once every fixed cost
has been paid.

Requirement: at most 250 bytes per output sample above the baseline for a run
that returns every signal ((a) and (c)); metrics-only and streaming runs
((b), (d)) should be far below. Exits with status 1 if (a) or (c) exceeds 250.

Run::

    python benchmarks/memory.py            # 2, 60, 300 s; about 3 min
    python benchmarks/memory.py --long     # adds 3600 s; about 20 min more
    python benchmarks/memory.py --durations 2 30 --cases lib cli-json
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

DT = 1e-3        # s, output step
SPEED = 20.0     # m/s
SEED = 1
COMMAND = 1.0    # V
BOUND = 250.0    # bytes per output sample, for runs that return every signal
FAR_BELOW = 25.0  # bytes per output sample we call "far below" (a tenth of the bound)
DURATIONS = [2.0, 60.0, 300.0]
LONG = 3600.0

CASES = {
    "lib": "(a) simulate(...), signals kept",
    "lib-metrics": "(b) simulate(..., signals=False)",
    "cli-json": "(c) CLI --json (passive baseline on)",
    "cli-csv": "(d) CLI --signals out.csv (streamed)",
}
#: Cases held to the 250 B/sample bound (exit status 1 if exceeded).
BOUNDED = ("lib", "cli-json")


def samples(duration: float) -> int:
    return round(duration / DT) + 1


def command(case: str, duration: float) -> list[str]:
    """The child process of one run (in its own empty working folder)."""
    py = sys.executable
    if case == "import":
        return [py, "-c", "import mrsuspension"]
    if case in ("lib", "lib-metrics"):
        return [py, os.path.abspath(__file__), "--worker", case, "--duration", repr(duration)]
    cli = [py, "-m", "mrsuspension", "simulate", "--road", "iso-C", "--speed", f"{SPEED:g}", "--seed", str(SEED),
           "--command", f"{COMMAND:g}", "--duration", f"{duration:g}"]
    if case == "cli-json":
        return cli + ["--json", "out.json", "--no-plot"]
    if case == "cli-csv":
        return cli + ["--signals", "out.csv", "--no-plot"]
    raise ValueError(case)


def worker(case: str, duration: float) -> int:
    """Child side of the library cases: one simulate call, then exit."""
    import mrsuspension as ms

    car = ms.load_vehicle("thesis")
    damper = ms.load_damper("spencer1997")
    road = ms.iso8608("C", SPEED, seed=SEED)
    keep = case == "lib"
    r = ms.simulate(car, damper, road, duration=duration, dt=DT, command=COMMAND, signals=keep)
    if keep:  # every signal is there, whole
        assert all(v.size == samples(duration) for _, _, v in r.columns())
    else:
        assert not r.kept_signals and r.metrics
    return 0


def run(case: str, duration: float) -> dict:
    """One fresh process: its peak RSS [bytes], wall and CPU time [s], exit code."""
    folder = tempfile.mkdtemp(prefix="mrs-mem-")
    try:
        with open(os.path.join(folder, "stdout"), "wb") as out, open(os.path.join(folder, "stderr"), "wb") as err:
            t0 = time.perf_counter()
            p = subprocess.Popen(command(case, duration), cwd=folder, stdout=out, stderr=err,
                                 stdin=subprocess.DEVNULL)
            _, status, ru = os.wait4(p.pid, 0)
            wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode != 0:
            with open(os.path.join(folder, "stderr"), "rb") as fh:
                tail = fh.read().decode(errors="replace").strip().splitlines()[-5:]
            raise RuntimeError(f"{case} at {duration:g} s exited with {p.returncode}: " + " | ".join(tail))
        scale = 1 if sys.platform == "darwin" else 1024  # ru_maxrss: bytes on macOS, KiB on Linux
        return {"peak": ru.ru_maxrss * scale, "wall": wall, "cpu": ru.ru_utime + ru.ru_stime}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def machine_facts() -> list[str]:
    def sh(cmd):
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=60).stdout.strip()
        except Exception as exc:  # informative only
            return f"({exc})"
    cpu = sh("lscpu | grep 'Model name'").split(":", 1)[-1].strip()
    versions = sh(f"{sys.executable} -c \"import platform, numpy, scipy, casadi, mrsuspension as m; "
                  f"print('python', platform.python_version(), ', numpy', numpy.__version__, ', scipy', "
                  f"scipy.__version__, ', casadi', casadi.__version__, ', mrsuspension', m.__version__)\"")
    pkg = sh(f"{sys.executable} -c \"import os, mrsuspension as m; print(os.path.dirname(m.__file__))\"")
    head = sh(f"git -C {os.path.dirname(pkg)!r} rev-parse --short HEAD 2>/dev/null")
    dirty = sh(f"git -C {os.path.dirname(pkg)!r} status --porcelain -- {pkg!r} 2>/dev/null")
    source = (f"commit {head}" + (" with local changes" if dirty else "")) if head else "not a git checkout"
    total = sh("grep MemTotal /proc/meminfo").split()[1:2]
    memory = f"{int(total[0]) / 2**20:.1f} GiB" if total else "?"
    return [f"nproc: {sh('nproc')}, CPU: {cpu}, memory: {memory}",
            versions.replace(" ,", ","), f"mrsuspension source: {source}",
            f"load average at start: {sh('cat /proc/loadavg')}"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--long", action="store_true", help=f"also run {LONG:g} s")
    ap.add_argument("--durations", type=float, nargs="+", default=None,
                    help=f"durations [s], the shortest is the baseline (default {' '.join(f'{d:g}' for d in DURATIONS)})")
    ap.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    ap.add_argument("--repeats", type=int, default=1, help="processes per (case, duration); the median peak is used")
    ap.add_argument("--worker", choices=["lib", "lib-metrics"], help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.worker, args.duration)

    durations = sorted(set(args.durations or DURATIONS + ([LONG] if args.long else [])))
    if len(durations) < 2:
        ap.error("give at least two durations")
    facts = machine_facts()
    print("\n".join(facts))
    print(f"case: thesis car + spencer1997, ISO 8608 C at {SPEED:g} m/s (seed {SEED}), {COMMAND:g} V, dt {DT * 1e3:g} ms; "
          f"peak RSS of each finished process (os.wait4), one fresh process per run, median of {args.repeats}\n")

    peaks: dict = {}
    imports = [run("import", 0.0)["peak"] for _ in range(max(1, args.repeats))]
    base = statistics.median(imports)
    print(f"import baseline (python -c 'import mrsuspension'): {base / 2**20:.1f} MiB\n", flush=True)
    # one round over every (duration, case) per repeat
    for _ in range(max(1, args.repeats)):
        for d in durations:
            for case in args.cases:
                r = run(case, d)
                peaks.setdefault((case, d), []).append(r)
                print(f"  ran {case} {d:g} s: peak {r['peak'] / 2**20:.1f} MiB, {r['wall']:.1f} s", file=sys.stderr,
                      flush=True)

    head = (f"{'case':40s} {'duration':>8s} {'samples':>9s} {'peak':>9s} {'above imp.':>10s} "
            f"{'B/sample':>9s} {'marginal':>9s} {'wall':>7s}")
    print(head)
    print(f"{'':40s} {'[s]':>8s} {'':>9s} {'[MiB]':>9s} {'[MiB]':>10s} {'vs ' + format(durations[0], 'g') + ' s':>9s} "
          f"{'[B/smp]':>9s} {'[s]':>7s}")
    print("-" * len(head))
    worst = {}
    for case in args.cases:
        prev = None
        for d in durations:
            runs = peaks[(case, d)]
            pk = statistics.median(r["peak"] for r in runs)
            wall = statistics.median(r["wall"] for r in runs)
            n = samples(d)
            if d == durations[0]:
                small, n_small = pk, n
                per, marg = "-", "-"
            else:
                b = (pk - small) / (n - n_small)
                m = (pk - prev[0]) / (n - prev[1])
                worst[case] = max(worst.get(case, -1e300), b)
                per, marg = f"{b:9.1f}", f"{m:9.1f}"
            print(f"{CASES[case]:40s} {d:8g} {n:9d} {pk / 2**20:9.1f} {(pk - base) / 2**20:10.1f} "
                  f"{per:>9s} {marg:>9s} {wall:7.1f}")
            prev = (pk, n)
        print()

    source = next(f for f in facts if f.startswith("mrsuspension source"))
    now = next(f for f in machine_facts() if f.startswith("mrsuspension source"))
    if now != source:
        print(f"WARNING: the library changed during the runs ({source} at the start, {now.split(': ', 1)[1]} at the end): "
              f"the processes did not all measure the same code\n")
    ok = True
    print(f"requirement: <= {BOUND:g} bytes per output sample above the import baseline for a run returning every "
          f"signal (worst over the durations, vs {durations[0]:g} s):")
    for case in args.cases:
        if case not in worst:
            continue
        if case in BOUNDED:
            met = worst[case] <= BOUND
            ok &= met
            print(f"  {CASES[case]:40s} {worst[case]:8.1f} B/sample  {'MET' if met else 'NOT met'}")
        else:
            far = worst[case] <= FAR_BELOW
            print(f"  {CASES[case]:40s} {worst[case]:8.1f} B/sample  "
                  f"{'far below (<= ' + format(FAR_BELOW, 'g') + ')' if far else 'NOT far below (> ' + format(FAR_BELOW, 'g') + ')'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
