import csv
import errno
import io
import json
import os
import tracemalloc
import zipfile

import numpy as np
import pytest

from mrsuspension import fileio
from mrsuspension.fileio import (
    TABLE_SUFFIXES, OutputExistsError, OutputFolderError, OutputPathError, check_output, check_outputs,
    check_writable, free_path, outputs, table_format, write_atomic, write_csv, write_json, write_npz,
    write_simulation_json, write_table,
)


def names(folder):
    return sorted(p.name for p in folder.iterdir())


# -- compatibility of the old API --------------------------------------------


def test_write_atomic_does_not_clobber(tmp_path):
    f = tmp_path / "a.txt"
    write_atomic(f, b"one")
    with pytest.raises(FileExistsError, match="exists"):
        write_atomic(f, b"two")
    assert f.read_bytes() == b"one"
    write_atomic(f, b"three", overwrite=True)
    assert f.read_bytes() == b"three"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temporary left behind


def test_written_file_has_the_usual_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        f = write_atomic(tmp_path / "m.txt", b"x")
        assert f.stat().st_mode & 0o777 == 0o644
        with outputs() as out:
            with out.open(tmp_path / "n.txt") as fh:
                fh.write(b"y")
        assert (tmp_path / "n.txt").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(umask)


def test_write_json_rejects_nan_and_writes_null_free_json(tmp_path):
    write_json(tmp_path / "ok.json", {"a": [1.0, None]})
    assert json.loads((tmp_path / "ok.json").read_text()) == {"a": [1.0, None]}
    with pytest.raises(ValueError):
        write_json(tmp_path / "bad.json", {"a": float("nan")})
    assert not (tmp_path / "bad.json").exists()


def test_check_writable_and_free_path(tmp_path):
    (tmp_path / "s.png").write_bytes(b"")
    with pytest.raises(FileExistsError):
        check_writable(tmp_path / "s.png")
    assert check_writable(tmp_path / "s.png", overwrite=True)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_writable(tmp_path / "nope" / "x.json")
    assert free_path("s", ".png", tmp_path).name == "s-1.png"
    os.symlink(tmp_path / "missing", tmp_path / "s-1.png")  # dangling: writing there would fail
    assert free_path("s", ".png", tmp_path).name == "s-2.png"


# -- up-front checks ---------------------------------------------------------


@pytest.mark.parametrize("overwrite", [False, True])
def test_check_refuses_an_existing_folder(tmp_path, overwrite):
    with pytest.raises(OutputPathError, match=r"^--json .*: is an existing folder; give a file name"):
        check_output(tmp_path, "--json", overwrite)
    (tmp_path / "target").mkdir()
    os.symlink(tmp_path / "target", tmp_path / "link")
    with pytest.raises(OutputPathError, match="is an existing folder"):
        check_output(tmp_path / "link", "--json", overwrite)


@pytest.mark.parametrize("path", ["", b""])
def test_check_refuses_an_empty_path(path):
    with pytest.raises(OutputPathError, match=r"^--plot: the path is empty; give a file name"):
        check_output(path, "--plot")


@pytest.mark.parametrize("text", ["newdir/", ".", ".."])
def test_check_refuses_a_path_naming_a_folder(tmp_path, monkeypatch, text):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputPathError, match=r"^--json .*: (names a folder|is an existing folder)"):
        check_output(text, "--json")


def test_check_refuses_an_existing_file_unless_overwrite(tmp_path):
    f = tmp_path / "out.json"
    f.write_text("mine")
    with pytest.raises(OutputExistsError, match=r"^--json .*out\.json: the file exists.*--overwrite") as info:
        check_output(f, "--json")
    assert isinstance(info.value, FileExistsError) and isinstance(info.value, ValueError)
    assert check_output(f, "--json", overwrite=True) == f
    assert f.read_text() == "mine"
    os.symlink(tmp_path / "gone", tmp_path / "dangling.json")  # a name that exists, to nothing
    with pytest.raises(OutputExistsError):
        check_output(tmp_path / "dangling.json", "--json")
    assert check_output(tmp_path / "dangling.json", "--json", overwrite=True)


def test_check_refuses_a_missing_or_false_folder(tmp_path):
    with pytest.raises(OutputFolderError, match=r"^--json .*: the folder .*nope does not exist") as info:
        check_output(tmp_path / "nope" / "x.json", "--json")
    assert isinstance(info.value, FileNotFoundError)
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputPathError, match="is a file, not a folder"):
        check_output(tmp_path / "file" / "x.json", "--json")


@pytest.mark.parametrize("path", ["/proc/x.png", "/proc/sys/x.png", "/sys/x.png"])
def test_check_refuses_a_folder_where_no_file_can_be_created(path):
    # permission bits do not stop root; these folders refuse new files to anyone
    with pytest.raises(OutputPathError, match=r"^--plot .*x\.png: cannot create a file in the folder /"):
        check_output(path, "--plot")


def test_check_follows_what_the_file_system_really_allows(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        try:  # root may still write here, another user may not: the check must agree either way
            (folder / "probe").write_bytes(b"")
            (folder / "probe").unlink()
            writable = True
        except PermissionError:
            writable = False
        if writable:
            assert check_output(folder / "x.csv", "--table") == folder / "x.csv"
        else:
            with pytest.raises(OutputPathError, match="cannot create a file"):
                check_output(folder / "x.csv", "--table")
        assert names(folder) == []  # the probe removes itself
    finally:
        folder.chmod(0o755)


def test_check_refuses_names_and_paths_too_long(tmp_path):
    with pytest.raises(OutputPathError, match=r"^--json .*: the file name is 305 bytes long; .* at most 255"):
        check_output(tmp_path / ("a" * 300 + ".json"), "--json")
    deep = tmp_path.joinpath(*["d" * 250] * 20, "x.json")  # over PATH_MAX
    with pytest.raises(OutputPathError, match="too long"):
        check_output(deep, "--json")
    # a name near the limit is fine: the temporary names beside it are shorter
    ok = check_output(tmp_path / ("b" * 250 + ".json"), "--json")
    write_atomic(ok, b"{}")
    assert names(tmp_path) == [ok.name]


def test_check_refuses_odd_values_and_devices():
    with pytest.raises(OutputPathError, match="^--json: expected a file path"):
        check_output(42, "--json")
    with pytest.raises(OutputPathError, match="NUL character"):
        check_output("a\0b.json", "--json")
    with pytest.raises(OutputPathError, match="not a regular file"):
        check_output("/dev/null", "--json", overwrite=True)


def test_check_leaves_nothing_behind(tmp_path):
    assert check_output(tmp_path / "x.json", "--json") == tmp_path / "x.json"
    assert names(tmp_path) == []


def test_check_suffixes_and_table_format(tmp_path):
    with pytest.raises(OutputPathError, match=r"^--table .*x\.txt: the format comes from the suffix, "
                                              r"one of \.csv, \.npz \(got \.txt\)"):
        check_output(tmp_path / "x.txt", "--table", suffixes=TABLE_SUFFIXES)
    with pytest.raises(OutputPathError, match=r"one of \.csv, \.npz \(got none\)"):
        table_format("noext", "--table")
    assert check_output(tmp_path / "X.CSV", "--table", suffixes=TABLE_SUFFIXES)
    assert table_format("a.CSV") == "csv" and table_format(tmp_path / "b.npz") == "npz"


def test_check_outputs_refuses_one_file_under_two_labels(tmp_path):
    a = tmp_path / "a.json"
    (tmp_path / "sub").mkdir()
    with pytest.raises(OutputPathError, match=r"^--json .*a\.json and --plot .* name the same file"):
        check_outputs({"--json": a, "--plot": tmp_path / "sub" / ".." / "a.json"})
    os.symlink(a, tmp_path / "ln.json")  # to a file not yet written
    with pytest.raises(OutputPathError, match="name the same file"):
        check_outputs({"--json": a, "--plot": tmp_path / "ln.json"}, overwrite=True)
    a.write_text("x")
    os.link(a, tmp_path / "hard.json")
    with pytest.raises(OutputPathError, match="name the same file"):
        check_outputs({"--json": a, "--table": tmp_path / "hard.json"}, overwrite=True)


def test_check_outputs_checks_each_and_skips_none(tmp_path):
    got = check_outputs({"--json": tmp_path / "a.json", "--plot": None, "--table": tmp_path / "a.csv"},
                        suffixes={"--table": TABLE_SUFFIXES})
    assert got == {"--json": tmp_path / "a.json", "--table": tmp_path / "a.csv"}
    with pytest.raises(OutputPathError, match="^--plot: the path is empty"):
        check_outputs({"--json": tmp_path / "a.json", "--plot": ""})
    with pytest.raises(OutputPathError, match=r"^--table .*: the format comes from the suffix"):
        check_outputs({"--table": tmp_path / "a.png"}, suffixes={"--table": TABLE_SUFFIXES})
    with pytest.raises(OutputPathError, match="^--plot /proc/x.png: cannot create"):
        check_outputs({"--json": tmp_path / "ok.json", "--plot": "/proc/x.png"})
    assert names(tmp_path) == []


# -- transactions ------------------------------------------------------------


def test_outputs_places_every_file_at_the_end(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    with outputs() as out:
        with out.open(a) as fh:
            fh.write(b"alpha")
        out.write_bytes(b, memoryview(b"beta"))
        assert not a.exists() and not b.exists()  # nothing in place before the end
    assert a.read_bytes() == b"alpha" and b.read_bytes() == b"beta"
    assert names(tmp_path) == ["a.bin", "b.bin"]


def test_a_failure_in_the_block_leaves_nothing(tmp_path):
    old = tmp_path / "old.bin"
    old.write_bytes(b"old")
    with pytest.raises(ZeroDivisionError):
        with outputs(overwrite=True) as out:
            out.write_bytes(tmp_path / "a.bin", b"a")
            out.write_bytes(old, b"new")
            with out.open(tmp_path / "b.bin") as fh:
                fh.write(b"half")
                1 / 0
    assert names(tmp_path) == ["old.bin"]
    assert old.read_bytes() == b"old"


def test_a_caught_failure_still_places_nothing(tmp_path):
    with pytest.raises(RuntimeError, match=r"b\.bin was not completely written, so no output was placed"):
        with outputs() as out:
            out.write_bytes(tmp_path / "a.bin", b"a")
            try:
                with out.open(tmp_path / "b.bin") as fh:
                    fh.write(b"half")
                    raise OSError(errno.ENOSPC, "No space left on device")
            except OSError:
                pass
    assert names(tmp_path) == []


def test_a_file_that_cannot_be_opened_stops_the_others(tmp_path):
    with pytest.raises(RuntimeError, match="was not completely written"):
        with outputs() as out:
            out.write_bytes(tmp_path / "a.bin", b"a")
            with pytest.raises(FileNotFoundError):
                out.write_bytes(tmp_path / "nope" / "b.bin", b"b")
    assert names(tmp_path) == []


def test_a_failure_placing_the_second_file_undoes_the_first(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    a.write_bytes(b"a old")
    with pytest.raises(IsADirectoryError):
        with outputs(overwrite=True) as out:
            out.write_bytes(a, b"a new")
            out.write_bytes(b, b"b new")
            b.mkdir()  # appears after the up-front checks
    assert a.read_bytes() == b"a old"
    assert b.is_dir() and names(b) == []
    assert names(tmp_path) == ["a.bin", "b.bin"]  # no temporary or backup left


def test_a_file_created_meanwhile_is_not_clobbered_and_undoes_the_others(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    with pytest.raises(FileExistsError, match=r"b\.bin exists; pass overwrite"):
        with outputs() as out:
            out.write_bytes(a, b"a new")
            out.write_bytes(b, b"b new")
            b.write_bytes(b"someone else's")
    assert not a.exists()
    assert b.read_bytes() == b"someone else's"
    assert names(tmp_path) == ["b.bin"]


def test_a_failed_replace_restores_every_replaced_file(tmp_path, monkeypatch):
    files = [tmp_path / f"{k}.bin" for k in "abc"]
    for f in files:
        f.write_bytes(b"old " + f.name.encode())
    real_replace, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 3 and str(dst).endswith("c.bin"):
            raise OSError(errno.EIO, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError, match="Input/output error"):
        with outputs(overwrite=True) as out:
            for f in files:
                out.write_bytes(f, b"new")
    assert [f.read_bytes() for f in files] == [b"old a.bin", b"old b.bin", b"old c.bin"]
    assert names(tmp_path) == ["a.bin", "b.bin", "c.bin"]


@pytest.mark.parametrize("overwrite", [False, True])
def test_without_hard_links_the_rename_fallback_keeps_the_promises(tmp_path, monkeypatch, overwrite):
    def no_link(*args, **kw):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    b.write_bytes(b"b old")
    with pytest.raises(FileExistsError if not overwrite else IsADirectoryError):
        with outputs(overwrite) as out:
            out.write_bytes(a, b"a new")
            out.write_bytes(b, b"b new")
            out.write_bytes(tmp_path / "c", b"c new")
            if overwrite:
                (tmp_path / "c").mkdir()
    assert not a.exists() and b.read_bytes() == b"b old"
    write_atomic(a, b"a")
    with pytest.raises(FileExistsError):
        write_atomic(a, b"again")
    assert a.read_bytes() == b"a"
    write_atomic(b, b"b new", overwrite=True)
    assert b.read_bytes() == b"b new"
    assert names(tmp_path) == ["a.bin", "b.bin"] + (["c"] if overwrite else [])


def test_overwrite_keeps_a_replaced_symlink_on_undo(tmp_path):
    real = tmp_path / "real.bin"
    real.write_bytes(b"real")
    link = tmp_path / "link.bin"
    os.symlink(real, link)
    with pytest.raises(IsADirectoryError):
        with outputs(overwrite=True) as out:
            out.write_bytes(link, b"new")
            out.write_bytes(tmp_path / "d", b"x")
            (tmp_path / "d").mkdir()
    assert link.is_symlink() and link.read_bytes() == b"real"


def test_outputs_refuses_misuse(tmp_path):
    with outputs() as out:
        out.write_bytes(tmp_path / "a.bin", b"a")
        with pytest.raises(ValueError, match="already written in this transaction"):
            out.write_bytes(tmp_path / "sub" / ".." / "a.bin", b"b")
    with pytest.raises(RuntimeError, match="already committed"):
        out.write_bytes(tmp_path / "c.bin", b"c")
    assert names(tmp_path) == ["a.bin"]


# -- streaming writers -------------------------------------------------------


def _columns(n=1000, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    z[:4] = [0.0, -0.0, 5e-324, np.finfo(float).max]
    return [("t", "s", 1e-3 * np.arange(n)), ("z_b", "m", z), ("command", "V", rng.uniform(0, 2, n)),
            ("ratio", "", rng.random(n)), ("step", "", np.arange(n, dtype=np.int64) - 3),
            ("on", "", np.arange(n) % 3 == 0)]


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(fileio, "BLOCK", 17)  # many blocks and a partial last one, cheaply


def _bits_equal(a, b):
    return np.array_equal(np.asarray(a, dtype=float).view(np.int64), np.asarray(b, dtype=float).view(np.int64))


def test_csv_round_trips_exactly(small_blocks):
    cols = _columns(100)
    cols[1][2][10:13] = [np.nan, np.inf, -np.inf]
    fh = io.BytesIO()
    write_csv(fh, cols)
    text = fh.getvalue().decode("ascii")
    assert text.splitlines()[0] == "t [s],z_b [m],command [V],ratio,step,on"
    rows = list(csv.reader(io.StringIO(text)))
    assert len(rows) == 101 and all(len(r) == 6 for r in rows)
    for k, (_, _, values) in enumerate(cols[:4]):
        assert _bits_equal([float(r[k]) for r in rows[1:]], values)
    assert [int(r[4]) for r in rows[1:]] == cols[4][2].tolist()
    assert [int(r[5]) for r in rows[1:]] == cols[5][2].astype(int).tolist()
    assert rows[11][1:2] == ["nan"] and rows[12][1:2] == ["inf"] and rows[13][1:2] == ["-inf"]
    table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    assert _bits_equal(table[:, 1][~np.isnan(table[:, 1])], cols[1][2][~np.isnan(cols[1][2])])


def test_csv_header_is_quoted_only_when_needed():
    fh = io.BytesIO()
    write_csv(fh, [("a,b", "N", [1.0]), ('say "x"', "", [2.0]), ("acc", "m/s²", [3.0])])
    header = next(csv.reader(io.StringIO(fh.getvalue().decode("utf-8"))))
    assert header == ["a,b [N]", 'say "x"', "acc [m/s²]"]


def test_npz_round_trips_exactly(tmp_path):
    cols = _columns(1000)
    cols.append(("strided", "m", np.arange(40.0)[::2].repeat(50)[:1000]))
    with outputs() as out:
        with out.open(tmp_path / "r.npz") as fh:
            write_npz(fh, cols)
    with np.load(tmp_path / "r.npz") as data:  # allow_pickle=False: no pickles inside
        assert data.files == [n for n, _, _ in cols] + ["units"]
        for name, _, values in cols:
            assert data[name].dtype == np.asarray(values).dtype
            assert np.array_equal(data[name], values)
        assert dict(data["units"].tolist()) == {n: u for n, u, _ in cols}
    with zipfile.ZipFile(tmp_path / "r.npz") as zf:
        assert zf.testzip() is None


def test_write_table_follows_the_suffix(tmp_path):
    cols = _columns(10)
    with outputs() as out:
        for name in ("a.csv", "b.NPZ"):
            with out.open(tmp_path / name) as fh:
                write_table(fh, tmp_path / name, cols)
    assert (tmp_path / "a.csv").read_text().startswith("t [s],")
    assert np.array_equal(np.load(tmp_path / "b.NPZ")["z_b"], cols[1][2])
    with pytest.raises(OutputPathError, match=r"^--table c\.txt: the format comes from the suffix, one of"):
        write_table(io.BytesIO(), "c.txt", cols, "--table")


@pytest.mark.parametrize("columns, message", [
    ([], "at least one"),
    ([("a", "m", [1.0]), ("b", "m", [1.0, 2.0])], "column 'b' has 2 samples; column 'a' has 1"),
    ([("a", "m", [[1.0]])], r"column 'a': expected a 1-D array of real numbers, got shape \(1, 1\)"),
    ([("a", "m", [1j])], "column 'a': expected a 1-D array of real numbers"),
    ([("a", "m", ["x"])], "column 'a': expected a 1-D array of real numbers"),
    ([("a", "m", [1.0]), ("a", "s", [2.0])], "column 'a': the name is used twice"),
    ([("", "m", [1.0])], r"columns\[0\]: the name must be a non-empty str"),
    ([("a", 3, [1.0])], "column 'a': the unit must be a str"),
    ([("a", [1.0])], r"columns\[0\]: expected a \(name, unit, array\) triple"),
])
@pytest.mark.parametrize("writer", [write_csv, write_npz])
def test_table_writers_refuse_bad_columns_before_writing(writer, columns, message):
    fh = io.BytesIO()
    with pytest.raises(ValueError, match=message):
        writer(fh, columns)
    assert fh.getvalue() == b""


def test_npz_refuses_a_column_named_units():
    with pytest.raises(ValueError, match="column 'units': the name is taken"):
        write_npz(io.BytesIO(), [("units", "", [1.0])])


def _result(n=200):
    cols = _columns(n)
    t = cols[0][2]
    signals = {name: values for name, _, values in cols[1:]}
    units = {name: unit for name, unit, _ in cols}
    metrics = {"rms_body_acceleration": 0.1 + 0.2, "settling_time": np.float64(3), "count": 7}
    return metrics, units, t, signals


@pytest.mark.parametrize("compiled", [True, False], ids=["orjson", "repr"])
def test_json_is_what_json_dumps_writes(small_blocks, compiled, monkeypatch):
    import mrsuspension.fileio as fileio
    if not compiled:
        monkeypatch.setattr(fileio, "_orjson", None)  # the pure-Python fallback
    metrics, units, t, signals = _result()
    fh = io.BytesIO()
    write_simulation_json(fh, metrics, units, t, signals)
    expected = {"metrics": {k: float(v) for k, v in metrics.items()}, "units": units, "t": t.tolist(),
                "signals": {k: v.tolist() for k, v in signals.items()}}
    if not compiled:
        assert fh.getvalue() == json.dumps(expected, allow_nan=False).encode()
    back = json.loads(fh.getvalue())
    assert back == expected
    assert _bits_equal(back["t"], t)
    for name, values in signals.items():
        assert _bits_equal(back["signals"][name], values)
    assert back["signals"]["on"][:4] == [True, False, False, True]


def test_json_writes_null_for_nan_and_is_strict(small_blocks):
    metrics, units, t, signals = _result(50)
    metrics.update(overshoot=float("nan"), peak=np.inf, missing=None)
    signals["z_b"][[3, 30]] = [np.nan, -np.inf]
    fh = io.BytesIO()
    write_simulation_json(fh, metrics, units, t, signals)
    back = json.loads(fh.getvalue(), parse_constant=lambda c: pytest.fail(f"{c} is not strict JSON"))
    assert back["metrics"]["overshoot"] is None and back["metrics"]["peak"] is None
    assert back["metrics"]["missing"] is None
    assert back["signals"]["z_b"][3] is None and back["signals"]["z_b"][30] is None
    assert back["signals"]["z_b"][4] == signals["z_b"][4]


def test_json_of_empty_arrays():
    fh = io.BytesIO()
    write_simulation_json(fh, {}, {}, np.array([]), {"x": np.array([])})
    assert json.loads(fh.getvalue()) == {"metrics": {}, "units": {}, "t": [], "signals": {"x": []}}


@pytest.mark.parametrize("change, message", [
    (lambda m, s: s.update(z_b=np.zeros(3)), r"signals\['z_b'\]: has 3 samples, t has 200"),
    (lambda m, s: s.update(z_b=np.zeros((200, 2))), r"signals\['z_b'\]: expected a 1-D array"),
    (lambda m, s: m.update(bad="fast"), r"metrics\['bad'\]: expected a number or None"),
])
def test_json_refuses_bad_input_before_writing(change, message):
    metrics, units, t, signals = _result()
    change(metrics, signals)
    fh = io.BytesIO()
    with pytest.raises(ValueError, match=message):
        write_simulation_json(fh, metrics, units, t, signals)
    assert fh.getvalue() == b""


# -- memory ------------------------------------------------------------------


class _Sink(io.RawIOBase):
    """A write-only file that keeps only a count, so the test measures the writer."""

    def __init__(self):
        self.size = 0

    def writable(self):
        return True

    def write(self, b):
        self.size += len(b)
        return len(b)


def _traced_peak(write):
    tracemalloc.start()
    try:
        write()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


N = 2_000_000


@pytest.fixture(scope="module")
def big():
    rng = np.random.default_rng(7)
    return [(f"x{k}", "m", rng.standard_normal(N)) for k in range(10)]


def test_npz_of_two_million_samples_by_ten_columns_stays_small(tmp_path, big):
    with open(tmp_path / "big.npz", "wb") as fh:  # a seekable file, as from outputs()
        peak = _traced_peak(lambda: write_npz(fh, big))
    assert peak < 30e6, f"peak {peak / 1e6:.1f} MB traced"
    assert (tmp_path / "big.npz").stat().st_size > N * 10 * 8


# tracemalloc makes formatting several times slower: 2 million samples of one
# column keep these tests to seconds, and still catch any whole-run list
# (2e6 floats are 64 MB) or string (over 30 MB); the writers hold one block
# at a time whatever the number of columns.
def test_csv_of_two_million_samples_stays_small(big):
    sink = _Sink()
    peak = _traced_peak(lambda: write_csv(sink, big[:1]))
    assert peak < 30e6, f"peak {peak / 1e6:.1f} MB traced"
    assert sink.size > N * 18


def test_json_of_two_million_samples_stays_small(big):
    sink = _Sink()
    peak = _traced_peak(lambda: write_simulation_json(sink, {"m": 1.0}, {"t": "s"}, big[0][2], {}))
    assert peak < 30e6, f"peak {peak / 1e6:.1f} MB traced"
    assert sink.size > N * 18


@pytest.mark.parametrize("compiled", [True, False], ids=["orjson", "repr"])
def test_csv_of_float64_columns_round_trips_exactly(compiled, monkeypatch):
    """The compiled formatting of float64 rows reads back bit for bit; a block
    holding NaN or Inf is written by the fallback (nan, inf)."""
    import mrsuspension.fileio as fileio
    if not compiled:
        monkeypatch.setattr(fileio, "_orjson", None)
    monkeypatch.setattr(fileio, "BLOCK", 60)  # several blocks
    rng = np.random.default_rng(0)
    a = rng.normal(size=100) * 10.0 ** rng.integers(-12, 12, size=100)
    b = rng.random(100)
    b[70] = np.nan
    c = np.arange(100) * 1e-3
    fh = io.BytesIO()
    write_csv(fh, [("t", "s", c), ("a", "m", a), ("b", "", b)])
    lines = fh.getvalue().decode().splitlines()
    assert lines[0] == "t [s],a [m],b" and len(lines) == 101
    back = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert _bits_equal(back[:, 0], c) and _bits_equal(back[:, 1], a)
    assert np.isnan(back[70, 2]) and _bits_equal(np.delete(back[:, 2], 70), np.delete(b, 70))


def test_a_transactions_folders_are_removed_unless_it_commits(tmp_path):
    """Folders made for a transaction's files go when it does not commit,
    innermost first and only those it created; they stay when it commits."""
    from mrsuspension.fileio import outputs
    kept = tmp_path / "kept"
    kept.mkdir()
    with pytest.raises(RuntimeError, match="planted"):
        with outputs() as out:
            out.mkdir(kept / "a" / "b")
            out.write_bytes(kept / "a" / "b" / "x.txt", b"x")
            raise RuntimeError("planted")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["kept"]
    with outputs() as out:
        out.mkdir(kept / "a" / "b")
        out.write_bytes(kept / "a" / "b" / "x.txt", b"x")
    assert (kept / "a" / "b" / "x.txt").read_bytes() == b"x"
