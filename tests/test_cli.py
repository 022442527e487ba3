import io
import json
import os
import re

import pytest

from mrsuspension.cli import main

CONTRACT_METRICS = {"body_displacement_peak", "body_velocity_peak", "body_acceleration_peak",
                    "body_acceleration_rms", "body_acceleration_wk_rms", "suspension_travel_peak",
                    "suspension_travel_rms", "tyre_load_rms_ratio", "settling_time", "overshoot",
                    "steady_state_error"}


def test_simulate_defaults_print_table_and_write_a_figure(in_tmp, capsys):
    assert main(["simulate", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    for name in CONTRACT_METRICS:
        assert name in out
    assert "passive" in out  # the baseline column
    assert (in_tmp / "simulate.png").stat().st_size > 10_000
    # a second default run picks a new name instead of overwriting
    assert main(["simulate", "--duration", "1", "--no-baseline"]) == 0
    assert (in_tmp / "simulate-1.png").is_file()


def test_simulate_json_contract(in_tmp):
    assert main(["simulate", "--damper", "passive", "--road", "step", "--duration", "3",
                 "--json", "out.json", "--no-plot"]) == 0
    data = json.loads((in_tmp / "out.json").read_text())
    assert {"metrics", "t", "signals"} <= set(data)
    assert CONTRACT_METRICS <= set(data["metrics"])
    n = len(data["t"])
    assert n == 3001
    for name in ("z_b", "z_w", "damper_force", "body_acceleration", "suspension_deflection", "tyre_force"):
        assert len(data["signals"][name]) == n
    # a step of 0.05 m: the body ends near the road
    assert abs(data["signals"]["z_b"][-1] - 0.05) < 2e-3


def test_existing_file_is_not_overwritten(in_tmp, capsys):
    target = in_tmp / "out.json"
    target.write_text("mine")
    assert main(["simulate", "--json", "out.json", "--no-plot", "--duration", "1"]) == 2
    assert "exists" in capsys.readouterr().err
    assert target.read_text() == "mine"
    assert main(["simulate", "--json", "out.json", "--no-plot", "--duration", "1", "--overwrite",
                 "--no-baseline"]) == 0
    assert json.loads(target.read_text())["metrics"]
    assert not [f for f in os.listdir(in_tmp) if f.endswith(".tmp")]


def test_loops_json_contract(in_tmp):
    assert main(["loops", "--damper", "spencer1997", "--amplitude", "0.015", "--frequency", "2.5",
                 "--command", "0", "2", "--json", "loops.json", "--no-plot"]) == 0
    data = json.loads((in_tmp / "loops.json").read_text())
    assert [lp["command"] for lp in data["loops"]] == [0.0, 2.0]
    from mrsuspension import load_damper
    from mrsuspension.simulation.hysteresis import loop
    for lp in data["loops"]:
        assert {"command", "force_max", "force_min", "t", "x", "v", "force"} <= set(lp)
        # the CLI is a thin shell: the same numbers as the library call
        ref = loop(load_damper("spencer1997"), 0.015, 2.5, lp["command"])
        assert lp["force_max"] == pytest.approx(ref.force_max, rel=1e-12)
        assert lp["force"] == pytest.approx(ref.force.tolist(), rel=1e-12, abs=1e-9)
    assert data["loops"][1]["force_max"] > data["loops"][0]["force_max"]


def test_out_of_range_command_warns(in_tmp, capsys):
    assert main(["loops", "--command", "12", "--no-plot", "--cycles", "2"]) == 0
    assert "warning: command 12 V: damper 'spencer1997' was identified for voltage 0-2.25 V" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--damper", "nope"], "no damper preset named 'nope'"),
    (["simulate", "--vehicle", "missing.toml"], "does not exist"),
    (["loops", "--cycles", "1"], "--cycles must be an integer >= 2"),
])
def test_bad_input_errors(in_tmp, capsys, argv, message):
    assert main(argv + ["--no-plot"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["simulate", "--speed", "-3"], ["simulate", "--road", "cobbles"],
                                  ["loops", "--amplitude", "abc"], ["simulate", "--duration", "0"]])
def test_bad_flags_rejected_by_parser(in_tmp, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_presets_lists_the_named_presets(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    for name in ("thesis", "spencer1997", "thesis-bingham", "passive"):
        assert name in out


def test_plot_format_follows_the_suffix(in_tmp):
    assert main(["loops", "--cycles", "2", "--command", "0", "--plot", "fig.pdf"]) == 0
    assert (in_tmp / "fig.pdf").read_bytes()[:5] == b"%PDF-"
    assert main(["loops", "--cycles", "2", "--command", "0", "--plot", "fig.svg"]) == 0
    assert b"<svg" in (in_tmp / "fig.svg").read_bytes()[:2000]


@pytest.mark.parametrize("argv, message", [
    (["--plot", "fig.jpeg"], "the figure format comes from the suffix"),
    (["--plot", "same.png", "--json", "same.png"], "name the same file"),
])
def test_bad_output_paths_rejected_before_work(in_tmp, capsys, argv, message):
    assert main(["loops", "--cycles", "2"] + argv) == 2
    assert message in capsys.readouterr().err
    assert not list(in_tmp.iterdir())


def test_python_dash_m_runs_the_same_cli():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "mrsuspension", "presets"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "spencer1997" in out.stdout


# --- interruption, warnings, solver failures ------------------------------------------------

@pytest.mark.parametrize("which, status, said", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_ctrl_c_or_sigterm_exits_with_one_line_and_no_file(tmp_path, which, status, said):
    import signal
    import subprocess
    import sys
    import time
    env = {**os.environ, "MPLBACKEND": "Agg"}
    p = subprocess.Popen([sys.executable, "-m", "mrsuspension", "simulate", "--road", "iso-C", "--duration", "400",
                          "--json", str(tmp_path / "big.json")],
                         cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(4)  # imports done, the run under way (400 s of ISO road take far longer than 4 s)
        assert p.poll() is None, p.communicate()
        p.send_signal(getattr(signal, which))
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    lines = err.strip().splitlines()
    assert p.returncode == status, err
    assert len(lines) == 1 and said in lines[0], err
    assert "Traceback" not in err
    # neither the JSON nor the default figure, and no temporary file
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv", [["simulate", "--road", "iso-C", "--duration", "3", "--json", "out.json"],
                                  ["loops", "--cycles", "2", "--json", "out.json"]])
def test_an_interrupt_swallowed_inside_the_solver_still_stops_the_run(in_tmp, capsys, monkeypatch, argv):
    """CasADi runs Python's signal handler inside the solver; if the
    KeyboardInterrupt it raises is lost there, the signal recorded by the
    handler stops the run anyway, before any file is written."""
    import signal

    from mrsuspension import interrupt
    from mrsuspension.simulation.stepper import Kernel
    calls = {"n": 0}
    real = Kernel.integrate

    def swallowed(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            interrupt.SIGNALLED["signal"] = signal.SIGINT  # the handler ran; its exception did not arrive
        return real(self, *a, **kw)
    monkeypatch.setattr(Kernel, "integrate", swallowed)
    assert main(argv + ["--no-plot"]) == 130
    assert "interrupted; no file written" in capsys.readouterr().err
    assert os.listdir(in_tmp) == []
    # the command spent the signal: the same process's next run is not stopped by it (a test
    # runner's worker once took it into an unrelated tuning test as a KeyboardInterrupt)
    assert interrupt.SIGNALLED["signal"] is None
    interrupt.check()


def test_wk_warning_is_shown_once_naming_both_runs(in_tmp, capsys):
    assert main(["simulate", "--dt", "0.01", "--duration", "1", "--no-plot"]) == 0
    err = capsys.readouterr().err
    wk = [ln for ln in err.splitlines() if "body_acceleration_wk_rms" in ln]
    assert len(wk) == 1, err
    assert wk[0].startswith("warning: ")
    assert "'spencer1997'" in wk[0] and "'passive'" in wk[0], wk[0]
    assert all(ln.startswith("warning: ") for ln in err.splitlines() if ln.strip()), err
    # in the command's words: its flag --dt, not the library's argument or function
    import re
    assert "got --dt 0.01 s" in wk[0] and "smaller --dt" in wk[0], wk[0]
    assert not re.search(r"(?<!-)\bdt\b", wk[0]) and "simulate with" not in wk[0], wk[0]


def test_the_wk_filters_library_message_names_only_its_argument():
    from mrsuspension.simulation.metrics import wk_sos
    with pytest.raises(ValueError) as info:
        wk_sos(0.01)
    assert "dt = 0.01 s" in str(info.value) and "simulate" not in str(info.value), str(info.value)


@pytest.mark.parametrize("argv", [["simulate", "--duration", "1", "--json", "out.json"],
                                  ["loops", "--cycles", "2", "--json", "out.json"]])
def test_a_solver_failure_exits_1_with_its_status(in_tmp, capsys, monkeypatch, argv):
    from mrsuspension.simulation.stepper import Kernel, SimulationError

    def fail(self, *args, **kwargs):
        raise SimulationError("IDA_TOO_MUCH_WORK", 0.25, "the solver hit max_steps: raise max_steps")
    monkeypatch.setattr(Kernel, "integrate", fail)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    first = err.splitlines()[0]
    assert first.startswith(f"mrsuspension {argv[0]}: error: ")
    assert "IDA_TOO_MUCH_WORK" in first and "t = 0.25 s" in first and "max_steps" in first, first
    assert os.listdir(in_tmp) == []


def test_a_real_solver_failure_from_a_preset_exits_1(in_tmp, capsys):
    import re

    from mrsuspension.model.presets import models_dir
    # a wheel of a microgram: stiff beyond what IDAS can step at rtol 1e-6
    text = (models_dir() / "vehicles" / "thesis.toml").read_text()
    (in_tmp / "feather.toml").write_text(re.sub(r"m_w = \{ value = [0-9.]+", "m_w = { value = 1e-9", text))
    assert main(["simulate", "--vehicle", "feather.toml", "--duration", "0.5", "--json", "out.json"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert re.search(r"^mrsuspension simulate: error: integration failed at t = \S+ s with status (IDA|CV)_[A-Z_]+",
                     err), err
    assert sorted(os.listdir(in_tmp)) == ["feather.toml"]


def test_negative_numbers_with_an_exponent_are_values(in_tmp, capsys):
    # argparse's own test for a negative number knows no exponent: '-2e-1' would be a flag
    assert main(["loops", "--command", "-2e-1", "1", "--cycles", "2", "--no-plot"]) == 0
    out = capsys.readouterr()
    assert "-0.2" in out.out and "extrapolation" in out.err
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--command", "-inf", "--no-plot"])
    assert exc.value.code == 2 and "expected a finite number" in capsys.readouterr().err


def test_a_solver_failure_names_only_the_commands_own_flags(monkeypatch, capsys):
    """The integrator's advice speaks the library's names (max_steps,
    rtol/atol): compare, which has none of them as flags, says they are
    library arguments; simulate names its --rtol and --atol as flags. The
    failure is the library's own, a run with too few steps allowed."""
    import mrsuspension as ms
    import mrsuspension.control.comparison
    from mrsuspension.cli import main
    from mrsuspension.simulation import simulator as sim_module
    from mrsuspension.simulation.stepper import SimulationError
    with pytest.raises(SimulationError) as caught:
        ms.simulate("thesis", "spencer1997", "bump", duration=0.05, max_steps=1)
    failure = caught.value
    assert failure.status.endswith("TOO_MUCH_WORK") and "max_steps" in failure.advice and "rtol/atol" in failure.advice

    def fails(*args, **kwargs):
        raise failure
    monkeypatch.setattr(mrsuspension.control.comparison, "compare", fails)
    assert main(["compare", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert "TOO_MUCH_WORK" in err and "--rtol" not in err
    assert "rtol, atol, max_steps: arguments of the library call" in err
    monkeypatch.setattr(sim_module, "simulate", fails)
    assert main(["simulate", "--road", "bump", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert "--rtol and --atol" in err and "max_steps: an argument of the library call" in err


def _placing_fails_for(monkeypatch, suffix):
    """Placing any output file named ``*suffix`` fails as a full disk would."""
    import errno

    from mrsuspension import fileio
    link = fileio._link_new

    def failing(tmp, target):
        if str(target).endswith(suffix):
            raise OSError(errno.ENOSPC, "No space left on device", str(target))
        return link(tmp, target)
    monkeypatch.setattr(fileio, "_link_new", failing)


def test_compare_writes_its_json_and_its_report_all_or_none(in_tmp, monkeypatch, capsys):
    """One transaction: a report that cannot be placed takes the --json with
    it, and the report's folder, created for it, is removed again."""
    _placing_fails_for(monkeypatch, "trade-off.png")
    assert main(["compare", "--road", "bump", "--duration", "0.5", "--controllers", "passive", "skyhook+ideal",
                 "--json", "c.json", "--report", "rep/inner"]) == 1
    assert "none was written" in capsys.readouterr().err
    assert sorted(os.listdir(".")) == [], os.listdir(".")


def test_identify_writes_its_preset_with_its_other_outputs_all_or_none(in_tmp, monkeypatch, capsys):
    """The preset (--out) is placed with --json and --plot or not at all."""
    data = os.path.join(os.path.dirname(__file__), "..", "identification", "data", "mr-damper-sine-tests",
                        "10mm1Hz1A.txt")
    _placing_fails_for(monkeypatch, ".json")
    assert main(["identify", data, "--model", "bingham", "--out", "b.toml", "--json", "b.json"]) == 1
    assert "none was written" in capsys.readouterr().err
    assert sorted(os.listdir(".")) == [], os.listdir(".")


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_a_counter_without_rich_and_one_line_in_a_log(hide_rich):
    """The runs' progress: rich's bar (count, elapsed, time left) on a
    terminal; without rich, the count redrawn in place; in a log, one line
    at the end."""
    from mrsuspension.cli.flags import counter
    term = _Terminal()
    progress = counter("runs", term)
    for k in range(1, 4):
        progress(k, 3)
    assert "3/3" in term.getvalue() and "left" in term.getvalue()
    hide_rich()
    plain = _Terminal()
    progress = counter("runs", plain)
    for k in range(1, 4):
        progress(k, 3, "bump")
    assert plain.getvalue().startswith("\r1/3 runs (bump)") and plain.getvalue().endswith("3/3 runs (bump)\x1b[K\n")
    log = io.StringIO()
    progress = counter("points", log)
    progress(1, 2)
    progress(2, 2)
    assert re.fullmatch(r"2 points in \d+\.\d s\n", log.getvalue())


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """``mrsuspension presets | head -1``: the pipe closes before the listing
    ends; the command ends as a Unix tool does on SIGPIPE (141), without a
    message that says outputs could not be written."""
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-m", "mrsuspension", "presets"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()  # before its first line (Python's start takes longer): its print finds no reader
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 141 and err == "", err


def _sine_test(name):
    return os.path.join(os.path.dirname(__file__), "..", "identification", "data", "mr-damper-sine-tests",
                        f"{name}.txt")


@pytest.mark.parametrize("argv, says", [
    (["--fix", "k0", "--free", "k0"], "k0: both in --fix and in --free"),
    (["--fix", "q"], "--fix: q not parameters of modified-bouc-wen"),
    (["--free", "q"], "--free: 'q' is not a parameter"),
    (["--starts", "5000"], "--starts must be at most 1000"),
    (["--max-step", "1e-9"], "--max-step 1e-09 s gives"),
    (["--skip", "100"], "--skip 100 s leaves too few samples"),
    (["--split", "0.99999"], "--split 0.99999 at t ="),
    (["--start", "spencer1997", "--model", "bingham"], "--start: a 'modified-bouc-wen' damper cannot start"),
])
def test_identify_refusals_name_its_flags_not_the_librarys_arguments(in_tmp, capsys, argv, says):
    """One vocabulary: a refusal of identify's input, before any fitting,
    names the command's flags (--fix, --free, --starts, --max-step, --skip,
    --split, --start), not fit()'s arguments (fix=, free=, starts,
    max_step, skip, split(), start)."""
    args = ["identify", _sine_test("5mm3Hz1A"), "--model", "modified-bouc-wen", *argv]
    if "bingham" in argv:
        args.remove("modified-bouc-wen"), args.remove("--model")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert says in err, err
    assert not re.search(r"(?<![-\w])(start|starts|fix|free|skip|max_step|split)\b(=| =|\()", err), err


def test_predict_refusals_name_its_flags(in_tmp, capsys):
    assert main(["predict", _sine_test("5mm3Hz1A"), "--damper", "sine-tests-modified-bouc-wen-saturating",
                 "--skip", "100"]) == 2
    assert "--skip 100 s leaves fewer than 2" in capsys.readouterr().err


def test_a_failed_fit_advises_identifys_flags(monkeypatch, capsys):
    """A fit that fails from every start advises its flags (--start,
    --starts, --fix) and says that bounds= is the library's alone."""
    import ast
    import inspect
    import textwrap

    import mrsuspension.identify.fitting as fitting
    from mrsuspension.identify.solver import FitError
    # the library's own advice, read from where fit() raises it (an f-string's values as a 0)
    tree = ast.parse(textwrap.dedent(inspect.getsource(fitting.fit)))
    advice = ["".join(v.value if isinstance(v, ast.Constant) else "0" for v in a.values)
              if isinstance(a, ast.JoinedStr) else a.value
              for node in ast.walk(tree) if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "FitError"
              for a in node.args[1:2]]
    assert len(advice) == 2 and all("start=" in a and "fix=" in a for a in advice), advice
    for a in advice:
        def fails(*args, _a=a, **kwargs):
            raise FitError("Invalid_Number_Detected", _a)
        monkeypatch.setattr(fitting, "fit", fails)
        assert main(["identify", _sine_test("5mm3Hz1A"), "--model", "bingham"]) == 1
        err = capsys.readouterr().err
        assert "(--start)" in err and "(--fix)" in err and "start=" not in err and "fix=" not in err, err
        if "bounds=" in a:
            assert "bounds: an argument of the library call" in err
        else:
            assert "more starts (--starts)" in err


def test_every_argument_a_fit_message_names_becomes_a_flag():
    """Every message of the identification and the dampers that names one
    of fit()'s arguments as an argument (name=, name = value), read from
    their source, comes out of the command's translation with the flag and
    without the argument."""
    import ast
    from pathlib import Path

    import mrsuspension
    from mrsuspension.cli.errors import FIT_FLAGS, flag_words
    root = Path(mrsuspension.__file__).parent
    texts = []
    for f in [*sorted((root / "identify").glob("*.py")), *sorted((root / "dampers").glob("*.py"))]:
        tree = ast.parse(f.read_text())
        parts = {id(v) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr) for v in node.values}
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr):  # an f-string: its values as a 0
                texts.append((f.name, "".join(v.value if isinstance(v, ast.Constant) else "0" for v in node.values)))
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in parts:
                texts.append((f.name, node.value))
    pattern = re.compile(rf"(?<![-\w'\"./])({'|'.join(FIT_FLAGS)})(=| = )(?!=)")
    named = [(f, t) for f, t in texts if pattern.search(t) and "``" not in t and ">>>" not in t]
    assert len(named) >= 6, named  # free it with free=, (start=), fix=, ...
    for f, t in named:
        assert not pattern.search(flag_words(t, FIT_FLAGS)), (f, t, flag_words(t, FIT_FLAGS))
