"""Bad input is refused before any work, with a message that names it.

The contract (the project's hardening issue): every bad input, given to the
library or to the command line, is refused BEFORE any work (no equilibrium
solve, no integrator, no road sampling), as a ValueError, TypeError,
ParameterError or MemoryError in the library and as exit status 2 with one
line naming the input and the expected form on the command line; never a
Python traceback, never a hang; nothing is written or left half-written.
Numbers may be Python or numpy scalars everywhere.

"Before any work" is checked by making the work itself fail loudly
(``no_work``); "never a hang" by a wall-clock alarm around the call
(``deadline``); the machine's memory is made a fixed 8 GB where a refusal
depends on it (``small_machine``). Property tests (hypothesis) throw values of
every kind at the command line and at ``simulate`` and ``loop``; valid values
that would make long runs are capped in the strategies, since the property is
about refusals, not patience.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import signal
import subprocess
import sys
import warnings
from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import mrsuspension as ms
from mrsuspension.cli import main
from mrsuspension.simulation.stepper import SimulationError
from mrsuspension.simulation.hysteresis import Loop, loop, loops
from mrsuspension.model.parameters import ParameterError
from mrsuspension.roads import check_road_step, sampled
from mrsuspension.model.vehicle import QuarterCarModel

from mrsuspension.simulation import simulator as sim_module

from conftest import MACHINE  # what available_memory says where a test needs a known machine

#: Exceptions a bad argument may raise from the library (SimulationError only
#: for a valid input the solver cannot integrate, e.g. max_steps=1).
REFUSALS = (ValueError, TypeError, ParameterError, MemoryError)


# --- fixtures and helpers -----------------------------------------------------------

class Hang(AssertionError):
    pass


@contextlib.contextmanager
def deadline(seconds: float, what: str):
    """Fail if the block runs longer than ``seconds`` (wall clock).

    The alarm repeats each second while the block runs: an exception raised
    inside a CasADi callback may be turned into a solver failure, and a later
    one lands in Python. Once the block is left the handler raises no more,
    and the cleanup retries until the timer is off, so no alarm outlives it.
    """
    state = {"inside": True, "fired": False}
    message = f"{what}: still running after {seconds} s (a hang; expected a refusal or a quick run)"

    def on_alarm(signum, frame):
        if state["inside"]:
            state["fired"] = True
            raise Hang(message)

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds, 1.0)
    try:
        yield
    except BaseException:
        if state["fired"]:
            pytest.fail(message)
        raise
    finally:
        while True:
            try:
                state["inside"] = False
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, old)
                break
            except Hang:
                continue
    if state["fired"]:
        pytest.fail(message)


def run_cli(argv):
    """``main(argv)`` with its output captured: (status, stdout, stderr).

    SystemExit (argparse) becomes its code; any other exception propagates.
    """
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = ("exit", exc.code)
    return code, out.getvalue(), err.getvalue()


def error_line(err: str, cmd: str) -> str:
    """The one error line of a refusal: besides it only warnings, and no traceback."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning: ")]
    assert len(lines) == 1, f"expected one error line, got {lines!r}"
    assert lines[0].startswith(f"mrsuspension {cmd}: error: "), lines[0]
    return lines[0]


def listing(folder) -> list[str]:
    return sorted(os.listdir(folder))


# --- output paths: refused before the run, all or none -------------------------------------

SIM = ["simulate", "--duration", "0.1", "--no-baseline"]
LOOPS = ["loops", "--cycles", "2", "--command", "0"]


@pytest.mark.parametrize("argv, flag, message", [
    (SIM + ["--json", "no-such-folder/out.json"], "--json", "does not exist"),
    (SIM + ["--signals", "no-such-folder/out.csv"], "--signals", "does not exist"),
    (SIM + ["--plot", "no-such-folder/fig.png"], "--plot", "does not exist"),
    (SIM + ["--plot", "/proc/x.png"], "--plot", "/proc"),
    (SIM + ["--json", "/proc/x.json", "--no-plot"], "--json", "/proc"),
    (SIM + ["--json", "a-folder"], "--json", "folder"),
    (SIM + ["--json", "a-folder", "--overwrite"], "--json", "folder"),
    (SIM + ["--signals", "a-folder.csv", "--overwrite"], "--signals", "folder"),
    (SIM + ["--json", "ok.json", "--plot", "/proc/x.png"], "--plot", "/proc"),
    (SIM + ["--json", "ok.json", "--signals", "no-such-folder/s.csv", "--plot", "ok.png"], "--signals",
     "does not exist"),
    (SIM + ["--plot", ""], "--plot", "path"),
    (SIM + ["--json", ""], "--json", "path"),
    (SIM + ["--signals", ""], "--signals", "path"),
    (SIM + ["--signals", "x.txt"], "--signals", ".csv"),
    (SIM + ["--signals", "x"], "--signals", ".npz"),
    (SIM + ["--plot", "fig.jpeg"], "--plot", ".png"),
    (SIM + ["--json", "same.csv", "--signals", "same.csv"], "--signals", "same file"),
    (SIM + ["--json", "a-folder/../same.npz", "--signals", "same.npz"], "--signals", "same file"),
    (SIM + ["--json", "fig.png", "--plot", "fig.png"], "--plot", "same file"),
    (SIM + ["--json", "existing.json", "--no-plot"], "--json", "exists"),
    (LOOPS + ["--json", "/proc/x.json"], "--json", "/proc"),
    (LOOPS + ["--json", "ok.json", "--plot", "/proc/x.png"], "--plot", "/proc"),
    (LOOPS + ["--json", "a-folder", "--overwrite"], "--json", "folder"),
    (LOOPS + ["--json", ""], "--json", "path"),
    (LOOPS + ["--plot", ""], "--plot", "path"),
    (LOOPS + ["--json", "no-such-folder/l.json"], "--json", "does not exist"),
])
def test_unwritable_outputs_are_refused_before_the_run(in_tmp, no_work, argv, flag, message):
    (in_tmp / "a-folder").mkdir()
    (in_tmp / "a-folder.csv").mkdir()
    (in_tmp / "existing.json").write_text("mine")
    before = listing(in_tmp)
    code, _, err = run_cli(argv)
    assert code == 2, (code, err)
    line = error_line(err, argv[0])
    assert flag in line and message in line, line
    # nothing written, nothing half-written (ok.json, a default figure, temporary files)
    assert listing(in_tmp) == before
    assert (in_tmp / "existing.json").read_text() == "mine"
    assert listing(in_tmp / "a-folder") == []


def test_a_hard_link_to_another_output_is_the_same_file(in_tmp, no_work):
    (in_tmp / "a.json").write_text("mine")
    os.link(in_tmp / "a.json", in_tmp / "b.csv")
    code, _, err = run_cli(SIM + ["--json", "a.json", "--signals", "b.csv", "--overwrite", "--no-plot"])
    assert code == 2
    assert "same file" in error_line(err, "simulate")
    assert (in_tmp / "a.json").read_text() == "mine"
    assert listing(in_tmp) == ["a.json", "b.csv"]


def test_refusals_from_a_real_process_have_no_traceback(in_tmp):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for argv in (["simulate", "--json", "ok.json", "--plot", "/proc/x.png"],
                 ["simulate", "--signals", "x.txt", "--no-plot"],
                 ["simulate", "--atol", "1e-200", "--no-plot"]):
        p = subprocess.run([sys.executable, "-m", "mrsuspension", *argv], capture_output=True, text=True,
                           timeout=120, env=env, cwd=in_tmp, check=False)
        assert p.returncode == 2, (argv, p.stderr)
        error_line(p.stderr, "simulate")
        assert listing(in_tmp) == []


# --- tolerances: loop and loops check them as simulate does --------------------------------

BAD_TOLERANCES = [
    ("rtol", math.nan), ("rtol", -1.0), ("rtol", 0.0), ("rtol", 1e-200), ("rtol", math.inf), ("rtol", 1.0),
    ("rtol", np.float64(math.nan)), ("rtol", "1e-6"), ("rtol", None), ("rtol", True),
    ("atol", 1e-200), ("atol", math.nan), ("atol", -1.0), ("atol", 0.0), ("atol", np.float32(math.nan)),
    ("max_steps", 0), ("max_steps", -5), ("max_steps", 1.5), ("max_steps", math.nan), ("max_steps", True),
]


@pytest.mark.parametrize("name, value", BAD_TOLERANCES, ids=[f"{n}={v!r}" for n, v in BAD_TOLERANCES])
@pytest.mark.parametrize("entry", ["loop", "loops", "simulate"])
def test_solver_settings_are_refused_at_once(spencer, car, no_work, entry, name, value):
    with deadline(10, f"{entry}({name}={value!r})"), pytest.raises(ValueError, match=name):
        if entry == "loop":
            loop(spencer, 0.015, 2.5, 1.0, **{name: value})
        elif entry == "loops":
            loops("spencer1997", 0.015, 2.5, [0.0, 1.0], **{name: value})
        else:
            ms.simulate(car, spencer, "bump", duration=0.1, **{name: value})


def test_a_nan_tolerance_does_not_hang_a_real_loop(spencer):
    # without no_work: were the check missing, IDAS would run (and, with a NaN
    # tolerance, never return)
    with deadline(10, "loop(rtol=nan)"):
        with pytest.raises(ValueError, match="rtol"):
            loop(spencer, rtol=math.nan)
        with pytest.raises(ValueError, match="atol"):
            loops(spencer, commands=[0.0, 1.0], atol=math.nan)


@pytest.mark.parametrize("code, expect", [
    ("from mrsuspension.simulation.hysteresis import loop\n"
     "try:\n"
     "    loop('spencer1997', frequency=5e-324, cycles=2, points_per_cycle=20)\n"
     "except ValueError as exc:\n"
     "    assert 'frequency' in str(exc), exc\n"
     "    print('refused')\n", "refused"),
    ("import sys\n"
     "from mrsuspension.cli import main\n"
     "print('status', main(['loops', '--frequency', '5e-324', '--cycles', '2', '--command', '0', '--no-plot']))\n",
     "status 2"),
], ids=["loop", "cli"])
def test_a_subnormal_frequency_is_refused_not_a_hang(tmp_path, code, expect):
    """frequency=5e-324 is a positive float whose period 1/f overflows: the
    time grid is inf and NaN, and IDAS loops forever inside one call (no
    signal reaches Python: hence a subprocess with a timeout)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=10, env=env,
                           cwd=tmp_path, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("loop(frequency=5e-324) still running after 10 s: a hang; expected a ValueError naming frequency")
    assert p.returncode == 0 and expect in p.stdout, (p.stdout, p.stderr)


# --- messages that name the problem ---------------------------------------------------------

@pytest.mark.parametrize("argv", [["--seed", "-1"], ["--seed=-1"], ["--seed", "1.5"], ["--seed", "x"]])
def test_cli_seed_must_be_a_non_negative_integer(in_tmp, no_work, argv):
    code, _, err = run_cli(["simulate", "--road", "random", "--no-plot", *argv])
    assert code == ("exit", 2)
    last = err.strip().splitlines()[-1]
    assert "--seed" in last and "non-negative integer" in last, err
    assert "Traceback" not in err


@pytest.mark.parametrize("argv, words", [
    (["--dt", "1e-300"], ["dt"]),
    (["--dt", "1e-300", "--duration", "1"], ["dt"]),
    (["--atol", "1e-200"], ["atol", "1e-16"]),
    (["--rtol", "1e-200"], ["rtol", "1e-14"]),
    (["--rtol", "0.5", "--atol", "1"], ["atol", "1)"]),
    (["--dt", "0.003", "--duration", "1"], ["dt", "whole number"]),
    (["--duration", "0.0005"], ["dt", "duration"]),
    (["--damper", "nope"], ["nope"]),
    (["--vehicle", "missing.toml"], ["missing.toml"]),
])
def test_cli_refusals_name_the_input(in_tmp, no_work, argv, words):
    code, _, err = run_cli(["simulate", "--no-plot", *argv])
    assert code == 2, err
    line = error_line(err, "simulate")
    for w in words:
        assert w in line, line


@pytest.mark.parametrize("argv", [["--speed", "nan"], ["--speed", "-3"], ["--dt", "inf"], ["--duration", "1e400"],
                                  ["--rtol", "0"], ["--command", "nan"], ["--command", ""], ["--seed", ""]])
def test_cli_parser_refusals_name_the_flag(in_tmp, no_work, argv):
    code, _, err = run_cli(["simulate", "--no-plot", *argv])
    assert code == ("exit", 2)
    last = err.strip().splitlines()[-1]
    assert argv[0] in last and "expected" in last, err


def test_command_none_is_refused(car, spencer, no_work):
    with pytest.raises(ValueError, match="command must be a number"):
        ms.simulate(car, spencer, "bump", duration=0.1, command=None)


@pytest.mark.parametrize("command", [
    np.array([True, False] * 50 + [True]), [True] * 101, np.bool_(True), True, False,
    lambda t: t > 0.05, lambda t: np.bool_(True)], ids=["bool-array", "bool-list", "np.bool_", "True", "False",
                                                       "callable-bool", "callable-np.bool_"])
def test_boolean_commands_are_refused_not_taken_as_0_1(car, spencer, no_work, command):
    with pytest.raises(ValueError, match="command") as info:
        ms.simulate(car, spencer, "bump", duration=0.1, command=command)
    assert "bool" in str(info.value) or "number" in str(info.value)


def test_boolean_command_array_message_says_booleans(car, spencer, no_work):
    with pytest.raises(ValueError, match="boolean"):
        ms.simulate(car, spencer, "bump", duration=0.1, command=np.array([True, False] * 50 + [True]))


def test_atol_below_double_precision_is_explained(car, spencer, no_work):
    with pytest.raises(ValueError, match=r"atol must be a number in \[1e-16, 1\).*double precision"):
        ms.simulate(car, spencer, "bump", duration=0.1, atol=1e-200)


@pytest.mark.parametrize("entry", ["loop", "loops"])
def test_a_loop_failure_says_when_and_what_to_do(spencer, entry):
    with pytest.raises(SimulationError) as info:
        if entry == "loop":
            loop(spencer, 0.015, 2.5, 1.0, max_steps=3)
        else:
            loops(spencer, 0.015, 2.5, [0.0, 1.0], max_steps=3)
    err = info.value
    assert err.t_failed > 0.0, "the time of the failure, not always 0"
    assert f"t = {err.t_failed:.6g} s" in str(err)
    assert "max_steps" in err.advice and err.advice in str(err)
    assert re.search(r"status (IDA|CV)_[A-Z_]+", str(err))


def test_names_are_accepted_where_objects_are_expected(car, spencer):
    r = ms.simulate(car, spencer, "bump", duration=0.05)
    assert isinstance(r.road, ms.roads.Bump)
    r = ms.simulate(car, "spencer1997", ms.bump(), duration=0.05)
    assert r.model.damper.name == "spencer1997"
    r = ms.simulate(car, "passive", "iso-C", duration=0.05)
    assert r.road.name == "iso-C"
    out = loops("spencer1997", commands=[0.0, 1.0], cycles=2, points_per_cycle=20)
    assert [lp.command for lp in out] == [0.0, 1.0]
    assert loop("passive", cycles=2, points_per_cycle=20).force_max > 0
    # and the same numbers as with the objects
    np.testing.assert_array_equal(loops("spencer1997", cycles=2, points_per_cycle=20)[0].force,
                                  loops(spencer, cycles=2, points_per_cycle=20)[0].force)


@pytest.mark.parametrize("call, message", [
    (lambda car, d: ms.simulate(car, d, "cobbles"), "unknown road 'cobbles'"),
    (lambda car, d: ms.simulate(car, "nope", "bump"), "no damper preset named 'nope'"),
    (lambda car, d: ms.simulate(car, d, 3), "road must be a Road"),
    (lambda car, d: ms.simulate(car, 3, "bump"), "damper must be a Damper"),
    (lambda car, d: loops("nope"), "no damper preset named 'nope'"),
    (lambda car, d: loops(None), "damper must be a Damper"),
    (lambda car, d: loop(3.0), "damper must be a Damper"),
])
def test_bad_names_and_objects_are_named(car, spencer, no_work, call, message):
    with pytest.raises(REFUSALS) as info:
        call(car, spencer)
    assert message in str(info.value)


# --- numpy scalars are numbers ------------------------------------------------------------

def _same(a, b):
    np.testing.assert_array_equal(a["z_b"], b["z_b"])
    np.testing.assert_array_equal(a["damper_force"], b["damper_force"])


@pytest.mark.parametrize("kwargs, plain", [
    (dict(dt=np.float64(1e-3)), dict(dt=1e-3)),
    (dict(dt=np.float32(2 ** -8), duration=0.125), dict(dt=2 ** -8, duration=0.125)),
    (dict(duration=np.float64(0.05)), dict(duration=0.05)),
    (dict(duration=np.float32(0.125)), dict(duration=0.125)),
    (dict(duration=np.int64(1), dt=0.01), dict(duration=1, dt=0.01)),
    (dict(duration=np.int32(1), dt=np.float64(0.01)), dict(duration=1, dt=0.01)),
    (dict(command=np.float64(1.0)), dict(command=1.0)),
    (dict(command=np.float32(1.5)), dict(command=1.5)),
    (dict(command=np.int64(2)), dict(command=2)),
    (dict(command=np.uint8(1)), dict(command=1)),
    (dict(command=np.full(51, 1.5, dtype=np.float32)), dict(command=1.5)),
    (dict(command=np.ones(51, dtype=np.int32)), dict(command=1.0)),
    (dict(command=lambda t: np.float32(1.5)), dict(command=1.5)),
    (dict(rtol=np.float64(1e-6), atol=np.float64(1e-9)), dict(rtol=1e-6, atol=1e-9)),
    (dict(rtol=np.float32(0.5) ** 20, atol=np.float32(0.5) ** 30), dict(rtol=0.5 ** 20, atol=0.5 ** 30)),
    (dict(max_steps=np.int64(100_000)), dict(max_steps=100_000)),
    (dict(max_steps=np.int32(100_000)), dict(max_steps=100_000)),
    (dict(max_steps=np.uint32(100_000)), dict(max_steps=100_000)),
    (dict(parameters={"eta": np.float64(150.0), "c0a": np.int64(2000), "m_b": np.float32(380.0)}),
     dict(parameters={"eta": 150.0, "c0a": 2000, "m_b": 380.0})),
    (dict(initial={"v_b": np.float32(0.25), "z_w": np.int64(0)}), dict(initial={"v_b": 0.25, "z_w": 0})),
])
def test_numpy_scalars_are_numbers_in_simulate(car, spencer, kwargs, plain):
    base = dict(duration=0.05, command=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # Wk needs dt < 5 ms
        got = ms.simulate(car, spencer, "bump", **{**base, **kwargs})
        ref = ms.simulate(car, spencer, "bump", **{**base, **plain})
    _same(got, ref)


@pytest.mark.parametrize("dt, duration", [(np.float32(1e-3), 0.05), (np.float32(0.008), 0.08),
                                          (np.float32(0.01), 0.3), (np.float32(0.002), 0.5)])
def test_float32_dt_is_taken_at_float32_precision(car, spencer, dt, duration):
    """A float32 dt means the decimal the user wrote: 0.008 in float32 is
    0.00800000038, and 10 such steps must still make 0.08 s."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = ms.simulate(car, spencer, "bump", duration=duration, dt=dt)
    assert r.t.size == round(duration / float(dt)) + 1


@pytest.mark.parametrize("kwargs, plain", [
    (dict(amplitude=np.float64(0.015)), dict(amplitude=0.015)),
    (dict(amplitude=np.float32(0.0625)), dict(amplitude=0.0625)),
    (dict(frequency=np.int64(2)), dict(frequency=2.0)),
    (dict(frequency=np.float32(2.5)), dict(frequency=2.5)),
    (dict(command=np.float64(1.0)), dict(command=1.0)),
    (dict(command=np.int64(1)), dict(command=1.0)),
    (dict(cycles=np.int64(3)), dict(cycles=3)),
    (dict(cycles=np.uint8(2)), dict(cycles=2)),
    (dict(points_per_cycle=np.int32(40)), dict(points_per_cycle=40)),
    (dict(rtol=np.float64(1e-6), atol=np.float64(1e-9)), dict(rtol=1e-6, atol=1e-9)),
    (dict(rtol=np.float32(0.5) ** 20), dict(rtol=0.5 ** 20)),
    (dict(max_steps=np.int64(100_000)), dict(max_steps=100_000)),
])
def test_numpy_scalars_are_numbers_in_loop(spencer, kwargs, plain):
    base = dict(amplitude=0.015, frequency=2.5, command=0.5, cycles=2, points_per_cycle=50)
    got = loop(spencer, **{**base, **kwargs})
    ref = loop(spencer, **{**base, **plain})
    np.testing.assert_array_equal(got.force, ref.force)


@pytest.mark.parametrize("commands", [np.array([0, 1]), np.array([0.0, 1.0], dtype=np.float32),
                                      [np.float32(0), np.int64(1)], (np.uint8(0), np.float64(1))],
                         ids=["int-array", "float32-array", "list-of-scalars", "tuple-of-scalars"])
def test_numpy_commands_in_loops(spencer, commands):
    out = loops(spencer, 0.015, 2.5, commands, cycles=2, points_per_cycle=20)
    ref = loops(spencer, 0.015, 2.5, [0.0, 1.0], cycles=2, points_per_cycle=20)
    assert [lp.command for lp in out] == [0.0, 1.0]
    np.testing.assert_array_equal(out[1].force, ref[1].force)


def test_numpy_scalars_are_numbers_in_roads(car, spencer):
    ref = ms.iso8608("C", speed=20.0, seed=3)
    for got in (ms.iso8608("C", speed=np.float32(20.0), seed=np.int64(3)),
                ms.iso8608("C", speed=np.int64(20), seed=np.uint16(3)),
                ms.road("iso-C", speed=np.float64(20.0), seed=np.int32(3))):
        np.testing.assert_array_equal(got.amplitudes, ref.amplitudes)
        np.testing.assert_allclose(got(np.linspace(0, 1, 11))[0], ref(np.linspace(0, 1, 11))[0], rtol=1e-12)
    for seed in (np.int64(5), np.uint8(5), np.int16(5)):
        np.testing.assert_array_equal(ms.random_road(seed=seed)(np.linspace(0, 1, 11))[0],
                                      ms.random_road(seed=5)(np.linspace(0, 1, 11))[0])
        np.testing.assert_array_equal(ms.road("random", seed=seed)(np.linspace(0, 1, 11))[0],
                                      ms.road("random", seed=5)(np.linspace(0, 1, 11))[0])
    r = ms.simulate(car, spencer, ms.iso8608("C", speed=np.float32(20.0), seed=np.int64(3)), duration=0.05,
                    road_step=np.float64(2e-4))
    ref_r = ms.simulate(car, spencer, ref, duration=0.05, road_step=2e-4)
    _same(r, ref_r)


# --- road_step ----------------------------------------------------------------------------

@pytest.mark.parametrize("road", ["iso-C", "iso-A", "iso-H"])
def test_a_too_coarse_road_step_is_refused(car, spencer, no_work, road):
    with pytest.raises(ValueError, match=r"road_step = 10 s is too coarse.*Use road_step <="):
        ms.simulate(car, spencer, road, duration=1.0, road_step=10.0)


def test_a_too_coarse_road_step_is_refused_by_the_road_functions():
    road = ms.iso8608("C")
    with pytest.raises(ValueError, match="too coarse"):
        check_road_step(road, 10.0)
    with pytest.raises(ValueError, match="too coarse"):
        sampled(road, 10.0)


@pytest.mark.parametrize("road_step", [0.0, -1e-3, math.nan, math.inf, "fine", [1e-3], True],
                         ids=repr)
def test_road_step_must_be_a_positive_number(car, spencer, no_work, road_step):
    with pytest.raises(ValueError, match="road_step"):
        ms.simulate(car, spencer, "iso-C", duration=0.1, road_step=road_step)


def test_a_very_fine_road_step_does_not_hang(car, spencer):
    """road_step=1e-9 s over 0.05 s is 5e7 road samples: refuse it (naming
    road_step), or run it quickly; not minutes of sampling."""
    with deadline(10, "simulate(iso-C, duration=0.05, road_step=1e-9)"):
        try:
            ms.simulate(car, spencer, "iso-C", duration=0.05, road_step=1e-9)
        except (ValueError, MemoryError) as exc:
            assert "road_step" in str(exc)


# --- memory and run size ------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [dict(duration=1e7), dict(duration=1e7, signals=False), dict(dt=1e-9),
                                    dict(dt=1e-9, signals=False), dict(duration=2e5, dt=1e-4)],
                         ids=repr)
def test_too_large_runs_are_refused_before_any_work(car, spencer, no_work, small_machine, kwargs):
    with pytest.raises(MemoryError) as info:
        ms.simulate(car, spencer, "bump", **kwargs)
    msg = str(info.value)
    assert "GB" in msg and "8 GB available" in msg, msg  # the estimate, against the machine
    assert "dt" in msg and "duration" in msg, msg  # what to change


def test_a_too_large_t_grid_is_refused_before_it_is_used(car, spencer, no_work, monkeypatch):
    monkeypatch.setattr(sim_module, "available_memory", lambda: 1e6)
    with pytest.raises(MemoryError, match="GB"):
        ms.simulate(car, spencer, "bump", t=np.linspace(0, 1, 10_001))


def test_an_iso_road_at_an_absurd_speed_is_refused(car, spencer, no_work, small_machine):
    with pytest.raises((ValueError, MemoryError)) as info:
        ms.simulate(car, spencer, ms.iso8608("C", speed=1e6))
    msg = str(info.value)
    assert "speed" in msg and re.search(r"\d(\.\d+)?e\+\d\d", msg), msg


def test_an_iso_road_at_an_absurd_speed_does_not_hang_over_a_short_run(car, spencer):
    """1 s at 1e6 m/s is 2.8e7 solver steps: refuse it (naming the speed or
    the duration) or finish quickly."""
    with deadline(10, "simulate(iso8608('C', speed=1e6), duration=1.0)"):
        try:
            ms.simulate(car, spencer, ms.iso8608("C", speed=1e6), duration=1.0)
        except (ValueError, MemoryError) as exc:
            assert "speed" in str(exc) or "duration" in str(exc)


@pytest.mark.parametrize("argv, words", [
    (["--duration", "1e7"], ["GB", "--dt", "--duration"]),
    (["--duration", "1e7", "--json", "out.json"], ["GB", "--dt", "--duration"]),
    (["--dt", "1e-9"], ["GB", "--dt", "--duration"]),
    (["--dt", "1e-9", "--signals", "s.csv"], ["GB", "--dt", "--duration"]),
    (["--road", "iso-C", "--speed", "1e6"], ["--speed"]),
    (["--road", "iso-H", "--speed", "1e6", "--json", "out.json"], ["--speed"]),
])
def test_cli_refuses_too_large_runs_before_any_work(in_tmp, no_work, small_machine, argv, words):
    code, _, err = run_cli(["simulate", *argv])
    assert code == 2, err
    line = error_line(err, "simulate")
    for w in words:
        assert w in line, line
    assert listing(in_tmp) == []


# --- exceptions that are not refusals -----------------------------------------------------

@pytest.mark.parametrize("name, value", [
    ("dt", 10 ** 400), ("duration", 10 ** 400), ("command", 10 ** 400), ("rtol", 10 ** 400),
    ("atol", -(10 ** 400))], ids=lambda v: v if isinstance(v, str) else "huge-int")
def test_huge_python_ints_are_refused_as_bad_values(car, spencer, no_work, name, value):
    """10**400 is a Python number too large for a float: a ValueError naming
    the argument, not an OverflowError."""
    with pytest.raises(ValueError, match=name):
        ms.simulate(car, spencer, "bump", **{"duration": 0.1, name: value})


@pytest.mark.parametrize("name", ["amplitude", "frequency", "command"])
def test_huge_python_ints_are_refused_by_loop(spencer, no_work, name):
    with pytest.raises(ValueError, match=name):
        loop(spencer, **{name: 10 ** 400})


def test_huge_int_duration_and_dt_behave_as_the_floats(car, spencer):
    """duration=10**300, dt=10**299 are ten steps, as 1e300 and 1e299 are: the
    same outcome (a result, a refusal or a solver failure), not an OverflowError."""
    outcomes = []
    for kw in (dict(duration=1e300, dt=1e299), dict(duration=10 ** 300, dt=10 ** 299)):
        try:
            ms.simulate(car, spencer, "bump", **kw)
            outcomes.append("result")
        except (*REFUSALS, SimulationError) as exc:
            outcomes.append(type(exc).__name__)
    assert outcomes[1] == outcomes[0]


@pytest.mark.parametrize("entry", ["simulate", "loop"])
def test_a_huge_max_steps_is_taken_or_refused(car, spencer, entry):
    """max_steps=10**400 is a positive integer: run (it is no limit), or refuse
    it naming max_steps; not a CasADi NotImplementedError after the work began."""
    try:
        if entry == "simulate":
            ms.simulate(car, spencer, "bump", duration=0.05, max_steps=10 ** 400)
        else:
            loop(spencer, cycles=2, points_per_cycle=20, max_steps=10 ** 400)
    except ValueError as exc:
        assert "max_steps" in str(exc)


@pytest.mark.parametrize("solver", [np.array(["idas"]), ["idas"], ("idas",), b"idas"], ids=repr)
def test_a_solver_that_is_not_a_name_is_refused(car, spencer, no_work, solver):
    with pytest.raises(ValueError, match="solver"):
        ms.simulate(car, spencer, "bump", duration=0.1, solver=solver)


# --- property: the command line never lets an exception through ------------------------------

NASTY = ["", " ", "nan", "NaN", "-nan", "inf", "-inf", "+inf", "Infinity", "1e-400", "1e400", "-1e400", "0", "-0",
         "0.0", "-1", "-1e-3", "-100", "1e308", "1.8e308", "5e-324", "1e-320", "abc", "1,5", "1_000", "0x10", "1e",
         "e1", ".", "-", "--", " 1 ", "1 2", "\u0661", "\uff12", "\u00bd", "\u00b2", "\u22121", "\uff11e\uff13",
         "\u00a01", "\U0001f4a5", "None", "True", "[1]", "{}", "0.001", "1e-3", "2.5", "1e9", "1e20", "-1e20", "12",
         "1e-9", "1e-12", "3", "9" * 400, "1" * 5000, "0.05", "2", "-2.5", "1e-16", "0.99", "1e-14", "\x00", "\n"]


#: Values a user would type, good and borderline, so that examples get past the parser.
GOOD = {
    "--dt": ["0.001", "1e-3", "0.0005", "0.002", "0.01", "0.025", "1e-4", "0.05", "0.003"],
    "--duration": ["0.05", "0.1", "0.02", "0.2", "1e7", "1e-4", "0.0015"],
    "--speed": ["20", "1", "1e-3", "100", "1e6", "1e9", "0.5"],
    "--command": ["0", "1.5", "2.25", "12", "-1", "1e3", "0.5"],
    "--rtol": ["1e-6", "1e-3", "1e-14", "0.5", "1e-15", "1", "1e-200"],
    "--atol": ["1e-9", "1e-6", "1e-16", "1e-17", "0.5", "1e-200"],
    "--seed": ["0", "1", "42", "4294967296", "9" * 30],
    "--amplitude": ["0.015", "0.001", "1", "1e-6", "0.1"],
    "--frequency": ["2.5", "1", "10", "100", "1e-3", "1e4"],
    "--cycles": ["2", "3", "5", "1", "0", "25001", "10000000"],
}


def _texts(flag=None):
    anything = st.one_of(st.sampled_from(NASTY), st.text(max_size=6), st.floats().map(repr),
                         st.floats(1e-6, 1e3).map(lambda x: f"{x:.3g}"), st.integers(-10 ** 30, 10 ** 30).map(str))
    return anything if flag is None else st.one_of(st.sampled_from(GOOD[flag]), anything)


#: Mostly no junk flag: most examples should reach the library.
_junk = st.one_of(st.just([]), st.just([]), st.just([]),
                  st.lists(st.tuples(st.integers(0, 20), st.sampled_from([
                      "--bogus", "--bogus=1", "-x", "extra", "--", "-", "---", "--=", "--\u0394", "--no-p",
                      "--overw", "--dur", "--no-b", "-1", "nan"])), min_size=1, max_size=2))


def _float(text):
    try:
        v = float(text)
    except (ValueError, TypeError):
        return None
    return v if math.isfinite(v) else None


def _int(text):
    try:
        return int(text)
    except (ValueError, TypeError):
        return None


def _positive(text):
    v = _float(text)
    return v if v is not None and v > 0 else None


SIM_FIELDS = ["--dt", "--duration", "--speed", "--command", "--rtol", "--atol", "--seed"]
ROADS = ["bump", "step", "flat", "random", "iso-A", "iso-C", "iso-H", "cobbles", ""]


def _bounded_simulate(values: dict) -> dict:
    """Cap what argparse would accept and would make a long run."""
    v = dict(values)
    v.setdefault("--duration", "0.05")
    dur, dt = _positive(v["--duration"]), _positive(v.get("--dt", "0.001"))
    if dur is not None and dt is not None and dur / dt < 5e8:  # above: refused (memory, 8 GB)
        if dur > 0.2:
            v["--duration"], dur = "0.05", 0.05
        if 2e5 < dur / dt:
            v["--dt"], dt = "0.001", 1e-3
    speed = _positive(v.get("--speed", "20"))
    if v.get("--road", "").startswith("iso") and speed is not None and dur is not None:
        steps, knots = 28.3 * speed * dur, 113.0 * speed * dur
        if steps > 3e4 and knots <= 2e8:  # above: refused
            v["--speed"] = "20"
    command = _float(v.get("--command", "0"))
    if command is not None and command < -100:  # stiff: IDAS grinds to max_steps
        v["--command"] = "-1"
    return v


def _argv(cmd, values, junk, joined, order):
    argv = [cmd]
    for k in order:
        val = values[k]
        if isinstance(val, list):
            argv += [k, *val]
        elif joined:
            argv.append(f"{k}={val}")
        else:
            argv += [k, val]
    for pos, j in junk:
        argv.insert(1 + pos % len(argv), j)
    return argv


def _no_help(text: str) -> str:
    # '-h' after a value of nargs='+' is argparse's help (exit 0): not an input error
    return "x" + text if re.match(r"^-+h", text) else text


@pytest.fixture(scope="module")
def cli_sandbox(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli-properties")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        mp.setenv("MPLBACKEND", "Agg")
        mp.setattr(sim_module, "available_memory", lambda: MACHINE)
        yield folder


def _check_cli_outcome(argv, cmd, folder):
    with deadline(10, f"main({argv!r})"):
        code, _, err = run_cli(argv)
    event(f"status {code}")
    assert code in (0, 1, 2, ("exit", 2)), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        error_line(err, cmd)
    elif code == 1:
        assert err.startswith(f"mrsuspension {cmd}: error: "), (argv, err)
    assert listing(folder) == [], (argv, listing(folder))  # --no-plot and no outputs: nothing written


@settings(max_examples=60, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_simulate_never_lets_an_exception_through(cli_sandbox, data):
    fields = data.draw(st.lists(st.sampled_from(SIM_FIELDS + ["--road"]), min_size=1, max_size=4, unique=True))
    values = {k: _no_help(data.draw(st.sampled_from(ROADS) if k == "--road" else _texts(k), label=k))
              for k in fields}
    values = _bounded_simulate(values)
    order = data.draw(st.permutations(list(values)))
    junk = data.draw(_junk)
    argv = _argv("simulate", values, junk, data.draw(st.booleans()), order)
    argv += ["--no-plot", "--no-baseline"]
    _check_cli_outcome(argv, "simulate", cli_sandbox)


LOOP_FIELDS = ["--amplitude", "--frequency", "--cycles", "--command"]


@settings(max_examples=60, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_cli_loops_never_lets_an_exception_through(cli_sandbox, data):
    fields = data.draw(st.lists(st.sampled_from(LOOP_FIELDS), min_size=1, max_size=4, unique=True))
    values = {}
    for k in fields:
        if k == "--command":
            values[k] = [_no_help(t) for t in data.draw(st.lists(_texts(k), min_size=1, max_size=3), label=k)]
        else:
            values[k] = _no_help(data.draw(_texts(k), label=k))
    cycles = _int(values.get("--cycles", "2"))
    if cycles is not None and 5 < cycles <= 30_000:  # above 25000: refused (1e7 samples)
        values["--cycles"] = "2"
    values.setdefault("--cycles", "2")
    values.setdefault("--command", ["0"])
    joined = data.draw(st.booleans())
    if joined and len(values["--command"]) == 1:
        values["--command"] = values["--command"][0]
    order = data.draw(st.permutations(list(values)))
    junk = data.draw(_junk)
    argv = _argv("loops", values, junk, joined, order) + ["--no-plot"]
    _check_cli_outcome(argv, "loops", cli_sandbox)


# --- property: simulate and loop refuse with a message, nothing else -------------------------

WEIRD = [None, True, False, np.bool_(True), np.bool_(False), "", "abc", "0.01", "auto", [], [0.01], [1e-3, 2e-3], {},
         {"x": 1}, (1e-3,), set(), b"1", math.nan, math.inf, -math.inf, np.float64(math.nan), np.float32(-math.inf),
         -1, -1e-3, 0, 0.0, -0.0, 5e-324, 1e-300, 1e300, 10 ** 400, -(10 ** 400), np.int64(-5), np.uint8(0),
         np.array([1e-3, 2e-3]), np.array(math.nan), Decimal("0.001"), 1j, np.datetime64("2020-01-01"),
         object()]

SIM_VALUES = {
    "dt": [1e-3, np.float64(1e-3), 5e-3, 0.01, 0.025, Fraction(1, 1000), np.float32(2 ** -8), np.int64(1), 0.05],
    "duration": [0.05, np.float64(0.02), Fraction(1, 20), 0.1, np.float32(0.0625), 1e7, 1e14, 1e20],
    "command": [0.0, 1.0, np.float32(1.5), np.int64(2), Fraction(1, 2), 12.0, -1.0, 1e300, np.array(1.0),
                np.zeros(3), np.array([True, False]), np.array(["1"]), np.full(51, 1.0), np.full(51, 1, np.int16),
                np.full(51, np.nan)],
    "rtol": [1e-6, 1e-3, np.float32(1e-4), np.float64(1e-8), 1e-14, 0.5, 1.0, 1e-15, Fraction(1, 10 ** 6)],
    "atol": [1e-9, 1e-6, np.float32(1e-8), 1e-16, 1e-17, 0.5, 1.0, Fraction(1, 10 ** 9)],
    "max_steps": [200_000, np.int64(50_000), np.uint32(100_000), 10, 1, 2 ** 70, 1.5, 1e5, np.float64(1e5)],
    "road_step": ["auto", None, 1e-4, np.float64(2e-4), Fraction(1, 5000), 10.0, 1e-3, "AUTO", "none",
                  np.str_("auto")],
    "solver": ["idas", "cvodes", "IDAS", "lsoda", " idas", np.str_("idas"), np.array(["idas"]), ["idas"]],
    "signals": [True, False, np.bool_(False), 1, 0, "yes", np.array([True])],
}


def _kwargs(values: dict):
    return st.fixed_dictionaries({}, optional={
        k: st.one_of(st.sampled_from(v), st.sampled_from(WEIRD)) for k, v in values.items()})


@pytest.fixture(scope="module")
def simulate_targets(car, spencer, passive):
    return [
        lambda **kw: ms.simulate(car, spencer, "bump", **kw),
        lambda **kw: ms.simulate(car, "passive", "iso-C", **kw),
        lambda **kw: ms.simulate(QuarterCarModel(car, passive, ms.bump()), **kw),
    ]


def _check_library_outcome(call, kwargs, allowed):
    with deadline(10, f"{kwargs!r}"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = call(**kwargs)
            event("result")
            return result
        except SimulationError as exc:  # a valid input the solver cannot integrate
            event("SimulationError")
            assert re.search(r"status (IDA|CV)_[A-Z_]+", str(exc)), str(exc)
        except allowed as exc:
            event(type(exc).__name__)
            assert str(exc).strip(), f"{type(exc).__name__} without a message for {kwargs!r}"


@settings(max_examples=60, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(which=st.integers(0, 2), kwargs=_kwargs(SIM_VALUES))
def test_property_simulate_refuses_with_a_message(simulate_targets, which, kwargs):
    kwargs.setdefault("duration", 0.05)  # not the 5 s default in most examples
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sim_module, "available_memory", lambda: MACHINE)
        result = _check_library_outcome(simulate_targets[which], kwargs, REFUSALS)
    if result is not None:
        assert isinstance(result, ms.SimulationResult)


LOOP_VALUES = {
    "amplitude": [0.015, np.float32(0.01), Fraction(1, 100), 1e-6, 1.0, np.int64(1)],
    "frequency": [2.5, np.int64(2), np.float32(1.5), Fraction(5, 2), 1e3, 1e-3],
    "command": [0.0, 1.0, np.float32(2.0), np.int64(1), 12.0, -5.0, Fraction(1, 2), 1e300],
    "cycles": [2, 3, np.int64(2), np.uint8(2), 1, 10 ** 9, 2.0],
    "points_per_cycle": [50, 8, np.int32(20), 7, 10 ** 8, 100.0],
    "rtol": SIM_VALUES["rtol"],
    "atol": SIM_VALUES["atol"],
    "max_steps": SIM_VALUES["max_steps"],
}


@settings(max_examples=50, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(damper=st.sampled_from(["spencer1997", "passive", "thesis-bingham"]), kwargs=_kwargs(LOOP_VALUES))
def test_property_loop_refuses_with_a_message(damper, kwargs):
    result = _check_library_outcome(lambda **kw: loop(damper, **kw), kwargs, REFUSALS)
    if result is not None:
        assert isinstance(result, Loop)
