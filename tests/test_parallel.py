"""Tests of mrsuspension.parallel: runs serially and on local processes."""

import os
import signal
import threading
import time

import pytest

from mrsuspension.parallel import run_tasks


def _square(x):
    return x * x


def _slow(x):
    time.sleep(60)
    return x


def test_local_processes_give_the_serial_answers_in_order():
    tasks = list(range(7))
    assert run_tasks(_square, tasks, workers=2) == run_tasks(_square, tasks) == [x * x for x in tasks]


def test_an_interrupt_abandons_the_running_tasks_instead_of_waiting_for_them():
    """Ctrl-C (here a SIGINT to this process) while two workers run minute-long
    tasks ends the call at once, and the workers are gone."""
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        run_tasks(_slow, [1, 2, 3, 4], workers=2)
    assert time.monotonic() - start < 20
    time.sleep(0.5)
    import multiprocessing
    assert [p for p in multiprocessing.active_children() if p.is_alive()] == []
