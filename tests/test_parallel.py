"""Tests of mrsuspension.parallel: runs serially and on local processes."""

import os
import time


from mrsuspension.parallel import run_tasks


def _square(x):
    return x * x


def _slow(x):
    time.sleep(60)
    return x


def test_local_processes_give_the_serial_answers_in_order():
    tasks = list(range(7))
    assert run_tasks(_square, tasks, workers=2) == run_tasks(_square, tasks) == [x * x for x in tasks]


_INTERRUPTED = """
import multiprocessing, os, signal, sys, threading, time
sys.path.insert(0, {tests!r})
from test_parallel import _slow
from mrsuspension.parallel import run_tasks

if __name__ == "__main__":
    threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    start = time.monotonic()
    try:
        run_tasks(_slow, [1, 2, 3, 4], workers=2)
    except KeyboardInterrupt:
        time.sleep(0.5)
        alive = [p for p in multiprocessing.active_children() if p.is_alive()]
        print("interrupted", round(time.monotonic() - start, 1), len(alive))
"""


def test_an_interrupt_abandons_the_running_tasks_instead_of_waiting_for_them(tmp_path):
    """Ctrl-C (a SIGINT to the process, in a process of its own: the test
    runner's workers take a SIGINT as their own) while two workers run
    minute-long tasks ends the call at once, and the workers are gone."""
    import subprocess
    import sys
    script = tmp_path / "interrupted.py"
    script.write_text(_INTERRUPTED.format(tests=os.path.dirname(os.path.abspath(__file__))))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    words = done.stdout.split()
    assert words[:1] == ["interrupted"], (done.stdout, done.stderr)
    assert float(words[1]) < 20 and words[2] == "0", done.stdout
