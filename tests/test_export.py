"""Tests of mrsuspension.control.export: controllers as standalone C99.

Each exported controller is compiled with the system's C compiler and fed
the measurements a closed_loop run recorded; its commands must equal the
loop's at every sample, and its desired force the loop's to the last bits.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess

import numpy as np
import pytest

import mrsuspension as ms
from mrsuspension.control.registry import controller_by_name
from mrsuspension.control import export as ex
from mrsuspension.control.feedback import closed_loop

_CC = shlex.split(os.environ.get("CC", "cc"))


def _compiler_or_skip():
    if shutil.which(_CC[0]) is None:
        pytest.skip(f"no C compiler ({_CC[0]!r} not found; set CC): the exported C cannot be compiled here")


def _compile(folder, prefix):
    exe = folder / "harness"
    cmd = [*_CC, "-std=c99", "-O2", "-Wall", "-o", str(exe), str(folder / "harness.c"), str(folder / f"{prefix}.c"),
           str(folder / f"{prefix}_law.c"), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # the hand-written files compile without a warning (the generated one has unused arguments)
    own = [ln for ln in done.stderr.splitlines() if "warning" in ln and "_law.c" not in ln]
    assert not own, "\n".join(own)
    return exe


def _harness(exe, csv_text, *args):
    done = subprocess.run([str(exe), *args], input=csv_text, capture_output=True, text=True)
    return done


def _csv(values):
    import io
    buf = io.StringIO()
    ex.write_measurements(buf, values)
    return buf.getvalue()


@pytest.fixture(scope="module")
def default_setting():
    return ms.load_vehicle(ex.DEFAULT_VEHICLE), ms.load_damper(ex.DEFAULT_DAMPER)


_RUNS: dict = {}


def _loop(name, car, damper, seconds=3.0):
    """A closed loop of ``seconds`` of ISO 8608 class C at 20 m/s (seed 1),
    once per setting in this module."""
    key = (name, car.name, damper.name, seconds)
    if key not in _RUNS:
        c, _ = controller_by_name(name, car, damper)
        _RUNS[key] = closed_loop(car, damper, c, ms.iso8608("C", 20.0, seed=1), duration=seconds)
    return _RUNS[key]


def _compare(tmp_path, name, car, damper, files=None):
    """(exported commands, exported F_d, the loop's commands, the loop's F_d)."""
    _compiler_or_skip()
    folder = tmp_path / ex.c_name(name)
    if files is None:
        ex.export(name, folder, car=car, damper=damper)
    else:
        folder.mkdir()
        for fname, data in files.items():
            (folder / fname).write_bytes(data)
    exe = _compile(folder, ex.c_name(name))
    r = _loop(name, car, damper)
    done = _harness(exe, _csv(ex.measurements(r)), "--desired-force")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f"command [{damper.command.unit}],desired_force [N]"
    out = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return out[:, 0], out[:, 1], r["command"][:-1], r["desired_force"][:-1]


CONTROLLERS = ("skyhook+sfm", "modified-skyhook+hsf", "lqr+sfm", "mpc+sfm")


@pytest.mark.parametrize("name", CONTROLLERS)
def test_exported_commands_equal_the_loops_at_every_sample(tmp_path, default_setting, name):
    car, damper = default_setting
    cmd, fd, loop_cmd, loop_fd = _compare(tmp_path, name, car, damper)
    assert len(cmd) == len(loop_cmd) == 3000
    # a run that switches: the check compares decisions, not a constant
    assert np.count_nonzero(np.diff(loop_cmd)) > 100
    assert len(np.unique(loop_cmd)) >= 2
    # the same switching decisions: every command equal, bit for bit
    bad = np.flatnonzero(cmd != loop_cmd)
    assert bad.size == 0, f"{bad.size} samples differ, first at {bad[:5]}: {cmd[bad[:5]]} vs {loop_cmd[bad[:5]]}"
    # the smooth part, the desired force, to the last few bits of its scale
    ulp = np.spacing(np.max(np.abs(loop_fd)))
    assert np.max(np.abs(fd - loop_fd)) <= 32 * ulp
    if not name.startswith(("lqr", "mpc")):
        # the same operations on the same numbers: the same doubles
        assert np.array_equal(fd, loop_fd)


@pytest.mark.parametrize("name", ["hybrid+sfm-thesis", "groundhook+hsf", "mpc+hsf"])
def test_more_of_the_family_equal_the_loop(tmp_path, default_setting, name):
    car, damper = default_setting
    cmd, fd, loop_cmd, loop_fd = _compare(tmp_path, name, car, damper)
    assert np.count_nonzero(np.diff(loop_cmd)) > 100
    assert np.array_equal(cmd, loop_cmd)
    if name.startswith("mpc"):
        assert np.max(np.abs(fd - loop_fd)) <= 32 * np.spacing(np.max(np.abs(loop_fd)))
    else:
        assert np.array_equal(fd, loop_fd)


def test_lqr_on_the_thesis_setting_equals_the_loop(tmp_path):
    # the MR damper beside the car's c_b: other gains, other rest values
    car, damper = ms.load_vehicle("thesis"), ms.load_damper("spencer1997")
    cmd, fd, loop_cmd, loop_fd = _compare(tmp_path, "lqr+sfm", car, damper)
    assert np.count_nonzero(np.diff(loop_cmd)) > 100
    assert np.array_equal(cmd, loop_cmd)
    assert np.max(np.abs(fd - loop_fd)) <= 32 * np.spacing(np.max(np.abs(loop_fd)))


def test_a_wrong_parameter_in_the_export_is_caught(tmp_path, default_setting):
    # the check above can fail: skyhook's c_sky exported as 5100 instead of 5000 N s/m
    car, damper = default_setting
    made = ex.build("skyhook+sfm", car, damper)
    source = made.files["skyhook_sfm.c"].decode()
    assert source.count("5000.0  /* c_sky") == 1
    files = dict(made.files)
    files["skyhook_sfm.c"] = source.replace("5000.0  /* c_sky", "5100.0  /* c_sky").encode()
    cmd, fd, loop_cmd, loop_fd = _compare(tmp_path, "skyhook+sfm", car, damper, files)
    assert np.count_nonzero(cmd != loop_cmd) > 10
    assert not np.allclose(fd, loop_fd)


def test_measurements_are_what_the_law_reads(default_setting):
    # the Python law on the recorded measurements gives the loop's commands
    car, damper = default_setting
    r = _loop("skyhook+sfm", car, damper)
    m = ex.measurements(r)
    assert list(m) == list(r.controller.needs) == ["body_velocity", "damper_force"]
    assert all(np.array_equal(r.measurements[k], m[k]) for k in m)  # the result gives them by name too
    # the law as exported, without the loop's v_max parameter (command_max is its top)
    exported, _ = controller_by_name("skyhook+sfm", car, damper, command_parameters=False)
    assert [q.name for q in r.controller.parameters] == ["c_sky", "v_max", "k"]
    law, init = ex._casadi_law(exported, 1e-3, "check")
    p = [5000.0, 1.0, damper.command.min, damper.command.max]
    rows = np.column_stack([m[n] for n in m])
    s = np.asarray(init(rows[0], p)).ravel()
    for k in range(200):
        u, s, _ = law(rows[k], s, p)
        assert float(u) == r["command"][k]


def test_the_readme_names_units_period_signs_and_parameters(tmp_path, default_setting):
    car, damper = default_setting
    made = ex.build("lqr+sfm", car, damper)
    text = made.files["README.md"].decode()
    assert "0.001 s" in text and "1000 Hz" in text
    for n in made.needs:
        unit = ex.MEASUREMENTS[n][0]
        assert f"| `{n}` | {unit} |" in text
    for n, *_ in made.parameters:
        assert f"`{n}`" in text
    assert "positive when the damper resists" in text and "tyre_deflection" in text
    assert "does not measure" in text
    header = made.files["lqr_sfm.h"].decode()
    for fn in ("lqr_sfm_init", "lqr_sfm_step", "lqr_sfm_reset"):
        assert fn in header
    # libm is the only dependency of the controller's files
    for fname in ("lqr_sfm.c", "lqr_sfm_law.c", "lqr_sfm.h", "lqr_sfm_law.h"):
        includes = {ln.split()[1] for ln in made.files[fname].decode().splitlines() if ln.startswith("#include")}
        assert includes <= {"<math.h>", '"lqr_sfm.h"', '"lqr_sfm_law.h"'}, includes
    assert set(made.files) == {"lqr_sfm_law.c", "lqr_sfm_law.h", "lqr_sfm.c", "lqr_sfm.h", "harness.c", "README.md"}
    mpc = ex.build("mpc+sfm", car, damper)
    for fname in ("mpc_sfm.c", "mpc_sfm_law.c"):
        includes = {ln.split()[1] for ln in mpc.files[fname].decode().splitlines() if ln.startswith("#include")}
        assert includes <= {"<math.h>", '"mpc_sfm.h"', '"mpc_sfm_law.h"'}, includes
    assert "active-set" in mpc.files["README.md"].decode() and "force_max" in mpc.files["README.md"].decode()


def test_the_harness_refuses_bad_csv_naming_it(tmp_path, default_setting):
    _compiler_or_skip()
    car, damper = default_setting
    folder = tmp_path / "out"
    ex.export("skyhook+sfm", folder, car=car, damper=damper)
    exe = _compile(folder, "skyhook_sfm")
    good = "t [s],damper_force [N],body_velocity [m/s]\n0,10,0.1\n0.001,12,0.2\n"
    done = _harness(exe, good)
    assert done.returncode == 0 and done.stdout.splitlines()[0] == "command [V]"
    assert len(done.stdout.splitlines()) == 3
    cases = {"body_velocity [m/s]\n0.1\n": "no column damper_force [N]",
             "body_velocity [mm/s],damper_force [N]\n1,2\n": "must be in [m/s]",
             "body_velocity [m/s],damper_force [N]\n0.1,ten\n": "row 1, column damper_force",
             "body_velocity [m/s],damper_force [N]\n0.1\n": "row 1 has 1 cells",
             "": "no header"}
    for text, message in cases.items():
        done = _harness(exe, text)
        assert done.returncode == 2 and message in done.stderr, (text, done.stderr)
    done = _harness(exe, good, "--time", "3")
    assert done.returncode == 0 and "time per step" in done.stderr


# -- the command line and the files -------------------------------------------------------

def _run(argv):
    from mrsuspension.cli import main
    return main(["export", *argv])


@pytest.mark.parametrize("name, reason", [("nosuch+sfm", "unknown controller"),
                                          ("mpc-preview+sfm", "road velocity ahead"),
                                          ("skyhook+inverse", "internal states"),
                                          ("skyhook+ideal", "ideal semi-active device"),
                                          ("passive", "no controller"),
                                          ("mpc-control+sfm", "python-control"),
                                          ("nmpc", "Kalman filter"), ("nmpc-ekf", "nonlinear MPC")])
def test_a_controller_that_does_not_export_is_refused_before_writing(tmp_path, capsys, name, reason):
    out = tmp_path / "new"
    assert _run(["--controller", name, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrsuspension export: error:") and reason in err and name in err
    assert not out.exists()


def test_an_out_that_is_a_file_or_a_full_folder_is_refused(tmp_path, capsys):
    f = tmp_path / "file.c"
    f.write_text("mine")
    assert _run(["--controller", "skyhook+sfm", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err and f.read_text() == "mine"
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    assert _run(["--controller", "skyhook+sfm", "--out", str(full)]) == 2
    assert "not empty" in capsys.readouterr().err and sorted(os.listdir(full)) == ["notes.txt"]
    assert _run(["--controller", "skyhook+sfm", "--out", str(full), "--overwrite"]) == 0
    assert sorted(os.listdir(full)) == sorted(["notes.txt", "harness.c", "README.md", "skyhook_sfm.c",
                                               "skyhook_sfm.h", "skyhook_sfm_law.c", "skyhook_sfm_law.h"])
    assert (full / "notes.txt").read_text() == "mine"
    assert _run(["--controller", "skyhook+sfm", "--out", str(tmp_path / "a" / "b")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert _run(["--controller", "skyhook+sfm", "--out", str(tmp_path / "p"), "--period", "-1"]) == 2
    assert "--period" in capsys.readouterr().err and not (tmp_path / "p").exists()
    assert _run(["--controller", "skyhook+sfm", "--out", str(tmp_path / "p"), "--period", "1e9"]) == 2
    err = capsys.readouterr().err
    assert "--period must be shorter than" in err and "got 1e+09 s" in err and not (tmp_path / "p").exists()
    assert _run(["--controller", "skyhook+sfm", "--out", "/proc/exported"]) == 2  # root may write /proc, says access()
    assert "--out /proc/exported: cannot create a folder in /proc" in capsys.readouterr().err
    assert _run(["--controller", "skyhook+sfm", "--out", str(tmp_path / "q"), "--damper", "passive"]) == 2
    assert "no command" in capsys.readouterr().err and not (tmp_path / "q").exists()


def test_the_files_are_written_all_or_none(tmp_path, monkeypatch):
    from mrsuspension import fileio
    real = fileio.Outputs.write_bytes
    count = {"n": 0}

    def failing(self, path, data):
        count["n"] += 1
        if count["n"] == 4:
            raise OSError("disk full (planted)")
        return real(self, path, data)
    monkeypatch.setattr(fileio.Outputs, "write_bytes", failing)
    out = tmp_path / "x" / "y"
    with pytest.raises(OSError, match="planted"):
        ex.export("skyhook+sfm", out)
    assert not (tmp_path / "x").exists()
    # into an existing empty folder: it stays, empty
    empty = tmp_path / "empty"
    empty.mkdir()
    count["n"] = 0
    with pytest.raises(OSError, match="planted"):
        ex.export("skyhook+sfm", empty)
    assert empty.is_dir() and os.listdir(empty) == []


def test_exportable_names_all_build():
    names = ex.exportable()
    assert {"skyhook+sfm", "modified-skyhook+hsf", "lqr+sfm", "mpc+sfm"} <= set(names)
    for name in ("groundhook+sfm", "hybrid+hsf", "modified-skyhook+sfm-thesis"):
        made = ex.build(name)
        assert made.prefix == ex.c_name(name) and made.command_unit == "V"
