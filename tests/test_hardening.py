"""compare, thesis, closed_loop and mpc refuse bad input as simulate does.

The contract of the hardening issue, for the commands and calls added after
simulate's: every size argument has an estimate and a refusal before work,
nonsense is refused or warned about, messages name the command's own flags,
a signal ends a run with 130/143 and nothing written, and property tests
(hypothesis, derandomized by tests/conftest.py) throw values of every kind
at the flags and arguments. "Before any work" is checked by making the work
fail loudly (``no_work``), "no hang" by a wall-clock alarm (``deadline``),
and memory refusals on a fixed 8 GB machine (``small_machine``).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import mrsuspension as ms
from mrsuspension import checks, parallel, thesis
from mrsuspension.control import comparison as compare_module
from mrsuspension.checks import BadInput
from mrsuspension.control.comparison import compare
from mrsuspension.control import feedback as closed_loop_module
from mrsuspension.control.feedback import closed_loop
from mrsuspension.control.laws import controller
from mrsuspension.control.mpc import MPCError, mpc
from mrsuspension.simulation.stepper import SimulationError
from mrsuspension.model.parameters import ParameterError
from mrsuspension.model.vehicle import QuarterCarModel

from test_bad_input import MACHINE, REFUSALS, WEIRD, deadline, error_line, listing, run_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def sky():
    return controller("skyhook", "sfm")


# --- sizes: refused before work, with the estimate ----------------------------------------

@pytest.mark.parametrize("kwargs, words", [
    (dict(delay=10 ** 9), ["delay", "10000"]),
    (dict(delay=1000, duration=1.0), ["delay", "1000 samples", "not shorter"]),
    (dict(substeps=10 ** 6), ["substeps", "100", "adaptive"]),
    (dict(period=0.01), ["period", "5 ms", "Wk"]),
    (dict(duration=1e5), ["GB", "duration", "period"]),
    (dict(duration=1e9), ["duration", "control periods"]),
    (dict(noise="high"), ["noise", "dict"]),
    (dict(noise=["damper_force"]), ["noise", "dict"]),
])
def test_closed_loop_refuses_before_work(car, spencer, sky, no_work, small_machine, kwargs, words):
    kwargs.setdefault("duration", 1.0)
    with deadline(5, repr(kwargs)), pytest.raises(REFUSALS) as info:
        closed_loop(car, spencer, sky, ms.bump(), **kwargs)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_closed_loop_refuses_an_iso_road_too_fast_for_the_period(car, spencer, sky, no_work):
    with pytest.raises(BadInput, match="speed"):
        closed_loop(car, spencer, sky, ms.iso8608("C", speed=1e9), duration=0.1)


def test_the_memory_estimate_is_not_below_what_a_run_takes(car, spencer):
    """The estimate (per sample) against a measured 200 s run: 278 B per
    sample measured; the estimate must not be below it."""
    per_sample = (closed_loop_module.estimate_memory(10 ** 6, closed_loop_module.loop_values(
        QuarterCarModel(car, spencer))) - 50e6) / 10 ** 6
    assert 278 <= per_sample <= 400, per_sample


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(controllers="skyhook+sfm"), TypeError, ["string", "['skyhook+sfm']"]),
    (dict(controllers=42), TypeError, ["controllers", "list"]),
    (dict(controllers=["passive", "passive"]), ValueError, ["'passive'", "more than once"]),
    (dict(controllers=["skyhook+sfm", "skyhook+sfm", "lqr+sfm"]), ValueError, ["'skyhook+sfm'"]),
    (dict(seeds=10 ** 9), ValueError, ["seeds", "10000"]),
    (dict(road="bump", seeds=3), ValueError, ["seeds", "bump", "same for every seed"]),
    (dict(road="step", seeds=2), ValueError, ["seeds", "step"]),
    (dict(speed=1e9), ValueError, ["speed", "frequency"]),
    (dict(speed="20"), ValueError, ["speed"]),
    (dict(duration="1"), ValueError, ["duration"]),
    (dict(duration=1e9), ValueError, ["duration"]),
    (dict(duration=1.0005), ValueError, ["whole number"]),
    (dict(duration=1e5), MemoryError, ["GB", "duration"]),
    (dict(duration=2e4, workers=8), MemoryError, ["runs at once", "workers"]),
    (dict(period=2.0), ValueError, ["period", "5 ms"]),
    (dict(substeps=10 ** 6), ValueError, ["substeps"]),
    (dict(command=float("nan")), ValueError, ["command"]),
    (dict(progress="yes"), TypeError, ["progress"]),
    (dict(scheduler="tcp://127.0.0.1:99999"), ValueError, ["port", "65535"]),
    (dict(scheduler="http://host:8786"), ValueError, ["protocol"]),
    (dict(scheduler=12), ValueError, ["scheduler"]),
])
def test_compare_refuses_before_any_run(car, spencer, no_work, small_machine, kwargs, error, words):
    road = kwargs.pop("road", "iso-C")
    with deadline(5, repr(kwargs)), pytest.raises(error) as info:
        compare(car, spencer, road, **kwargs)
    for w in words:
        assert w in str(info.value), str(info.value)


@pytest.mark.parametrize("horizon, error", [(10 ** 6, MemoryError), (5000, MemoryError), (501, ValueError),
                                            (0, ValueError), ("20", ValueError), (2.5, ValueError)])
def test_mpc_horizon_is_refused_by_its_estimate(car, small_machine, horizon, error):
    with deadline(5, f"mpc(horizon={horizon!r})"), pytest.raises(error, match="horizon"):
        mpc(car, horizon=horizon)


def test_mpc_failures_have_their_own_type():
    assert issubclass(MPCError, RuntimeError) and MPCError is not RuntimeError


# --- workers and the cluster -------------------------------------------------------------

class _Pool:
    """A stand-in for ProcessPoolExecutor that records its size and runs serially."""
    sizes: list = []

    def __init__(self, max_workers):
        _Pool.sizes.append(max_workers)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, tasks):
        return map(fn, tasks)

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def test_workers_are_capped_at_the_tasks_and_warned_above_the_cores(monkeypatch):
    monkeypatch.setattr(parallel, "ProcessPoolExecutor", _Pool)
    monkeypatch.setattr(parallel, "cores", lambda: 2)
    _Pool.sizes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert parallel.run_tasks(abs, [-1, -2], workers=1000) == [1, 2]
    assert _Pool.sizes == [2]
    assert not [w for w in caught if "cores" in str(w.message)]  # 2 processes on 2 cores
    with pytest.warns(RuntimeWarning, match="more than the 2 cores"):
        assert parallel.run_tasks(abs, [-1, -2, -3, -4], workers=4) == [1, 2, 3, 4]
    assert _Pool.sizes == [2, 4]


def test_workers_beyond_memory_are_refused(monkeypatch):
    monkeypatch.setattr(parallel, "ProcessPoolExecutor", _Pool)
    monkeypatch.setattr(checks, "available_memory", lambda: 1e9)
    monkeypatch.setattr(parallel, "cores", lambda: 128)
    with pytest.raises(MemoryError, match="worker processes"):
        parallel.run_tasks(abs, list(range(100)), workers=100)


@pytest.fixture
def mute_listener():
    """A port that accepts connections and never says a word."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held, stop = [], threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue
    th = threading.Thread(target=accept, daemon=True)
    th.start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    stop.set()
    th.join(2)
    for c in held:
        c.close()
    srv.close()


def test_a_scheduler_that_never_answers_is_given_up_on(car, spencer, no_work, mute_listener, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 1.0)
    started = time.perf_counter()
    with deadline(15, "compare(scheduler=<mute>)"), pytest.raises(parallel.ClusterUnavailable,
                                                                    match="no Dask scheduler answered"):
        compare(car, spencer, "bump", scheduler=mute_listener, duration=0.1)
    assert time.perf_counter() - started < 10


def test_an_invalid_port_is_refused_at_once(in_tmp, no_work):
    started = time.perf_counter()
    code, _, err = run_cli(["compare", "--scheduler", "tcp://127.0.0.1:99999"])
    assert code == 2 and time.perf_counter() - started < 3
    assert "--scheduler" in error_line(err, "compare") and "65535" in err


def test_without_dask_the_scheduler_flag_says_how_to_install_it(in_tmp, no_work, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    code, _, err = run_cli(["compare", "--scheduler", "tcp://127.0.0.1:8786", "--road", "bump"])
    assert code == 2, err
    assert "pip install 'mrsuspension[cluster]'" in error_line(err, "compare")
    assert listing(in_tmp) == []


# --- accepted nonsense: warned ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["passive", "thesis-bingham"])
def test_a_damper_without_a_command_under_semi_active_control_is_warned_once(car, name):
    damper = ms.load_damper(name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        compare(car, damper, "bump", duration=0.05, controllers=["skyhook+sfm", "groundhook+hsf", "lqr+ideal"])
    said = [str(w.message) for w in caught if "takes no command" in str(w.message)]
    assert len(said) == 1, said
    assert "skyhook+sfm" in said[0] and "groundhook+hsf" in said[0] and "lqr+ideal" not in said[0]


def test_a_controllable_damper_is_not_warned_about(car, spencer):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        closed_loop(car, spencer, controller("skyhook", "sfm"), ms.bump(), duration=0.02)
    assert not [w for w in caught if "takes no command" in str(w.message)]


def test_closed_loop_warns_about_a_commandless_damper(car):
    with pytest.warns(RuntimeWarning, match="takes no command"):
        closed_loop(car, ms.load_damper("thesis-bingham"), controller("skyhook", "sfm"), ms.bump(), duration=0.02)


# --- the command line: flags, exit status, nothing left ------------------------------------

@pytest.mark.parametrize("argv, words, absent", [
    (["compare", "--speed", "1e9", "--seeds", "1"], ["--speed"], ["dt"]),
    (["compare", "--period", "2"], ["--period"], ["dt"]),
    (["compare", "--duration", "1e9"], ["--duration", "--period"], ["dt"]),
    (["compare", "--duration", "1e5", "--seeds", "1"], ["GB", "--duration"], ["dt"]),
    (["compare", "--seeds", "1000000000"], ["--seeds"], []),
    (["compare", "--substeps", "1000000"], ["--substeps", "--integration adaptive"], ["integration="]),
    (["compare", "--controllers", "passive", "passive"], ["--controllers", "'passive'"], []),
    (["compare", "--road", "bump", "--seeds", "3"], ["--seeds", "bump"], ["seeds="]),
    (["compare", "--scheduler", "tcp://h:0"], ["--scheduler", "port"], []),
    (["thesis", "--duration", "1e9", "--out", "newdir"], ["--duration"], ["--dt", "--json"]),
    (["thesis", "--duration", "1e4", "--out", "newdir"], ["GB", "--duration"], ["--dt", "--json"]),
    (["thesis", "--duration", "0.0005"], ["--duration"], ["--dt"]),
    (["loops", "--cycles", "30000", "--no-plot"], ["--cycles", "25000"], ["points_per_cycle"]),
    (["simulate", "--road", "iso-C", "--speed", "1e4", "--dt", "1e-5", "--duration", "200", "--no-plot",
      "--no-baseline"], ["--speed", "--duration"], ["road_step", "'auto'"]),
])
def test_cli_refusals_name_only_the_commands_flags(in_tmp, no_work, small_machine, argv, words, absent):
    with deadline(10, repr(argv)):
        code, _, err = run_cli(argv)
    assert code == 2, err
    line = error_line(err, argv[0])
    for w in words:
        assert w in line, line
    for w in absent:
        assert w not in line, line
    assert listing(in_tmp) == []  # a refused thesis leaves no newdir/


def test_cli_compare_exits_non_zero_when_a_run_failed(in_tmp, monkeypatch):
    real = compare_module.closed_loop

    def failing(car_, damper_, ctrl, *a, **kw):
        if ctrl.name == "skyhook+sfm":
            raise SimulationError("IDA_TOO_MUCH_WORK", 0.01, "raise max_steps")
        return real(car_, damper_, ctrl, *a, **kw)
    monkeypatch.setattr(compare_module, "closed_loop", failing)
    code, out, err = run_cli(["compare", "--road", "bump", "--duration", "0.05", "--controllers", "skyhook+sfm",
                              "--json", "c.json"])
    assert code == 1, err
    assert "1 of 2 runs failed" in err and "IDA_TOO_MUCH_WORK" in err
    assert listing(in_tmp) == ["c.json"]  # the others' results, the failure recorded in them


def test_cli_a_bug_is_not_reported_as_bad_input(in_tmp, monkeypatch):
    """A TypeError from an operation on a wrong value (not a refusal) shows
    as the bug it is; a BadInput is exit 2."""
    from mrsuspension import cli

    def buggy(args):
        return None + 1
    monkeypatch.setitem(cli.COMMANDS, "controllers", buggy)
    with pytest.raises(TypeError):
        run_cli(["controllers"])

    def refusing(args):
        raise BadInput("--thing must be 3, got 4")
    monkeypatch.setitem(cli.COMMANDS, "controllers", refusing)
    code, _, err = run_cli(["controllers"])
    assert code == 2 and error_line(err, "controllers").endswith("--thing must be 3, got 4")

    def numpy_bug(args):
        np.zeros(3).reshape(2)
    monkeypatch.setitem(cli.COMMANDS, "controllers", numpy_bug)
    with pytest.raises(ValueError):
        run_cli(["controllers"])


# --- signals: 130/143 and nothing written -----------------------------------------------------

def _handlers_installed(pid: int) -> bool | None:
    """Whether process ``pid`` catches SIGTERM (the command's handlers are
    in place: Python itself leaves SIGTERM alone), or ``None`` where
    /proc does not say."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            caught = next(int(ln.split()[1], 16) for ln in fh if ln.startswith("SigCgt:"))
    except (OSError, StopIteration, ValueError):
        return None
    return bool(caught >> (signal.SIGTERM - 1) & 1)


def _interrupt(argv, folder, sig, after):
    """Run the command and send it ``sig`` ``after`` seconds into its main
    (where /proc tells when that starts; the package's own import before it
    takes from 0.3 s to over 1 s with the machine's load, and a signal there
    ends Python's way, outside the command)."""
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    p = subprocess.Popen([sys.executable, "-m", "mrsuspension", *argv], cwd=folder, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    start = time.monotonic()
    while _handlers_installed(p.pid) is False and p.poll() is None and time.monotonic() - start < 60:
        time.sleep(0.01)
    time.sleep(after)
    p.send_signal(sig)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail(f"{argv} did not end within 60 s of {sig.name}")
    return p.returncode, err


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("argv, after", [
    (["thesis", "--out", "th", "--duration", "1"], 0.0),  # in the heavy imports (CasADi, numpy), after the handlers
    (["thesis", "--out", "th", "--duration", "1"], 0.5),  # in the imports main does (exec of text among them)
    (["thesis", "--out", "th", "--duration", "1"], 4.0),
    (["compare", "--road", "bump", "--duration", "1", "--json", "c.json", "--report", "rep"], 2.0),
    (["identify", os.path.join(ROOT, "identification", "data", "mr-damper-sine-tests"), "--model", "modified-bouc-wen",
      "--json", "f.json", "--out", "f.toml", "--plot", "f.png"], 4.0),
], ids=["thesis-at-once", "thesis-early", "thesis-late", "compare", "identify"])
def test_a_signal_ends_the_command_with_nothing_written(tmp_path, argv, after, sig, code):
    status, err = _interrupt(argv, tmp_path, sig, after)
    if status == 0:
        pytest.skip(f"{argv[0]} finished within {after} s on this machine: nothing to interrupt")
    assert status == code, err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert listing(tmp_path) == [], listing(tmp_path)


_SIGNAL_IN_TEXT = """
import os, signal, sys, time
from mrsuspension import cli, interrupt

def command(args):
    # as an import that runs exec("from numpy import *"), or a dataclass being made
    exec("os.kill(os.getpid(), signal.{sig})\\nfor _ in range(200): time.sleep(0.001)")
    print("the text ran to its end", file=sys.stderr)
    interrupt.check()
    return 0

cli.COMMANDS["controllers"] = command
sys.exit(cli.main(["controllers"]))
"""


def _run_as_main(folder, package: str, source: str):
    """``python -m package`` of a package whose ``__main__`` is ``source``,
    with the project importable: the finished process."""
    (folder / package).mkdir()
    (folder / package / "__main__.py").write_text(source)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", package], cwd=folder, env=env, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_a_signal_inside_code_compiled_from_text_ends_with_the_signals_status(tmp_path, sig, code):
    """A KeyboardInterrupt leaving code that exec compiled from text makes
    ``python -m`` end by SIGINT (status -2) even when caught and turned into
    130 (the flaky thesis run): there the signal is recorded, not raised."""
    p = _run_as_main(tmp_path, "signal_in_text", _SIGNAL_IN_TEXT.format(sig=sig.name))
    assert p.returncode == code, (p.returncode, p.stderr)
    assert "the text ran to its end" in p.stderr and "no file written" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr, p.stderr


_SIGNAL_IN_FINALISER = """
import gc, os, signal, sys, time, weakref
from mrsuspension import cli, interrupt

class Thing:
    pass

def command(args):
    # as CI once saw: the handler ran inside a WeakKeyDictionary's callback,
    # where Python prints the KeyboardInterrupt as "Exception ignored" and goes on
    thing = Thing()
    weakref.finalize(thing, lambda: [os.kill(os.getpid(), signal.{sig}), time.sleep(0.05)])
    del thing
    gc.collect()
    print("the run went on after the finaliser", file=sys.stderr)
    interrupt.check()
    return 0

cli.COMMANDS["controllers"] = command
sys.exit(cli.main(["controllers"]))
"""


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_a_signal_inside_a_finaliser_ends_the_run_without_noise(tmp_path, sig, code):
    """A signal that lands in a finaliser cannot raise there; the run still
    ends at its next check, with the signal's status and no "Exception
    ignored" traceback."""
    p = _run_as_main(tmp_path, "signal_in_finaliser", _SIGNAL_IN_FINALISER.format(sig=sig.name))
    assert p.returncode == code, (p.returncode, p.stderr)
    assert "the run went on after the finaliser" in p.stderr and "no file written" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr


# --- property: each input runs or is refused before work with a message --------------------

#: Values a user would type for compare's flags, good and bad, capped so that
#: an accepted one is a short run.
COMPARE_TEXT = {
    "--seeds": ["1", "2", "0", "-1", "1000000000", "10001", "1.5", "x", ""],
    "--substeps": ["1", "2", "0", "101", "1000000", "-3", "nan"],
    "--duration": ["0.02", "0.05", "1e5", "1e9", "1e-9", "1.0005", "0", "-1", "inf", "nan", "abc"],
    "--period": ["0.001", "0.0005", "2", "0.005", "1e-9", "0", "nan", "0.003"],
    "--speed": ["20", "1e9", "1e6", "0", "-5", "inf", "5"],
    "--workers": ["1", "0", "-2", "x"],
    "--command": ["0", "1.5", "1e300", "nan", "-inf", "x"],
    "--road": ["bump", "step", "iso-C", "random", "cobbles", ""],
    "--integration": ["fixed", "adaptive", "rk4", ""],
    "--scheduler": ["tcp://127.0.0.1:99999", "", "tcp://:", "http://h:1", "tcp://h:x", "a b", "tcp://127.0.0.1:0"],
    "--controllers": [["passive"], ["skyhook+sfm"], ["passive", "passive"], ["skyhook"], ["s"], ["skyhook+sfm+x"],
                      ["lqr+ideal", "skyhook+hsf"], ["mpc+sfm"]],
    "--passive-damper": ["keep", "replace", "both"],
}


def _small(values: dict) -> dict:
    v = dict(values)
    v.setdefault("--duration", "0.02")
    v.setdefault("--controllers", ["skyhook+sfm"])
    try:
        if float(v["--duration"]) > 0.05 and float(v["--duration"]) < 1e3:
            v["--duration"] = "0.02"  # accepted: a long run
    except ValueError:
        pass
    if v.get("--integration") == "adaptive" or "mpc+sfm" in v["--controllers"]:
        v["--duration"] = "0.02" if v["--duration"] in COMPARE_TEXT["--duration"][:2] else v["--duration"]
    return v


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hardening-properties")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        mp.setenv("MPLBACKEND", "Agg")
        mp.setattr(checks, "available_memory", lambda: MACHINE)
        mp.setattr(parallel, "CONNECT_TIMEOUT", 0.5)
        yield folder


def _outcome(argv, cmd, folder, seconds=20):
    with deadline(seconds, f"main({argv!r})"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, _, err = run_cli(argv)
    event(f"status {code}")
    assert code in (0, 2, ("exit", 2)), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        error_line(err, cmd)
    assert listing(folder) == [], (argv, listing(folder))


@settings(max_examples=30, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_compare_runs_or_refuses(sandbox, data):
    fields = data.draw(st.lists(st.sampled_from(sorted(COMPARE_TEXT)), min_size=1, max_size=4, unique=True))
    values = _small({k: data.draw(st.sampled_from(COMPARE_TEXT[k]), label=k) for k in fields})
    argv = ["compare"]
    for k, v in values.items():
        argv += [k, *v] if isinstance(v, list) else [f"{k}={v}"]
    _outcome(argv, "compare", sandbox)


class _WorkStarted(Exception):
    pass


@settings(max_examples=25, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(duration=st.one_of(st.sampled_from(["1", "5", "0.5", "1e9", "1e4", "1e5", "0.0005", "1.0005", "0", "-1",
                                           "nan", "inf", "x", ""]), st.floats().map(repr)),
       out=st.sampled_from([None, "th", "", "no/such/dir", "th/"]))
def test_property_cli_thesis_is_refused_before_it_creates_anything(sandbox, duration, out, monkeypatch):
    """An accepted thesis run reaches the runs with nothing created yet (the
    runs are stubbed: the property is about refusals); a refused one ends
    with exit 2 and one line."""
    def stub(**kw):
        assert listing(sandbox) == [], listing(sandbox)
        raise _WorkStarted
    monkeypatch.setattr(thesis, "reproduce", stub)
    argv = ["thesis", f"--duration={duration}"] + ([] if out is None else ["--out", out])
    with deadline(10, repr(argv)):
        try:
            code, _, err = run_cli(argv)
        except _WorkStarted:
            event("accepted")
            assert listing(sandbox) == []
            return
    event(f"status {code}")
    assert code in (2, ("exit", 2)), (argv, code, err)
    assert "Traceback" not in err
    if code == 2:
        error_line(err, "thesis")
    assert listing(sandbox) == [], listing(sandbox)


CLOSED_LOOP_VALUES = {
    "duration": [0.02, 0.05, np.float64(0.03), 1e5, 1e9, 1.0005, "0.02"],
    "period": [1e-3, 5e-4, np.float32(1e-3), 2.0, 0.01, 4e-3],
    "delay": [0, 1, 3, np.int64(2), 10 ** 9, 10 ** 4, 19, 20, -1, 1.0],
    "noise": [None, {}, {"body_velocity": 0.01}, {"damper_force": -1.0}, {"tyre_force": 1.0}, "high",
              ["damper_force"], {"damper_force": np.nan}],
    "seed": [0, 3, np.int64(1), -1, 2 ** 70, 1.5],
    "substeps": [1, 2, np.int64(3), 0, 101, 10 ** 6, 2.0],
    "integration": ["fixed", "adaptive", "rk4", None, ["fixed"]],
    "command0": [None, 0.0, 1.0],
}


def _library_kwargs(values):
    return st.fixed_dictionaries({}, optional={
        k: st.one_of(st.sampled_from(v), st.sampled_from(WEIRD)) for k, v in values.items()})


def _library_outcome(call, kwargs):
    with deadline(20, repr(kwargs)), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            call(**kwargs)
            event("ran")
        except SimulationError as exc:
            event("SimulationError")
            assert str(exc).strip()
        except (ValueError, TypeError, ParameterError, MemoryError, KeyError) as exc:
            event(type(exc).__name__)
            assert str(exc).strip(), f"{type(exc).__name__} without a message for {kwargs!r}"


def _short(kwargs, integration_key="integration"):
    d = kwargs.get("duration", 0.02)
    if isinstance(d, (int, float)) and not isinstance(d, bool) and 0.05 < d < 1e3:
        kwargs["duration"] = 0.02
    kwargs.setdefault("duration", 0.02)
    return kwargs


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(kwargs=_library_kwargs(CLOSED_LOOP_VALUES))
def test_property_closed_loop_runs_or_refuses(car, spencer, sky, kwargs):
    kwargs = _short(kwargs)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checks, "available_memory", lambda: MACHINE)
        _library_outcome(lambda **kw: closed_loop(car, spencer, sky, ms.bump(), **kw), kwargs)


COMPARE_VALUES = {
    "controllers": [None, ["skyhook+sfm"], "skyhook+sfm", ["passive", "passive"], [], ["skyhook"], [1],
                    ("lqr+ideal",), {"skyhook+sfm"}],
    "seeds": [1, 2, 0, 10 ** 9, np.int64(2), 1.0, 10_001],
    "speed": [20.0, 1e9, np.float32(10.0), 0.0, "20"],
    "duration": CLOSED_LOOP_VALUES["duration"],
    "period": CLOSED_LOOP_VALUES["period"],
    "substeps": CLOSED_LOOP_VALUES["substeps"],
    "workers": [1, 0, -1, 1.5],
    "command": [0.0, 1.0, np.nan, "1"],
    "scheduler": [None, "", "tcp://127.0.0.1:99999", 5, "http://h:1"],
    "parallel_damping": [None, True, False, "yes"],
    "integration": ["fixed", "rk4", None],
}


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(road=st.sampled_from(["bump", "iso-C", "random", "cobbles"]), kwargs=_library_kwargs(COMPARE_VALUES))
def test_property_compare_runs_or_refuses(car, spencer, road, kwargs):
    kwargs = _short(kwargs)
    if kwargs.get("controllers", 0) is None or "controllers" not in kwargs:
        kwargs["controllers"] = ["skyhook+sfm"]  # the default set: 12 runs, the MPC's among them
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checks, "available_memory", lambda: MACHINE)
        _library_outcome(lambda **kw: compare(car, spencer, road, **kw), kwargs)


MPC_VALUES = {
    "horizon": [1, 5, 20, np.int64(10), 0, 501, 5000, 10 ** 6, 10 ** 30, 2.0],
    "period": [1e-3, np.float32(1e-3), 0.0, -1e-3, 1e3],
    "force_max": [3000.0, 1e9, 0.0, np.inf],
    "constraint": ["semi-active", "box", "none", "bogus", None],
    "terminal": ["riccati", "none", "bogus", 3],
}


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(kwargs=_library_kwargs(MPC_VALUES))
def test_property_mpc_builds_or_refuses(car, kwargs):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checks, "available_memory", lambda: MACHINE)
        _library_outcome(lambda **kw: mpc(car, **kw), kwargs)


# --- property: identify and predict flags run or are refused before work ---------------------

@pytest.fixture(scope="module")
def fit_data(tmp_path_factory):
    """Short tests outside the sandbox (whose listing must stay empty): a
    Bingham damper without a command, one stroke cycle at 5 ms steps, a
    file with a NaN, a folder of the good one and an empty folder."""
    from mrsuspension.identify.synthetic import synthetic
    folder = tmp_path_factory.mktemp("fit-data")
    good = synthetic("thesis-bingham", amplitude=0.01, frequency=2.0, cycles=2, step=5e-3, noise=2.0, seed=1)
    good.to_csv(folder / "good.csv")
    (folder / "tests").mkdir()
    good.to_csv(folder / "tests" / "good.csv")
    (folder / "empty").mkdir()
    lines = (folder / "good.csv").read_text().splitlines()
    lines[5] = ",".join(["nan"] + lines[5].split(",")[1:])
    (folder / "nan.csv").write_text("\n".join(lines) + "\n")
    return folder


FIT_DATA = ["good.csv", "tests", "empty", "nan.csv", "missing.csv", ""]

#: Values a user would type for identify's flags, good and bad.
IDENTIFY_TEXT = {
    "--model": ["bingham", "modified-bouc-wen", "foo", "", "passive"],
    "--start": ["thesis-bingham", "spencer1997", "nope", "x.toml"],
    "--fix": ["c0", "c0=5000", "c0=-5", "fc=1e400", "nope", "c0,c0", "=3", "c0=", "c0=nan", "fc_b"],
    "--free": ["fc_b", "nope", "c0", "c0,"],
    "--skip": ["0", "0.1", "-1", "100", "nan", "x"],
    "--max-step": ["2.5e-4", "1e-9", "0", "-1", "1", "x"],
    "--max-iter": ["1", "0", "-5", "200", "x", "1e3"],
    "--starts": ["1", "2", "0", "1000000000", "x"],
    "--seed": ["0", "-1", "x", "3"],
    "--workers": ["1", "0", "2", "-1"],
    "--split": ["0.5", "0", "1", "1.5", "x"],
    "--json": ["f.json", "f.txt", "", "no/such/f.json"],
    "--out": ["f.toml", "f.json", "", "no/such/f.toml"],
    "--plot": ["f.png", "f.bmp", "", "no/such/f.png"],
}

#: Values for predict's flags (a short run each: the damper is simulated).
PREDICT_TEXT = {
    "--damper": ["thesis-bingham", "spencer1997", "nope", "passive", ""],
    "--skip": ["0", "0.1", "-1", "100", "0.999", "nan", "x"],
    "--json": ["p.json", "p.txt", "", "no/such/p.json"],
    "--plot": ["p.png", "p.bmp", "", "no/such/p.png"],
}


def _argv(cmd, data, values, folder):
    argv = [cmd] + [str(folder / d) if d else "" for d in data]
    for k, v in values.items():
        argv += [f"{k}={v}"]
    return argv


def _check_refusal_or_run(argv, cmd, sandbox, code, err, wrote):
    event(f"status {code}")
    assert code in (0, 2, ("exit", 2)), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        error_line(err, cmd)
    left = listing(sandbox)
    if code == 0:  # what an accepted run wrote, and nothing else
        assert set(left) <= set(wrote), (argv, left)
        for name in left:
            os.remove(sandbox / name)
    assert listing(sandbox) == [], (argv, listing(sandbox))


@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_identify_is_refused_before_work_or_reaches_it(sandbox, fit_data, data, monkeypatch):
    """identify: every flag drawn from good and bad values. An accepted
    input reaches the fit's work (stubbed: the property is about refusals)
    with nothing created; a refused one ends with exit 2 and one line,
    nothing written, no traceback."""
    from mrsuspension.identify import fitting as fit_module

    def stub(*args, **kwargs):
        assert listing(sandbox) == [], listing(sandbox)
        raise _WorkStarted
    monkeypatch.setattr(fit_module, "_Problem", stub)
    files = data.draw(st.lists(st.sampled_from(FIT_DATA), min_size=1, max_size=2), label="DATA")
    fields = data.draw(st.lists(st.sampled_from(sorted(IDENTIFY_TEXT)), max_size=5, unique=True), label="flags")
    values = {k: data.draw(st.sampled_from(IDENTIFY_TEXT[k]), label=k) for k in fields}
    values.setdefault("--model", "bingham")
    argv = _argv("identify", files, values, fit_data)
    with deadline(20, repr(argv)), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            code, _, err = run_cli(argv)
        except _WorkStarted:
            event("reached the fit")
            assert listing(sandbox) == []
            return
    _check_refusal_or_run(argv, "identify", sandbox, code, err, wrote=[])


@settings(max_examples=30, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_predict_runs_or_is_refused_before_work(sandbox, fit_data, data):
    """predict, run for real on the short test: exit 0 with only the files
    asked for, or exit 2 with one line and nothing written."""
    files = data.draw(st.lists(st.sampled_from(FIT_DATA), min_size=1, max_size=2), label="DATA")
    fields = data.draw(st.lists(st.sampled_from(sorted(PREDICT_TEXT)), max_size=3, unique=True), label="flags")
    values = {k: data.draw(st.sampled_from(PREDICT_TEXT[k]), label=k) for k in fields}
    values.setdefault("--damper", "thesis-bingham")
    argv = _argv("predict", files, values, fit_data)
    with deadline(30, repr(argv)), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, _, err = run_cli(argv)
    _check_refusal_or_run(argv, "predict", sandbox, code, err,
                          wrote=[values[k] for k in ("--json", "--plot") if k in values])


def test_a_tls_scheduler_runs_a_comparison_as_the_serial_run(tmp_path):
    """compare(scheduler=client) over a Dask cluster that speaks only TLS
    (distributed's Security with a self-signed certificate, made here with
    the openssl command): the runs come back equal to the serial ones, so
    a user's trusted cluster can be reached encrypted."""
    import shutil
    import subprocess
    import warnings

    distributed = pytest.importorskip("distributed")
    if shutil.which("openssl") is None:
        pytest.skip("no openssl command to make a test certificate")
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=localhost", "-addext",
                    "subjectAltName=DNS:localhost,IP:127.0.0.1"], check=True, capture_output=True)
    from distributed.security import Security
    sec = Security(tls_ca_file=str(cert), tls_client_cert=str(cert), tls_client_key=str(key),
                   tls_scheduler_cert=str(cert), tls_scheduler_key=str(key), tls_worker_cert=str(cert),
                   tls_worker_key=str(key), require_encryption=True)
    import mrsuspension as ms
    from mrsuspension.control.comparison import compare
    car, mr = ms.load_vehicle("passenger-car"), ms.load_damper("spencer1997-passenger-car")
    kw = dict(duration=1.0, seeds=2, controllers=["passive", "skyhook+sfm"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tls://",
                                      host="127.0.0.1", security=sec, dashboard_address=None) as cluster, \
                distributed.Client(cluster, security=sec) as client:
            assert cluster.scheduler_address.startswith("tls://")
            remote = compare(car, mr, "iso-C", scheduler=client, **kw)
    serial = compare(car, mr, "iso-C", **kw)
    assert len(remote.runs) == len(serial.runs) == 4
    for a, b in zip(remote.runs, serial.runs):
        assert a.controller == b.controller and a.seed == b.seed
        assert {k: v for k, v in a.metrics.items() if v == v} == {k: v for k, v in b.metrics.items() if v == v}


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_a_signal_before_the_commands_handlers_ends_it_at_once(sig, code, capsys):
    """The entry records a signal during the command's imports (before
    cli.main's handlers); main then ends with its status, running nothing."""
    from mrsuspension import cli
    assert cli.main(["compare", "--duration", "1"], early=[sig]) == code
    err = capsys.readouterr().err
    assert "mrsuspension compare:" in err and "no file written" in err, err


def test_the_command_is_the_entry_that_catches_signals_first():
    """The installed ``mrsuspension`` runs ``mrsuspension.__main__:run``,
    which puts its handlers in place before importing the command."""
    import tomllib
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        scripts = tomllib.load(fh)["project"]["scripts"]
    assert scripts["mrsuspension"] == "mrsuspension.__main__:run"
    code = ("import signal, sys; import mrsuspension.__main__ as m; "
            "print('mrsuspension.cli' in sys.modules, signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"], out  # importing the entry changes nothing; run() does it


#: Values a user would type for export's flags, good and bad.
EXPORT_TEXT = {
    "--controller": ["skyhook+sfm", "lqr+hsf", "mpc+sfm", "nmpc", "skyhook+ideal", "skyhook", "nope", ""],
    "--vehicle": ["passenger-car", "thesis", "nope", ""],
    "--damper": ["spencer1997-passenger-car", "spencer1997", "passive", "thesis-bingham", "nope"],
    "--passive-damper": ["keep", "replace", "maybe"],
    "--period": ["0.001", "0.002", "0", "-1", "1e9", "1e-12", "nan", "x"],
    "--out": ["c", "deep/er/c", "", "/proc/exported", "taken.txt", "full"],
}


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_export_is_refused_before_work_or_reaches_it(sandbox, data, monkeypatch):
    """export: every flag drawn from good and bad values. An accepted input
    reaches the build (stubbed) with nothing created; a refused one ends
    with exit 2 and one line, leaving the sandbox as it was."""
    from mrsuspension.control import export as export_module

    def stub(*args, **kwargs):
        assert sorted(listing(sandbox)) == ["full", "taken.txt"], listing(sandbox)
        raise _WorkStarted
    monkeypatch.setattr(export_module, "build", stub)
    (sandbox / "taken.txt").write_text("mine")
    (sandbox / "full").mkdir(exist_ok=True)
    (sandbox / "full" / "notes.txt").write_text("mine")
    fields = data.draw(st.lists(st.sampled_from(sorted(EXPORT_TEXT)), max_size=5, unique=True), label="flags")
    values = {k: data.draw(st.sampled_from(EXPORT_TEXT[k]), label=k) for k in fields}
    values.setdefault("--controller", "skyhook+sfm")
    values.setdefault("--out", "c")
    argv = ["export"] + [w for k, v in values.items() for w in (f"{k}={v}",)]
    try:
        with deadline(20, repr(argv)):
            try:
                code, _, err = run_cli(argv)
            except _WorkStarted:
                event("reached the build")
                return
        event(f"status {code}")
        assert code in (2, ("exit", 2)), (argv, code, err)
        assert "Traceback" not in err, (argv, err)
        if code == 2:
            error_line(err, "export")
        assert sorted(listing(sandbox)) == ["full", "taken.txt"], (argv, listing(sandbox))
        assert (sandbox / "taken.txt").read_text() == "mine" and os.listdir(sandbox / "full") == ["notes.txt"]
    finally:
        os.remove(sandbox / "taken.txt")
        (sandbox / "full" / "notes.txt").unlink()
        (sandbox / "full").rmdir()
