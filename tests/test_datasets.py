"""Reading, checking and making damper test data (mrsuspension.identify.data)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrsuspension.identify import data as ds
from mrsuspension.identify import synthetic as syn
from mrsuspension.identify.data import Dataset, DatasetError
from mrsuspension.fileio import OutputExistsError
from mrsuspension.simulation.hysteresis import loop
from mrsuspension.model.presets import load_damper

SHIPPED = Path(__file__).resolve().parent.parent / "identification" / "data" / "mr-damper-sine-tests"


@pytest.fixture(scope="module")
def tests():
    return ds.sine_tests()


@pytest.fixture(scope="module")
def passive():
    return syn.synthetic("passive", amplitude=0.01, frequency=1.0, cycles=2, step=1e-3)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def csv_text(header: str, rows) -> str:
    return header + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows)


# -- the shipped measured tests ----------------------------------------------------


def test_reads_all_ten_shipped_tests(tests):
    names = [d.name for d in tests]
    # sorted by amplitude group (5 mm first), then current
    assert names == ["5mm3Hz0A", "5mm3Hz0x25A", "5mm3Hz0x5A", "5mm3Hz0x75A", "5mm3Hz1A",
                     "10mm1Hz0A", "10mm1Hz0x25A", "10mm1Hz0x5A", "10mm1Hz0x75A", "10mm1Hz1A"]
    currents = [0.0, 0.25, 0.5, 0.75, 1.0] * 2
    for d, current in zip(tests, currents):
        assert d.command_unit == "A"
        assert np.all(d.command == current) and d.constant_command == current
        assert d.provenance["current"] == current
        assert d.uniform and d.step == pytest.approx(1e-3, rel=1e-9)
        assert d.t[0] == 0.0 and d.duration == pytest.approx((d.n - 1) * 1e-3)
        lines = sum(1 for line in Path(d.source).read_text().splitlines() if line.strip())
        assert d.n == lines
        big = d.name.startswith("10mm")
        # SI: peak |x| about 9.7 mm -> 0.0097 m, peak |v| about 63 or 87 mm/s
        assert np.max(np.abs(d.x)) == pytest.approx(0.0097 if big else 0.00456, abs=0.0001)
        assert np.max(np.abs(d.v)) == pytest.approx(0.0627 if big else 0.0876, abs=0.001)
        assert d.amplitude == pytest.approx(0.00971 if big else 0.00455, abs=0.00005)
        # the rig ran about 1.6 % faster than the name says
        assert d.frequency == pytest.approx(1.0162 if big else 3.0510, abs=0.001)
        assert d.provenance["nominal_amplitude"] == (0.010 if big else 0.005)
        assert d.provenance["nominal_frequency"] == (1.0 if big else 3.0)
        assert 150 < d.force.max() < 1600 and d.force.min() < -150
        # force in the models' convention: positive with extension velocity
        assert np.corrcoef(d.force, d.v)[0, 1] > 0.9


def test_known_values_in_si():
    d = ds.read_sine_test(SHIPPED / "10mm1Hz0x25A.txt")
    assert d.name == "10mm1Hz0x25A" and d.n == 11251
    # first row: 0, -9.3023436e-03 mm, -1.0 mm/s, -4.0493642e+01 N
    assert d.t[0] == 0.0 and d.t[1] == pytest.approx(1e-3)
    assert d.x[0] == pytest.approx(-9.3023436e-06, rel=1e-12)
    assert d.v[0] == pytest.approx(-1.0e-3, rel=1e-12)
    assert d.force[0] == pytest.approx(-40.493642, rel=1e-12)
    assert np.all(d.command == 0.25)
    assert d.provenance["nominal_amplitude"] == pytest.approx(0.010)
    # the velocity column is the backward difference of x
    back = np.diff(d.x) / np.diff(d.t)
    assert np.max(np.abs(d.v[1:] - back)) < 1e-6


def test_read_dispatches_on_the_header(tmp_path, passive):
    d = ds.read(SHIPPED / "5mm3Hz0x5A.txt")
    assert d.provenance["format"] == "sine-test" and d.constant_command == 0.5
    p = passive.to_csv(tmp_path / "p.csv")
    assert ds.read(p).provenance["format"] == "csv"
    with pytest.raises(DatasetError, match="current in the file name"):
        ds.read(SHIPPED / "5mm3Hz0x5A.txt", command=1.0)


def test_arrays_are_read_only(tests):
    d = tests[0]
    with pytest.raises(ValueError):
        d.force[0] = 1.0
    with pytest.raises(AttributeError):
        d.name = "other"


def test_sine_test_name_must_match_the_pattern(tmp_path):
    good = (SHIPPED / "5mm3Hz0A.txt").read_text()
    bad = write(tmp_path / "damper-test.txt", good)
    with pytest.raises(DatasetError, match=r"damper-test\.txt: the file name does not say the test.*10mm1Hz0x25A"):
        ds.read_sine_test(bad)
    ok = write(tmp_path / "2x5mm10Hz1x5A.txt", good)
    d = ds.read_sine_test(ok)
    assert d.provenance["nominal_amplitude"] == pytest.approx(0.0025)
    assert d.provenance["nominal_frequency"] == 10.0 and d.provenance["current"] == 1.5


def test_sine_tests_folder_errors(tmp_path, monkeypatch):
    with pytest.raises(DatasetError, match="holds no sine test"):
        ds.sine_tests(tmp_path)
    with pytest.raises(DatasetError, match="no such folder"):
        ds.sine_tests(tmp_path / "absent")
    monkeypatch.setattr(ds, "SINE_FOLDER", Path("no") / "such" / "folder")
    with pytest.raises(DatasetError, match="not there.*pass folder="):
        ds.sine_tests()


def test_sine_tests_from_a_folder_leave_other_files_out(tmp_path):
    for name in ("10mm1Hz1A.txt", "5mm3Hz0A.txt"):
        (tmp_path / name).write_bytes((SHIPPED / name).read_bytes())
    write(tmp_path / "notes.txt", "not a test\n")
    assert [d.name for d in ds.sine_tests(tmp_path)] == ["5mm3Hz0A", "10mm1Hz1A"]


# -- CSV -------------------------------------------------------------------------------


def test_csv_round_trip(tmp_path, tests):
    for d in (tests[6], syn.synthetic("spencer1997", command=1.0, cycles=2, step=2e-3, noise=3.0, seed=4)):
        p = d.to_csv(tmp_path / f"{d.name}.csv")
        assert p.read_text().splitlines()[0] == f"t [s],x [m],v [m/s],force [N],command [{d.command_unit}]"
        back = ds.read_csv(p)
        assert back.name == d.name and back.command_unit == d.command_unit and back.n == d.n
        for k in ("t", "x", "v", "force", "command"):
            np.testing.assert_array_equal(getattr(back, k), getattr(d, k))
        assert back.provenance["velocity"] == "given"


def test_csv_round_trip_without_a_command(tmp_path, passive):
    assert passive.command_unit == ""
    p = passive.to_csv(tmp_path / "passive.csv")
    assert p.read_text().splitlines()[0] == "t [s],x [m],v [m/s],force [N],command"
    back = ds.read_csv(p)
    assert back.command_unit == "" and np.all(back.command == 0)
    np.testing.assert_array_equal(back.force, passive.force)


def test_to_csv_refuses_to_overwrite(tmp_path, passive):
    p = passive.to_csv(tmp_path / "a.csv")
    before = p.read_bytes()
    other = syn.synthetic("passive", amplitude=0.005, cycles=2)
    with pytest.raises(OutputExistsError, match="a.csv: the file exists"):
        other.to_csv(p)
    assert p.read_bytes() == before
    other.to_csv(p, overwrite=True)
    assert ds.read_csv(p).amplitude == pytest.approx(0.005, rel=1e-6)


@pytest.mark.filterwarnings("ignore::mrsuspension.identify.data.DataWarning")  # made-up rows: v is not dx/dt
def test_unit_conversion(tmp_path):
    rows = [(0.0, 1.0, 10.0, 0.5, 2.0), (0.005, 2.0, 20.0, 1.5, 2.0), (0.010, 3.0, 30.0, -2.0, 2.0)]
    cm = ds.read_csv(write(tmp_path / "cm.csv", csv_text("t [s],x [cm],v [cm/s],force [kN],command [V]", rows)))
    np.testing.assert_allclose(cm.x, [0.01, 0.02, 0.03], rtol=1e-15)
    np.testing.assert_allclose(cm.v, [0.1, 0.2, 0.3], rtol=1e-15)
    np.testing.assert_allclose(cm.force, [500.0, 1500.0, -2000.0], rtol=1e-15)
    assert cm.command_unit == "V" and np.all(cm.command == 2.0)
    mm = ds.read_csv(write(tmp_path / "mm.csv", csv_text("t [s],x [mm],v [mm/s],force [N],command [A]", rows)))
    np.testing.assert_allclose(mm.x, [0.001, 0.002, 0.003], rtol=1e-15)
    np.testing.assert_allclose(mm.v, [0.01, 0.02, 0.03], rtol=1e-15)
    np.testing.assert_allclose(mm.force, [0.5, 1.5, -2.0], rtol=1e-15)
    assert mm.command_unit == "A" and mm.provenance["units"]["x"] == "mm"
    # columns in any order, quoted header cells
    shuffled = ds.read_csv(write(tmp_path / "order.csv", csv_text('"force [N]",command [A],x [m],t [s]',
                                                                   [(1.0, 0, 0.0, 0.0), (2.0, 0, 0.1, 1.0)])))
    np.testing.assert_array_equal(shuffled.t, [0.0, 1.0])
    np.testing.assert_array_equal(shuffled.x, [0.0, 0.1])
    np.testing.assert_array_equal(shuffled.force, [1.0, 2.0])


def test_constant_command_argument(tmp_path):
    p = write(tmp_path / "nocmd.csv", csv_text("t [s],x [mm],force [N]", [(0, 0, 1), (0.001, 1, 2), (0.002, 2, 4)]))
    d = ds.read_csv(p, command=0.5, command_unit="A")
    assert d.command_unit == "A" and np.all(d.command == 0.5)
    with pytest.raises(DatasetError, match=r"nocmd\.csv: missing column command"):
        ds.read_csv(p)
    with pytest.raises(DatasetError, match="needs its unit"):
        ds.read_csv(p, command=0.5)
    with pytest.raises(DatasetError, match="command_unit must be"):
        ds.read_csv(p, command=0.5, command_unit="mA")
    with_col = write(tmp_path / "cmd.csv", csv_text("t [s],x [mm],force [N],command [A]",
                                                    [(0, 0, 1, 1), (0.001, 1, 2, 1)]))
    with pytest.raises(DatasetError, match="has a command column"):
        ds.read_csv(with_col, command=1.0, command_unit="A")
    with pytest.raises(DatasetError, match="command column is in A"):
        ds.read_csv(with_col, command_unit="V")


def test_velocity_derived_when_absent(tmp_path):
    a, f = 0.01, 1.0
    w = 2 * math.pi * f
    made = syn.synthetic("passive", amplitude=a, frequency=f, cycles=2, step=1e-3)
    np.testing.assert_allclose(made.v, a * w * np.cos(w * made.t), atol=1e-12)  # the exact stroke
    rows = zip(made.t, made.x, made.force, made.command)
    p = write(tmp_path / "nov.csv", csv_text("t [s],x [m],force [N],command", rows))
    d = ds.read_csv(p)
    assert d.provenance["velocity"] == "derived"
    # second-order differences: error a w^3 h^2 / 6 inside, twice that at the ends, 1.3e-5 of the peak
    # velocity (a backward difference, the sine tests' own column, would be off by 3e-3)
    assert np.max(np.abs(d.v - a * w * np.cos(w * d.t))) < 2e-5 * a * w
    # and on non-uniform times
    t = np.cumsum(np.random.default_rng(1).uniform(0.5e-3, 1.5e-3, 2000))
    x = a * np.sin(w * t)
    q = write(tmp_path / "irregular.csv", csv_text("t [s],x [m],force [N],command [V]",
                                                   zip(t, x, 1000 * np.cos(w * t), np.zeros_like(t))))
    e = ds.read_csv(q)
    assert not e.uniform
    assert np.max(np.abs(e.v - a * w * np.cos(w * t))) < 1e-4 * a * w


@pytest.mark.filterwarnings("ignore::mrsuspension.identify.data.DataWarning")  # made-up rows: v is not dx/dt
def test_non_uniform_times_are_kept_and_flagged(tmp_path):
    t = [0.0, 0.001, 0.003, 0.004, 0.0075, 0.01]
    rows = [(ti, 1000 * ti, 1.0, 100 * math.sin(300 * ti), 0.0) for ti in t]
    d = ds.read_csv(write(tmp_path / "irr.csv", csv_text("t [s],x [mm],v [mm/s],force [N],command [A]", rows)))
    np.testing.assert_array_equal(d.t, t)
    assert not d.uniform
    np.testing.assert_allclose(d.steps, np.diff(t))
    assert "non-uniform steps" in d.summary()


# -- bad data ---------------------------------------------------------------------------

HEADER = "t [s],x [mm],v [mm/s],force [N],command [A]"
GOOD = [(0.000, 0.0, 1.0, 10.0, 0.5), (0.001, 0.1, 1.0, 12.0, 0.5), (0.002, 0.2, 1.0, 15.0, 0.5),
        (0.003, 0.3, 1.0, 11.0, 0.5), (0.004, 0.4, 1.0, 9.0, 0.5)]


def _rows(i, **cells):
    """GOOD with row ``i`` changed: ``cells`` by column name, values as text."""
    names = ["t", "x", "v", "force", "command"]
    rows = [list(map(str, r)) for r in GOOD]
    for k, v in cells.items():
        rows[i][names.index(k)] = v
    return rows


BAD_CSV = {
    "nan": (HEADER, _rows(2, force="nan"), r"force \(force\) is NaN at line 4"),
    "inf": (HEADER, _rows(3, x="inf"), r"x \(piston displacement\) is \+inf at line 5"),
    "minus-inf": (HEADER, _rows(1, v="-inf"), r"v \(piston velocity\) is -inf at line 3"),
    "duplicate-time": (HEADER, _rows(2, t="0.001"), r"time is duplicated at line 3 and line 4 \(t = 0.001 s twice\)"),
    "decreasing-time": (HEADER, _rows(3, t="0.0015"), r"time decreases at line 5: t = 0.0015 s after 0.002 s"),
    "short-row": (HEADER, [r if i != 3 else r[:3] for i, r in enumerate(_rows(0))],
                  r"line 5 has 3 values for 5 columns .*columns of unequal length"),
    "empty-cell": (HEADER, _rows(4, force=""), r"line 6: no value for force \(an empty cell\): columns of unequal"),
    "long-row": (HEADER, [r + ["7"] if i == 1 else r for i, r in enumerate(_rows(0))], r"line 3 has 6 values"),
    "not-a-number": (HEADER, _rows(1, force="12,5".replace(",", ";")), r"line 3: force is '12;5', not a number"),
    "unit-inch": ("t [s],x [inch],v [mm/s],force [N],command [A]", _rows(0),
                  r"column x: unit 'inch' is not one of m, mm, cm"),
    "unit-of-another-quantity": ("t [s],x [mm],v [mm/s],force [mm],command [A]", _rows(0),
                                 r"column force: unit 'mm' is not one of N, kN"),
    "no-unit": ("t [s],x,v [mm/s],force [N],command [A]", _rows(0), r"'x' has no unit; write it as 'x \[m\]'"),
    "unknown-column": ("t [s],x [mm],v [mm/s],load [N],command [A]", _rows(0), r"unknown column 'load'"),
    "twice": ("t [s],x [mm],x [mm],force [N],command [A]", _rows(0), r"column x appears twice"),
    "constant-force": (HEADER, [r[:3] + ["10.0"] + r[4:] for r in _rows(0)],
                       r"force is constant \(10 N in all 5 samples\)"),
    "missing-force": ("t [s],x [mm],v [mm/s],command [A]", [r[:3] + r[4:] for r in _rows(0)],
                      r"missing column force: the header names t, x, v, command"),
    "no-rows": (HEADER, [], r"a header and no data rows"),
    "one-row": (HEADER, _rows(0)[:1], r"1 sample; a test needs at least 2"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv_is_refused_naming_the_file_and_the_problem(tmp_path, case):
    header, rows, message = BAD_CSV[case]
    p = write(tmp_path / f"{case}.csv", header + "\n" + "".join(",".join(r) + "\n" for r in rows))
    with pytest.raises(DatasetError, match=message) as info:
        ds.read_csv(p)
    assert str(info.value).startswith(f"{p}: ")
    with pytest.raises(DatasetError, match=message):
        ds.read(p)  # the same through the dispatcher


@pytest.mark.filterwarnings("ignore::mrsuspension.identify.data.DataWarning")  # made-up rows: v is not dx/dt
def test_the_good_rows_are_good(tmp_path):
    d = ds.read_csv(write(tmp_path / "good.csv", HEADER + "\n" + "".join(",".join(r) + "\n" for r in _rows(0))))
    assert d.n == 5 and d.command_unit == "A"


BAD_SINE = {
    "nan": ("1", "nan", r"force \(force\) is NaN at line 2"),
    "inf": ("3", "inf", r"force \(force\) is \+inf at line 4"),
    "duplicate-time": ("2", None, r"time is duplicated at line 2 and line 3"),
    "short-row": ("4", "", r"line 5 has 3 values for 4 columns"),
}


@pytest.mark.parametrize("case", sorted(BAD_SINE))
def test_bad_sine_test_is_refused(tmp_path, case):
    row, force, message = BAD_SINE[case]
    rows = [[f"{i * 1e-3:.7e}", f"{0.1 * i:.7e}", "1.0", f"{10 + i * i:.7e}"] for i in range(6)]
    i = int(row)
    if case == "duplicate-time":
        rows[i][0] = rows[i - 1][0]
    elif force == "":
        rows[i] = rows[i][:3]
    else:
        rows[i][3] = force
    p = write(tmp_path / "10mm1Hz0x25A.txt", "".join("  " + "  ".join(r) + "\n" for r in rows))
    with pytest.raises(DatasetError, match=message) as info:
        ds.read_sine_test(p)
    assert str(info.value).startswith(f"{p}: ")


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(DatasetError, match=r"absent\.csv: no such file"):
        ds.read(tmp_path / "absent.csv")
    with pytest.raises(DatasetError, match="the file is empty"):
        ds.read(write(tmp_path / "empty.csv", "\n\n"))
    with pytest.raises(DatasetError, match="is a folder"):
        ds.read_csv(tmp_path)


@pytest.mark.filterwarnings("ignore::mrsuspension.identify.data.DataWarning")  # made-up rows: v is not dx/dt
def test_too_few_samples_for_the_model(tmp_path, passive):
    p = write(tmp_path / "few.csv", HEADER + "\n" + "".join(",".join(r) + "\n" for r in _rows(0)))
    d = ds.read_csv(p)
    assert ds.check(d, min_samples=5) is d
    with pytest.raises(DatasetError, match=r"few\.csv: too few samples: 5, the fit needs at least 6"):
        ds.check(d, min_samples=6)
    with pytest.raises(DatasetError, match="too few samples"):
        ds.check(passive.window(0.0, 0.004), min_samples=10)


def test_check_against_the_damper_command(tests, passive):
    ds.check(tests[0], damper="thesis-bingham")  # takes no command: any unit
    with pytest.raises(DatasetError, match=r"5mm3Hz0A\.txt: the command is a current \[A\], but damper "
                                           r"'spencer1997' takes voltage \[V\]"):
        ds.check(tests[0], damper="spencer1997")
    ds.check(syn.synthetic("spencer1997", cycles=1, step=5e-3), damper="spencer1997")


def test_dataset_constructor_checks(passive):
    with pytest.raises(DatasetError, match=r"columns of unequal length \(t 3, x 3, v 3, force 2, command 3"):
        Dataset("d", [0, 1, 2], [0, 1, 2], [1, 1, 1], [1, 2], 0.0, "A")
    with pytest.raises(DatasetError, match=r"d: time decreases at sample 2"):
        Dataset("d", [0, 2, 1], [0, 1, 2], [1, 1, 1], [1, 2, 3], 0.0, "A")
    with pytest.raises(DatasetError, match="command_unit must be 'V'"):
        Dataset("d", [0, 1, 2], [0, 1, 2], [1, 1, 1], [1, 2, 3], 0.0, "mA")
    with pytest.raises(DatasetError, match="1-D array"):
        Dataset("d", np.zeros((3, 2)), [0, 1, 2], [1, 1, 1], [1, 2, 3], 0.0, "A")
    d = Dataset("d", [0, 1, 2], [0, 1, 2], [1, 1, 1], [1, 2, 3], [0.0, 1.0, 2.0], "V", "somewhere.csv")
    assert d.constant_command is None and "command 0 to 2 V" in d.summary()
    with pytest.raises(DatasetError, match=r"somewhere\.csv \(d\): window \[0, 0\.5\] s holds 1 sample"):
        d.window(0.0, 0.5)


# -- synthetic data ---------------------------------------------------------------------------


def test_synthetic_is_deterministic_per_seed_with_the_noise_asked():
    kw = dict(amplitude=0.01, frequency=2.0, cycles=3, step=1e-3)
    clean = syn.synthetic("passive", **kw)
    a = syn.synthetic("passive", noise=5.0, seed=7, **kw)
    b = syn.synthetic("passive", noise=5.0, seed=7, **kw)
    c = syn.synthetic("passive", noise=5.0, seed=8, **kw)
    np.testing.assert_array_equal(a.force, b.force)
    assert not np.allclose(a.force, c.force)
    np.testing.assert_array_equal(a.x, c.x)
    e = a.force - clean.force
    assert e.std() == pytest.approx(5.0, rel=0.06) and abs(e.mean()) < 0.5
    assert a.provenance["seed"] == 7 and a.provenance["noise"] == 5.0
    assert a.provenance["parameters"] == {"c": 1500.0}
    # the passive preset is the dashpot 1500 N s/m
    np.testing.assert_allclose(clean.force, 1500.0 * clean.v, rtol=1e-9, atol=1e-9)
    assert clean.n == 1501 and clean.t[-1] == pytest.approx(1.5)


def test_synthetic_follows_the_loop_and_the_command_unit():
    d = syn.synthetic("spencer1997", amplitude=0.01, frequency=1.0, command=1.0, cycles=3, step=1e-3)
    assert d.command_unit == "V" and np.all(d.command == 1.0)
    assert d.name == "synthetic-spencer1997-1V" and d.source.startswith("synthetic: damper 'spencer1997'")
    assert d.amplitude == pytest.approx(0.01, rel=1e-4) and d.frequency == pytest.approx(1.0, rel=1e-6)
    lp = loop("spencer1997", 0.01, 1.0, 1.0, cycles=3, points_per_cycle=1000)
    np.testing.assert_allclose(d.t[2000:], lp.t, atol=1e-12)
    np.testing.assert_allclose(d.x[2000:], lp.x, atol=1e-12)
    span = lp.force_max - lp.force_min
    assert np.max(np.abs(d.force[2000:] - lp.force)) < 1e-5 * span
    # the first sample is the damper at rest at x = 0, as loop's rest state
    assert d.x[0] == 0.0 and math.isfinite(d.force[0])


def test_synthetic_bad_arguments():
    with pytest.raises(ValueError, match="amplitude must be a positive number"):
        syn.synthetic("passive", amplitude=0.0)
    with pytest.raises(ValueError, match="at least 8 per cycle"):
        syn.synthetic("passive", step=0.5)
    with pytest.raises(ValueError, match="noise must be a standard deviation"):
        syn.synthetic("passive", noise=-1.0)
    with pytest.raises(ValueError, match="seed must be an integer"):
        syn.synthetic("passive", seed=1.5)
    with pytest.raises(TypeError, match="damper must be a Damper"):
        syn.synthetic(3)


# -- sampling ---------------------------------------------------------------------------


def test_decimated_and_window(tests):
    d = tests[5]  # 10mm1Hz0A, 1 ms
    e = d.decimated(5)
    assert e.uniform and e.step == pytest.approx(5e-3, rel=1e-9)
    np.testing.assert_allclose(e.steps, 5e-3, rtol=1e-9)
    assert e.n == -(-d.n // 5)
    np.testing.assert_array_equal(e.t, d.t[::5])
    np.testing.assert_array_equal(e.force, d.force[::5])
    assert e.provenance["decimation"] == 5 and e.decimated(2).provenance["decimation"] == 10
    assert e.source == d.source and e.command_unit == "A"
    assert e.amplitude == pytest.approx(d.amplitude, rel=0.01)
    assert e.frequency == pytest.approx(d.frequency, rel=1e-3)
    with pytest.raises(DatasetError, match="decimated: k must be an integer >= 1"):
        d.decimated(0)
    w = d.window(2.0, 4.0)
    assert w.t[0] == pytest.approx(2.0) and w.t[-1] == pytest.approx(4.0) and w.n == 2001
    assert w.duration == pytest.approx(2.0)
    assert w.frequency == pytest.approx(d.frequency, rel=1e-3)
    with pytest.raises(DatasetError, match="give t0 < t1"):
        d.window(3.0, 2.0)


def test_summary_is_one_line(tests):
    s = tests[6].summary()
    assert "\n" not in s
    assert s.startswith("10mm1Hz0x25A: 11251 samples over 11.25 s, step 1 ms; stroke 9.7")
    assert "command 0.25 A" in s and "force -478.3 to 491.4 N" in s


# -- synthetic random-excitation tests ---------------------------------------------------------


def _random_stroke_reference(t, prov):
    """The stroke the docstring promises, written again from it: equal-amplitude sines at the
    provenance's frequencies and phases, times the fifth-order smoothstep fade-in."""
    f = np.asarray(prov["stroke_frequencies"])
    ph = np.asarray(prov["stroke_phases"])
    a, length = prov["stroke_amplitude"], prov["fade"]
    arg = 2 * math.pi * np.outer(t, f) + ph
    s, ds_ = a * np.sin(arg).sum(axis=1), a * (2 * math.pi * f * np.cos(arg)).sum(axis=1)
    r = np.minimum(t / length, 1.0)
    w = 10 * r ** 3 - 15 * r ** 4 + 6 * r ** 5
    dw = np.where(t < length, (30 * r ** 2 - 60 * r ** 3 + 30 * r ** 4) / length, 0.0)
    return w * s, dw * s + w * ds_


def _spencer_held_command_scipy(d: Dataset, p: dict, eps: float = 1e-3) -> np.ndarray:
    """Spencer's model (thesis eq. 3.15-3.19, corrected; the smooth forms of
    mrsuspension.dampers.base) on the test's stroke, with the command held over
    each sample interval, integrated interval by interval with scipy's LSODA from
    the rest state (z = 0, y = x(0) = 0, filter at the first command)."""
    from scipy.integrate import solve_ivp
    zeps = 1e-6 * (p["A"] / (p["beta"] + p["gamma"])) ** (1.0 / p["n"])

    def laws(uf):
        return p["alpha_a"] + p["alpha_b"] * uf, p["c0a"] + p["c0b"] * uf, p["c1a"] + p["c1b"] * uf

    def rhs(t, s, c):
        z, y, uf = s
        (x,), (v,) = _random_stroke_reference(np.array([t]), d.provenance)
        alpha, c0, c1 = laws(uf)
        ydot = (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)
        q = v - ydot
        az = math.sqrt(z * z + zeps ** 2)
        zdot = -p["gamma"] * q * math.tanh(q / eps) * az ** (p["n"] - 1) * z - p["beta"] * q * az ** p["n"] + p["A"] * q
        return [zdot, ydot, -p["eta"] * (uf - c)]

    s = np.array([0.0, 0.0, d.command[0]])
    states = [s]
    for k in range(d.n - 1):
        sol = solve_ivp(rhs, (d.t[k], d.t[k + 1]), s, method="LSODA", rtol=1e-11, atol=1e-14,
                        args=(d.command[k],))
        assert sol.success, sol.message
        s = sol.y[:, -1]
        states.append(s)
    z, y, uf = np.array(states).T
    x, v = _random_stroke_reference(d.t, d.provenance)
    alpha, c0, c1 = laws(uf)
    ydot = (alpha * z + c0 * v + p["k0"] * (x - y)) / (c0 + c1)
    return c1 * ydot + p["k1"] * (x - p["x0"])


def test_random_test_force_matches_an_independent_scipy_integration():
    d = syn.random_test("spencer1997", duration=1.0, step=1e-3, stroke_band=(1.0, 5.0),
                       command_band=(1.0, 40.0), rtol=1e-10, atol=1e-12)
    x, v = _random_stroke_reference(d.t, d.provenance)
    np.testing.assert_allclose(d.x, x, rtol=0, atol=1e-13)
    np.testing.assert_allclose(d.v, v, rtol=0, atol=1e-12)
    # the command changes within the test, at every sample: the filter is exercised
    assert d.constant_command is None and np.count_nonzero(np.diff(d.command)) == d.n - 1
    p = load_damper("spencer1997").parameters.valuesdict()
    ref = _spencer_held_command_scipy(d, p)
    span = ref.max() - ref.min()
    assert span > 1000.0
    # measured 1.3e-9 of the span
    assert np.max(np.abs(d.force - ref)) < 1e-7 * span


@pytest.fixture(scope="module")
def random_passive():
    return syn.random_test("passive", duration=4.0, step=1e-3, noise=5.0, seed=3)


def test_random_test_is_deterministic_per_seed():
    kw = dict(duration=2.0, step=1e-3, stroke_band=(1.0, 8.0), command_band=(1.0, 30.0))
    a = syn.random_test("spencer1997", noise=5.0, seed=11, **kw)
    b = syn.random_test("spencer1997", noise=5.0, seed=11, **kw)
    c = syn.random_test("spencer1997", noise=5.0, seed=12, **kw)
    clean = syn.random_test("spencer1997", seed=11, **kw)
    for k in ("t", "x", "v", "force", "command"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not np.allclose(a.x, c.x) and not np.allclose(a.command, c.command)
    assert not np.allclose(a.force, c.force)
    # the noise is its own stream: the clean test has the same stroke and command
    np.testing.assert_array_equal(a.x, clean.x)
    np.testing.assert_array_equal(a.command, clean.command)
    e = a.force - clean.force
    assert e.std() == pytest.approx(5.0, rel=0.06) and abs(e.mean()) < 0.5
    assert a.provenance["seed"] == 11 and a.provenance["noise"] == 5.0
    assert a.name == "random-spencer1997-seed11" and a.source.startswith("synthetic random test: damper 'spencer1997'")


def test_random_test_command_spans_the_damper_range_within_its_band():
    d = syn.random_test("spencer1997", duration=4.0, step=1e-3, seed=5)
    assert d.command_unit == "V"
    # the damper's identified range, 0-2.25 V, reached at both ends and never left
    assert d.command.min() == 0.0 and d.command.max() == pytest.approx(2.25, rel=1e-15)
    assert np.all((d.command >= 0.0) & (d.command <= 2.25))
    e = syn.random_test("spencer1997", duration=4.0, step=1e-3, seed=5, command_range=(0.5, 1.0))
    assert e.command.min() == pytest.approx(0.5) and e.command.max() == pytest.approx(1.0)
    assert e.provenance["command_range"] == (0.5, 1.0)
    _assert_in_band(d.command, d.step, (0.2, 20.0), 0.999)


def _assert_in_band(signal, step, band, fraction):
    """Most of the signal's power (its mean removed) lies on the DFT lines within the band."""
    s = signal[:-1] - signal[:-1].mean()  # n intervals: the lines k / duration
    power = np.abs(np.fft.rfft(s)) ** 2
    f = np.fft.rfftfreq(len(s), step)
    inside = (f >= band[0] - 1e-9) & (f <= band[1] + 1e-9)
    assert power[inside].sum() / power.sum() > fraction
    # and it is spread over the band, not on a few lines: every line carries some
    assert np.all(power[inside] > 1e-3 * power[inside].max())


def test_random_test_stroke_band_rms_and_rest_start(random_passive):
    d = random_passive
    _assert_in_band(d.x, d.step, (0.5, 5.0), 0.99)
    # the stroke starts at rest and is smooth: v is the exact derivative of x
    assert d.x[0] == 0.0 and d.v[0] == 0.0
    mid = 0.5 * (d.v[1:] + d.v[:-1])
    assert np.max(np.abs(np.diff(d.x) / d.step - mid)) < 1e-3 * np.max(np.abs(d.v))
    after = d.t >= d.provenance["fade"]
    assert np.sqrt(np.mean(d.x[after] ** 2)) == pytest.approx(0.004, rel=0.1)
    # a shaker lab's stroke: peak velocity well under 0.5 m/s
    assert 0.05 < np.max(np.abs(d.v)) < 0.5
    # a damper without a command gets none; the dashpot's force is c v plus the noise
    assert d.command_unit == "" and np.all(d.command == 0.0)
    assert np.std(d.force - 1500.0 * d.v) == pytest.approx(5.0, rel=0.06)
    assert d.n == 4001 and d.t[-1] == pytest.approx(4.0) and d.uniform


def test_random_test_default_is_three_kilohertz_for_eight_seconds():
    d = syn.random_test("passive")
    assert d.n == 24001 and d.step == pytest.approx(1 / 3000, rel=1e-9) and d.duration == pytest.approx(8.0)
    assert d.provenance["stroke_band"] == (0.5, 5.0) and d.provenance["command_band"] == (0.2, 20.0)


@pytest.mark.parametrize("kw, match", [
    (dict(duration=0.0), "duration must be a positive number of s"),
    (dict(step=-1e-3), "step must be a positive number of s"),
    (dict(duration=0.01, step=1e-3), "gives 10 intervals; give at least 16"),
    (dict(stroke_rms=0.0), "stroke_rms must be a positive number of m"),
    (dict(stroke_band=5.0), r"stroke_band must be a pair \(lo, hi\)"),
    (dict(stroke_band=(5.0, 1.0)), r"stroke_band must be a pair .* lo < hi, got \(5, 1\)"),
    (dict(stroke_band=(0.0, 1.0)), r"stroke_band\[0\] must be a positive number of Hz"),
    (dict(stroke_band=(1.0, 1.2)), r"stroke_band \(1, 1.2\) Hz holds 2 frequencies .* widen the band"),
    (dict(command_band=(1.0, 500.0)), "command_band: 500 Hz has fewer than 8 samples per period"),
    (dict(command_range=(2.0, 1.0)), r"command_range must be a pair .* lo <= hi, got \(2, 1\)"),
    (dict(command_range=(0.0, math.nan)), r"command_range\[1\] must be a finite number in V"),
    (dict(command_range="0-1"), "command_range must be a pair"),
    (dict(noise=-1.0), "noise must be a standard deviation"),
    (dict(seed=-1), "seed must be an integer >= 0"),
    (dict(name=""), "name must be a non-empty string"),
    (dict(rtol=0.0), r"rtol must be a number in \[1e-14, 1\)"),
    (dict(stroke_rms=5.0), "peak stroke velocity is .* above 100 m/s"),
])
def test_random_test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        syn.random_test("spencer1997", **kw)


def test_random_test_bad_dampers():
    with pytest.raises(TypeError, match="damper must be a Damper"):
        syn.random_test(3)
    with pytest.raises(ValueError, match="takes no command: leave command_range out"):
        syn.random_test("passive", command_range=(0.0, 1.0))
    from mrsuspension.dampers.ideal import IdealActive
    with pytest.raises(ValueError, match="takes a force command"):
        syn.random_test(IdealActive())
    with pytest.warns(RuntimeWarning, match="extrapolation"):
        syn.random_test("spencer1997", duration=0.5, step=1e-3, stroke_band=(2.0, 10.0),
                       command_band=(2.0, 20.0), command_range=(0.0, 3.0))


# -- time-split validation ---------------------------------------------------------------------


def test_split_cuts_one_test_into_first_part_and_rest(random_passive):
    d = random_passive  # 4 s at 1 ms, 4001 samples
    first, rest = d.split(0.75)
    # every sample in exactly one part, in order
    assert first.n + rest.n == d.n
    np.testing.assert_array_equal(np.r_[first.t, rest.t], d.t)
    for k in ("x", "v", "force", "command"):
        np.testing.assert_array_equal(np.r_[getattr(first, k), getattr(rest, k)], getattr(d, k))
    # the cut at 3 s falls on a sample: it opens the rest
    assert first.t[-1] == pytest.approx(2.999) and rest.t[0] == pytest.approx(3.0)
    assert first.n == 3000 and rest.n == 1001
    assert first.provenance["split"] == {"fraction": 0.75, "at": 3.0, "part": "first"}
    assert rest.provenance["split"]["part"] == "rest"
    assert rest.provenance["window"] == (rest.t[0], rest.t[-1])
    assert d.provenance.get("split") is None  # the parent is left as it was
    assert first.source == d.source and rest.command_unit == d.command_unit
    # a cut between samples
    a, b = d.split(0.5001)
    assert a.t[-1] < 0.5001 * 4.0 <= b.t[0] and a.n + b.n == d.n


def test_split_recipe_scores_the_rest_simulated_from_the_start():
    """Fit the first part, predict the rest: the prediction runs over the whole test and
    scores only the rest's samples (skip), so the damper's state at the cut is the one the
    motion before it left, not a rest state."""
    from mrsuspension.identify.fitting import nrmse, predict
    d = syn.random_test("spencer1997", duration=1.0, step=1e-3, stroke_band=(1.0, 5.0),
                       command_band=(1.0, 20.0), noise=5.0)
    first, rest = d.split(0.6)
    whole = predict("spencer1997", d, skip=rest.t[0] - d.t[0])
    force = whole.force[0]
    assert whole.nrmse[d.name] == pytest.approx(nrmse(force[first.n:], rest.force), rel=1e-12)
    # the rest alone, simulated from rest at its first sample, is a different (worse) prediction
    alone = predict("spencer1997", rest)
    assert alone.nrmse[rest.name] > 1.5 * whole.nrmse[d.name]
    # the fit's model of a test holds the command as random_test does: without
    # noise its prediction is the test's force (measured 0.0016 % here)
    clean = syn.random_test("spencer1997", duration=1.0, step=1e-3, stroke_band=(1.0, 5.0),
                           command_band=(1.0, 20.0))
    assert predict("spencer1997", clean).nrmse[clean.name] < 0.01


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.5, math.nan, "0.5", True])
def test_split_refuses_a_bad_fraction(random_passive, fraction):
    with pytest.raises(DatasetError, match=r"split: fraction must be a number with 0 < fraction < 1"):
        random_passive.split(fraction)


def test_split_refuses_a_part_with_fewer_than_two_samples(random_passive):
    with pytest.raises(DatasetError, match=r"split\(0.0001\) at t = 0.0004 s leaves 1 and 4000 samples"):
        random_passive.split(1e-4)


# -- the steady part between the amplitude ramps ---------------------------------------------

#: Measured on the shipped files (the table in Dataset.steady's docstring).
STEADY = {"5mm3Hz0A": (0.634, 3.421), "5mm3Hz0x25A": (0.590, 3.704), "5mm3Hz0x5A": (0.695, 3.644),
          "5mm3Hz0x75A": (0.630, 3.580), "5mm3Hz1A": (0.588, 3.703), "10mm1Hz0A": (1.531, 10.387),
          "10mm1Hz0x25A": (1.131, 9.986), "10mm1Hz0x5A": (1.150, 10.006), "10mm1Hz0x75A": (1.505, 10.361),
          "10mm1Hz1A": (1.239, 10.588)}


def test_steady_part_of_the_shipped_tests(tests):
    assert {d.name for d in tests} == set(STEADY)
    for d in tests:
        t0, t1 = d.steady
        assert (t0, t1) == pytest.approx(STEADY[d.name], abs=1e-9)
        w = d.steady_window()
        assert w.t[0] == t0 and w.t[-1] == t1
        assert w.provenance["steady"] == {"t0": t0, "t1": t1, "tolerance": 0.01}
        # the window is whole cycles at the test's amplitude: from a reversal to a reversal
        assert w.amplitude == pytest.approx(d.amplitude, rel=1e-3)
        assert abs(d.v[d.t == t0][0]) < 0.02 * np.max(np.abs(d.v))
        assert abs(d.v[d.t == t1][0]) < 0.02 * np.max(np.abs(d.v))
        # the ramps are left out: more than a cycle at each end (1.15 to 1.84 cycles, measured)
        period = 1.0 / d.frequency
        assert t0 - d.t[0] > 1.1 * period and d.t[-1] - t1 > 1.1 * period
    # a looser tolerance takes in the last ramp-up peak of 10mm1Hz0A (9.576 mm, 2.6 % short of 9.830)
    d = next(d for d in tests if d.name == "10mm1Hz0A")
    assert d.steady_window(0.03).t[0] == pytest.approx(1.053)
    assert d.steady_window(0.02).t[0] == pytest.approx(1.531)


def _ramped(t, amplitude=0.01, frequency=1.0, ramp=2.1, down_at=8.0):
    """A sine stroke whose envelope rises linearly over ``ramp`` s, holds, and falls from ``down_at``."""
    envelope = np.clip(np.minimum(t / ramp, 1.0 - (t - down_at) / ramp), 0.0, 1.0)
    x = amplitude * envelope * np.sin(2 * math.pi * frequency * t)
    v = np.gradient(x, t)
    return Dataset("ramped", t, x, v, 1500.0 * v, 0.5, "A", "synthetic ramp")


def test_steady_part_of_a_synthetic_ramped_stroke():
    t = np.arange(0, 10101) * 1e-3  # 10.1 s: up over 0-2.1 s, steady to 8 s, down over 8-10.1 s
    d = _ramped(t)
    # reversals at 0.25 + k/2 s; the first at full amplitude (envelope >= 0.99) is 2.25 s,
    # the last 7.75 s (at 8.25 s the envelope is 0.88)
    assert d.steady == pytest.approx((2.25, 7.75), abs=1e-9)
    # a test that stops in mid-ramp (as 10mm1Hz0x75A): the same steady part
    cut = Dataset("cut", t[:9001], d.x[:9001], d.v[:9001], d.force[:9001], 0.5, "A", "cut")
    assert cut.steady == pytest.approx((2.25, 7.75), abs=1e-9)
    # a ramp-up that reaches 99.5 % at a reversal: steady at 1 %, not at 0.1 %
    # (in a ramp the reversal comes a little after the sine's peak: 2.261 s here)
    e = _ramped(t, ramp=2.25 / 0.995)
    assert e.steady[0] == pytest.approx(2.25, abs=0.02)
    assert e.steady_window(0.001).t[0] == pytest.approx(2.75, abs=1e-9)
    # a stroke with no ramp: steady from its first reversal to its last
    s = syn.synthetic("passive", amplitude=0.01, frequency=1.0, cycles=4, step=1e-3)
    assert s.steady == pytest.approx((0.25, 3.75), abs=1e-9)


def test_no_steady_part():
    t = np.arange(0, 5001) * 1e-3
    growing = _ramped(t, ramp=10.0, down_at=20.0)  # the amplitude never holds
    assert growing.steady is None
    with pytest.raises(DatasetError, match=r"synthetic ramp \(ramped\): no steady part: the stroke does not hold "
                                           r"its amplitude \(within 1 %\) over 3 consecutive reversals"):
        growing.steady_window()
    # a random stroke has no steady amplitude either
    assert syn.random_test("passive", duration=4.0, step=1e-3).steady is None
    # less than a cycle
    short = _ramped(t[:801], ramp=1e-9)
    assert short.steady is None


@pytest.mark.parametrize("tolerance", [0.0, 1.0, -0.1, math.nan, "0.01", None])
def test_steady_window_refuses_a_bad_tolerance(tests, tolerance):
    with pytest.raises(DatasetError, match=r"steady_window: tolerance must be a number with 0 < tolerance < 1"):
        tests[0].steady_window(tolerance)


# -- units that cannot be true: warned about, naming the file and the factor ----------------

def _written(path: Path, header: str, columns) -> Path:
    with open(path, "w") as fh:
        fh.write(header + "\n")
        np.savetxt(fh, np.column_stack(columns), delimiter=",", fmt="%.10g")
    return path


def _data_warnings(path: Path) -> list[str]:
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds.read(path, command=0.5, command_unit="A")
    return [str(w.message) for w in caught if issubclass(w.category, ds.DataWarning)]


@pytest.fixture(scope="module")
def measured(tests):
    return tests[0]  # 5 mm at 3 Hz, 1 ms steps, v given by the rig


def test_true_units_raise_no_warning(tmp_path, measured, tests):
    d = measured
    assert _data_warnings(_written(tmp_path / "si.csv", "t [s],x [m],v [m/s],force [N]", [d.t, d.x, d.v, d.force])) == []
    assert _data_warnings(_written(tmp_path / "mm.csv", "t [s],x [mm],v [mm/s],force [kN]",
                                   [d.t, 1e3 * d.x, 1e3 * d.v, 1e-3 * d.force])) == []
    # a random-excitation test (no single frequency) and a derived v
    r = syn.random_test("spencer1997", noise=5.0, seed=1, duration=2.0)
    assert _data_warnings(_written(tmp_path / "random.csv", "t [s],x [m],force [N]", [r.t, r.x, r.force])) == []
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", ds.DataWarning)
        ds.sine_tests()  # the ten shipped tests


@pytest.mark.parametrize("header, scale, factor", [
    ("t [s],x [mm],v [m/s],force [N]", (1, 1, 1), "1e+03"),       # x stored in m, labelled mm
    ("t [s],x [m],v [m/s],force [N]", (1, 1e3, 1), "0.001"),       # x stored in mm, labelled m
    ("t [s],x [cm],v [m/s],force [N]", (1, 1, 1), "100"),          # x stored in m, labelled cm
    ("t [s],x [m],v [m/s],force [N]", (1e-9, 1, 1), "1e-09"),      # t in ns labelled s
])
def test_v_against_dx_dt_names_the_file_and_the_factor(tmp_path, measured, header, scale, factor):
    d = measured
    st, sx, sv = scale
    f = _written(tmp_path / "test.csv", header, [st * d.t, sx * d.x, sv * d.v, d.force])
    found = [w for w in _data_warnings(f) if "times dx/dt" in w]
    assert len(found) == 1, _data_warnings(f)
    assert found[0].startswith(f"{f}: v is {factor} times dx/dt of x"), found[0]


def test_a_velocity_of_the_other_sign_is_warned_about(tmp_path, measured):
    d = measured
    f = _written(tmp_path / "sign.csv", "t [s],x [m],v [m/s],force [N]", [d.t, d.x, -d.v, d.force])
    assert any("runs against dx/dt" in w and str(f) in w for w in _data_warnings(f))


def test_a_filtered_velocity_channel_is_not_a_unit_error(tmp_path, measured):
    """A rig's velocity channel, noisy and lagging by 2 ms, is within the
    ratio range: no warning."""
    d = measured
    rng = np.random.default_rng(3)
    lagged = np.interp(d.t - 2e-3, d.t, d.v) + rng.normal(0.0, 0.003, d.n)
    f = _written(tmp_path / "rig.csv", "t [s],x [m],v [m/s],force [N]", [d.t, d.x, lagged, d.force])
    assert _data_warnings(f) == []


@pytest.mark.parametrize("header, scale, words", [
    ("t [s],x [m],force [N]", (1e-9, 1), ["peak speed", "Hz", "sample step of 1e-12 s"]),   # t in ns labelled s
    ("t [s],x [m],force [N]", (1e3, 1), ["sample step of 1 s"]),                             # t in ms labelled s
    ("t [s],x [m],force [N]", (1, 1e3), ["stroke of 9.1 m", "peak speed"]),                   # x in mm labelled m
    ("t [s],x [mm],force [N]", (1, 1e6), ["stroke of 9.1 m"]),                                # x in um labelled mm
])
def test_implausible_speeds_strokes_frequencies_and_steps_are_warned_about(tmp_path, measured, header, scale,
                                                                            words):
    d = measured
    st, sx = scale
    f = _written(tmp_path / "odd.csv", header, [st * d.t, sx * d.x, d.force])
    found = [w for w in _data_warnings(f) if "implausible for a damper test" in w]
    assert len(found) == 1 and found[0].startswith(f"{f}: "), _data_warnings(f)
    for w in words:
        assert w in found[0], found[0]


def test_the_plausible_ranges_hold_what_damper_tests_have():
    """The thresholds against the shipped tests and the textbook ranges they
    are reasoned from (rig tests below 2 m/s, strokes below 0.5 m, 0.1 to
    20 Hz, 1 kHz to 10 kHz sampling), each with at least a factor of 5 to
    spare, and a unit error (a factor of 10) outside the velocity ratio."""
    assert ds.MAX_TEST_SPEED >= 5 * 2.0 and ds.MAX_TEST_STROKE >= 2 * 0.5 and ds.MAX_TEST_FREQUENCY >= 5 * 20
    lo, hi = ds.TEST_STEP_RANGE
    assert lo <= 1e-4 / 5 and hi >= 5 * 1e-3 * 10
    rlo, rhi = ds.VELOCITY_RATIO
    assert 0.1 < rlo < 1 < rhi < 10


# -- memory: reading holds a small multiple of the values -----------------------------------

def _long_test(path: Path, rows: int) -> Path:
    t = np.arange(rows) * 1e-3
    x = 5.0 * np.sin(2 * np.pi * t)
    v = 10 * np.pi * np.cos(2 * np.pi * t)
    force = 800 * np.tanh(v / 10) + np.random.default_rng(0).normal(0.0, 5.0, rows)
    return _written(path, "t [s],x [mm],v [mm/s],force [N],command [A]", [t, x, v, force, np.full(rows, 0.5)])


def test_reading_a_test_holds_a_small_multiple_of_its_values(tmp_path):
    """100 000 rows of five columns (4 MB of float64): the peak of what
    reading allocates (tracemalloc, which numpy reports to) within 3 times
    the values; the lines read as strings first took 9 times."""
    import tracemalloc
    rows = 100_000
    f = _long_test(tmp_path / "long.csv", rows)
    tracemalloc.start()
    try:
        d = ds.read(f)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert d.n == rows and d.x[1] == pytest.approx(5e-3 * math.sin(2e-3 * math.pi))
    values = rows * 5 * 8
    assert peak <= 3 * values, peak / values
    assert 3 * 8 <= ds.READ_BYTES_PER_VALUE  # the refusal's estimate is not below it


def test_a_file_too_large_for_the_memory_is_refused_before_parsing(tmp_path, monkeypatch):
    from mrsuspension import checks
    f = _long_test(tmp_path / "long.csv", 5000)
    monkeypatch.setattr(checks, "available_memory", lambda: 5000 * 5 * ds.READ_BYTES_PER_VALUE / 2)

    def no_parsing(*args, **kwargs):
        raise AssertionError("parsing started before the estimate was checked")
    monkeypatch.setattr(np, "loadtxt", no_parsing)
    with pytest.raises(MemoryError, match=f"reading {f}.*5001 lines of 5 values.*GB"):
        ds.read(f)
    monkeypatch.setattr(checks, "available_memory", lambda: 5000 * 5 * ds.READ_BYTES_PER_VALUE * 2)
    monkeypatch.undo()
    assert ds.read(f).n == 5000


def test_line_numbers_in_messages_count_blank_lines(tmp_path):
    """Rows are not kept with their line numbers; a message still names the
    file's line (blank lines included)."""
    text = "t [s],x [mm],force [N]\n\n0,0,1\n   \n0.001,1,2\n0.001,2,3\n"
    with pytest.raises(DatasetError, match=r"line 5 \(t = 0.001 s\)? ?and line 6|line 5 and line 6"):
        ds.read(write(tmp_path / "dup.csv", text), command=0.0, command_unit="A")
    bad = "t [s],x [mm],force [N]\n0,0,1\n\n0.001,x,2\n"
    with pytest.raises(DatasetError, match="line 4: x is 'x', not a number"):
        ds.read(write(tmp_path / "bad.csv", bad), command=0.0, command_unit="A")
