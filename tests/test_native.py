"""Tests of mrsuspension.simulation.native: CasADi functions compiled to machine code,
cached on disk, loaded back as ``casadi.external``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import warnings

import casadi as ca
import numpy as np
import pytest

from mrsuspension.simulation import native as nat
from mrsuspension.simulation.native import cache_dir, native, native_available

_AMBIENT_CC = os.environ.get("CC", "cc")


@pytest.fixture
def clean(monkeypatch, tmp_path):
    """An empty private cache, and native()'s in-process state reset: no test
    sees another's loaded libraries or its warning, and none touches the
    user's cache."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("MRSUSPENSION_CACHE", str(cache))
    monkeypatch.setattr(nat, "_loaded", {})
    monkeypatch.setattr(nat, "_failed_once", False)
    monkeypatch.setattr(nat, "_failed", set())
    return cache


@pytest.fixture
def compiler(clean):
    """As ``clean``, for tests that compile: skipped without a C compiler."""
    if not native_available():
        pytest.skip("no C compiler (or MRSUSPENSION_NATIVE=0): nothing is compiled")
    return clean


def _script(path, body):
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return str(path)


# the source text of a model, so that a child process builds the identical
# function from scratch (new symbols, same graph)
_SX_SOURCE = """
def build():
    x, y, k = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2), ca.SX.sym("k")
    a = ca.sin(x) * ca.exp(-k * x) + ca.sqrt(1 + x ** 2)
    b = ca.mtimes(y, y.T) / (1 + k ** 2) + ca.atan2(y, k)
    c = ca.vertcat(ca.sumsqr(x) * ca.log(1 + k ** 2), ca.fmax(x[0], x[1]) * ca.fabs(y[1, 0]))
    return ca.Function("sx_model", [x, y, k], [a, b, ca.diag(x), c], ["x", "y", "k"], ["a", "b", "d", "c"])
"""
_NAMESPACE: dict = {"ca": ca}
exec(_SX_SOURCE, _NAMESPACE)
_sx_model = _NAMESPACE["build"]


def _mx_with_rootfinder():
    """An MX graph around a fast_newton solve of z^3 + a z = q (one real root
    for a > 0), as fixed_step's stages are."""
    z, a, q = ca.SX.sym("z"), ca.SX.sym("a"), ca.SX.sym("q")
    G = ca.Function("G", [z, a, q], [z ** 3 + a * z - q])
    solve = ca.rootfinder("cubic", "fast_newton", G, {"abstol": 1e-14, "max_iter": 60})
    A, Q = ca.MX.sym("A"), ca.MX.sym("Q", 2)
    r0, r1 = solve(Q[0], A, Q[0]), solve(Q[1], A, Q[1])
    return ca.Function("mx_model", [A, Q], [ca.vertcat(r0, r1) * A, ca.sin(r0) + Q[1]], ["a", "q"], ["r", "s"])


def _assert_same(f, g, args, rtol=1e-12):
    """Every output of g equals f's at args: same sparsity, values to rtol."""
    outs_f, outs_g = f.call(args), g.call(args)
    assert len(outs_f) == len(outs_g)
    for a, b in zip(outs_f, outs_g):
        assert a.sparsity() == b.sparsity()
        np.testing.assert_allclose(np.asarray(b.full()), np.asarray(a.full()), rtol=rtol, atol=1e-300)


def test_an_sx_function_compiles_to_an_external_with_the_same_numbers(compiler):
    """Three inputs (vector, matrix, scalar), four outputs (a sparse
    diagonal among them): the compiled function is a casadi External with
    the original's names and sparsities, and equals it to 1e-12 relative at
    random points."""
    f = _sx_model()
    g = native(f)
    assert g is not f and g.class_name() == "External"
    assert g.name_in() == f.name_in() and g.name_out() == f.name_out()
    rng = np.random.default_rng(7)
    for _ in range(5):
        _assert_same(f, g, [rng.normal(size=3), rng.normal(size=(2, 2)), rng.uniform(0.1, 3)])


def test_an_mx_function_with_a_fast_newton_rootfinder_compiles(compiler):
    """fast_newton generates C: the graph compiles and its roots equal the
    virtual machine's to 1e-12 relative (and solve the cubic)."""
    f = _mx_with_rootfinder()
    g = native(f)
    assert g.class_name() == "External"
    for a, q in ((1.0, [2.0, -0.5]), (0.3, [10.0, 1e-3]), (5.0, [-7.0, 0.25])):
        _assert_same(f, g, [a, q])
        r = np.ravel(g(a, q)[0].full()) / a
        np.testing.assert_allclose(r ** 3 + a * r, q, rtol=1e-12, atol=1e-14)


@pytest.fixture
def counted(compiler, monkeypatch, tmp_path):
    """CC set to a wrapper of the ambient compiler that logs each run: the
    log's length is the number of compiles."""
    log = tmp_path / "cc.log"
    monkeypatch.setenv("CC", _script(tmp_path / "counting-cc", f'echo run >> "{log}"\nexec {_AMBIENT_CC} "$@"'))
    return compiler, lambda: len(log.read_text().splitlines()) if log.exists() else 0


def test_the_library_is_cached_and_reused_in_process(counted):
    """The shared library lands in cache_dir() as <name>-<key>.so, no build
    folder left behind; native() of the same function built again returns
    the loaded object without compiling; with the in-process memo cleared it
    loads the file without compiling (the file untouched); a different graph
    of the same name gets its own library and its own numbers."""
    cache, compiles = counted
    assert cache_dir() == cache
    g = native(_sx_model())
    libs = sorted(cache.iterdir())
    assert compiles() == 1
    assert len(libs) == 1 and libs[0].name.startswith("sx_model-") and libs[0].suffix == ".so", libs
    mtime = libs[0].stat().st_mtime_ns
    assert native(_sx_model()) is g and compiles() == 1
    nat._loaded.clear()  # the fixture's private dict
    again = native(_sx_model())
    assert again is not g and again.class_name() == "External" and compiles() == 1
    assert libs[0].stat().st_mtime_ns == mtime
    _assert_same(g, again, [[0.1, 0.2, 0.3], np.eye(2), 0.5])
    x, y, k = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2), ca.SX.sym("k")
    other = ca.Function("sx_model", [x, y, k], [x * 2, y, ca.diag(x), ca.vertcat(k, k)], ["x", "y", "k"],
                        ["a", "b", "d", "c"])
    h = native(other)
    assert h is not g and compiles() == 2 and len(list(cache.glob("sx_model-*.so"))) == 2
    np.testing.assert_array_equal(np.ravel(h([1, 2, 3], np.eye(2), 4)[0].full()), [2, 4, 6])


def test_a_fresh_process_loads_the_cached_library_without_compiling(counted):
    """Another process that builds the identical function from scratch (the
    same source text, new symbols) finds the library by its key and loads
    it: no compiler run, the file's mtime unchanged, the same numbers."""
    cache, compiles = counted
    args = [[0.4, -1.0, 2.0], [[1.0, 2.0], [3.0, -4.0]], 0.7]
    g = native(_sx_model())
    (lib,) = cache.glob("*.so")
    mtime = lib.stat().st_mtime_ns
    child = textwrap.dedent(f"""
        import json
        import casadi as ca
        from mrsuspension.simulation.native import native
        {textwrap.indent(_SX_SOURCE, '        ').strip()}
        f = native(build())
        out = [o.full().tolist() for o in f.call([ca.DM(a) for a in {args!r}])]
        print(json.dumps({{"class": f.class_name(), "out": out}}))
        """)
    run = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ))
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["class"] == "External"
    assert compiles() == 1 and lib.stat().st_mtime_ns == mtime and len(list(cache.glob("*.so"))) == 1
    for mine, theirs in zip(g.call([ca.DM(a) for a in args]), result["out"]):
        np.testing.assert_array_equal(mine.full(), np.array(theirs))


def test_turned_off_returns_the_function_itself(clean, monkeypatch):
    """MRSUSPENSION_NATIVE=0: native() is the identity, nothing is compiled
    or cached, and no warning is given."""
    monkeypatch.setenv("MRSUSPENSION_NATIVE", "0")
    assert not native_available()
    f = _sx_model()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native(f) is f
    assert not clean.exists()


def test_no_compiler_returns_the_function_itself(clean, monkeypatch, tmp_path):
    """CC names no program: native() is the identity, quietly."""
    monkeypatch.delenv("MRSUSPENSION_NATIVE", raising=False)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert not native_available()
    f = _mx_with_rootfinder()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native(f) is f
    assert not clean.exists()


@pytest.mark.skipif(sys.platform == "win32", reason="native() is off on Windows; the fake compiler is a sh script")
def test_a_failing_compiler_warns_once_and_returns_a_working_original(clean, monkeypatch, tmp_path):
    """CC is a script that exits 1, the cache empty: native() warns (a
    RuntimeWarning naming the function and the exit status) and returns the
    original, which computes the same numbers; a second failing compile in
    the same process does not warn again. Nothing is left in the cache (no
    library, no build folder)."""
    monkeypatch.delenv("MRSUSPENSION_NATIVE", raising=False)  # nothing really compiles here
    monkeypatch.setenv("CC", _script(tmp_path / "broken-cc", "echo 'broken on purpose' >&2\nexit 1"))
    assert native_available()  # a compiler is found: it just fails
    f = _sx_model()
    with pytest.warns(RuntimeWarning, match=r"compiling sx_model.*exited with 1.*broken on purpose"):
        g = native(f)
    assert g is f and g.class_name() != "External"
    _assert_same(_sx_model(), g, [[0.1, 0.2, 0.3], np.eye(2), 0.5], rtol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = _mx_with_rootfinder()
        assert native(h) is h
    assert list(clean.iterdir()) == []


def test_the_external_maps_and_accumulates_like_the_original(compiler):
    """map (serial and threaded) and mapaccum of the compiled function, and
    the compiled function called inside a larger MX graph, equal the
    original's to 1e-12 relative: the closed loop runs a compiled period
    this way."""
    x, u, a = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("a")
    # one explicit step of a damped pendulum, and its energy
    h = 0.01
    nxt = ca.vertcat(x[0] + h * x[1], x[1] + h * (-a * ca.sin(x[0]) - 0.1 * x[1] + u))
    f = ca.Function("pendulum_step", [x, u, a], [nxt, 0.5 * x[1] ** 2 + a * (1 - ca.cos(x[0]))],
                    ["x", "u", "a"], ["x_next", "energy"])
    g = native(f)
    assert g.class_name() == "External"
    n = 50
    rng = np.random.default_rng(3)
    X, U = rng.normal(size=(2, n)), rng.normal(size=(1, n))
    for par in ("serial", "thread"):
        _assert_same(f.map(n, par), g.map(n, par), [X, U, 9.81])
    _assert_same(f.mapaccum("run", n), g.mapaccum("run", n), [[0.5, 0.0], U, 9.81])
    M = ca.MX.sym("x", 2)
    wrap = [ca.Function("twice", [M], [fn(fn(M, 0.3, 9.81)[0], -0.3, 9.81)[0]]) for fn in (f, g)]
    _assert_same(*wrap, [[0.2, -1.0]])


# --- the cache is private: nothing is loaded from a folder others can write -----------------

@pytest.fixture
def private_state(monkeypatch):
    """native()'s private-folder state reset for the test."""
    monkeypatch.setattr(nat, "_private", {"folder": None, "warned": False})


def test_a_new_cache_folder_is_created_private(compiler, private_state):
    native(_sx_model())
    assert compiler.is_dir() and (compiler.stat().st_mode & 0o777) == 0o700
    (lib,) = compiler.glob("*.so")
    assert lib.stat().st_mode & 0o022 == 0


def test_a_cache_others_can_write_is_not_loaded_from(compiler, private_state, tmp_path):
    """A world-writable cache with a library planted under the expected
    name: native() neither loads nor replaces it, compiles into a private
    folder instead, and says so once."""
    compiler.mkdir()
    compiler.chmod(0o777)
    with pytest.warns(RuntimeWarning, match="writable by others"):
        probe = native(_sx_model())  # to learn the library's name
    (built,) = nat._private["folder"].glob("*.so")
    planted = compiler / built.name
    planted.write_bytes(b"not a library: loading it would fail")
    nat._loaded.clear()
    nat._private.update(folder=None, warned=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = native(_sx_model())
        native(ca.Function("other", [ca.SX.sym("x")], [ca.SX.sym("x") * 0 + 1]))
    said = [w for w in caught if "writable by others" in str(w.message)]
    assert len(said) == 1 and "private folder" in str(said[0].message), [str(w.message) for w in caught]
    assert g.class_name() == "External"
    assert planted.read_bytes() == b"not a library: loading it would fail"
    assert list(nat._private["folder"].glob(f"{built.name}"))
    _assert_same(probe, g, [[0.1, 0.2, 0.3], np.eye(2), 0.5])


def test_a_library_others_can_write_is_not_loaded(compiler, private_state):
    """In a private cache, a library whose mode lets the group write it is
    rebuilt in the private folder, not loaded; the file is left as it is."""
    native(_sx_model())
    (lib,) = compiler.glob("*.so")
    lib.chmod(0o775)
    before = lib.read_bytes()
    nat._loaded.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = native(_sx_model())
    assert any("writable by its group" in str(w.message) for w in caught), [str(w.message) for w in caught]
    assert g.class_name() == "External" and lib.read_bytes() == before
    assert list(nat._private["folder"].glob(lib.name))


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root to give a file away")
def test_a_cache_owned_by_another_user_is_not_loaded_from(compiler, private_state):
    compiler.mkdir(mode=0o700)
    os.chown(compiler, 12345, -1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = native(_sx_model())
    assert any("owned by user id 12345" in str(w.message) for w in caught), [str(w.message) for w in caught]
    assert g.class_name() == "External" and not list(compiler.glob("*.so"))
