"""Native code for the hot CasADi functions: C generated once, compiled, cached on disk.

CasADi evaluates an SX function in a virtual machine, one instruction at a
time (about 4 ns each here). The closed loop's period (measure, control, a
Rosenbrock step) is a few thousand instructions and runs a thousand times per
simulated second, so the machine's own code runs it about four times faster.
:func:`native` generates the C of a function with CasADi's code generator,
compiles it with the system's C compiler, and loads it back as a
``casadi.external`` function that behaves as the original.

The shared library is kept in a cache directory keyed by a hash of the C
source and the compiler command, so the same model and controller are
compiled once per machine, not once per run: the first run of a new graph
pays the compile (about half a second), later runs and worker processes load
it. Without a C compiler, or with ``MRSUSPENSION_NATIVE=0``, :func:`native`
returns the function unchanged (slower, the same numbers).

Environment
-----------
``MRSUSPENSION_NATIVE``
    ``0`` turns native code off.
``MRSUSPENSION_CACHE``
    The cache directory (default ``$XDG_CACHE_HOME/mrsuspension`` or
    ``~/.cache/mrsuspension``).
``CC``
    The C compiler (default ``cc``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["native", "native_available", "cache_dir"]

#: Optimisation flags: -O2 compiles the closed loop's period in about 0.5 s
#: and runs it 4 % faster than -O1 (measured); -O3 is no faster. No
#: -march=native: a cache shared by machines of one architecture stays valid.
_FLAGS = ("-O2", "-fPIC", "-shared")

_loaded: dict[str, ca.Function] = {}
#: Keys whose compile or load failed in this process: not tried again.
_failed: set[str] = set()
_lock = threading.Lock()
_failed_once = False


def cache_dir() -> Path:
    """Where compiled functions are kept."""
    env = os.environ.get("MRSUSPENSION_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mrsuspension"


def _compiler() -> list[str] | None:
    cc = shlex.split(os.environ.get("CC", "cc"))
    return cc if cc and shutil.which(cc[0]) else None


def native_available() -> bool:
    """True when :func:`native` compiles (a C compiler, and not turned off)."""
    return os.environ.get("MRSUSPENSION_NATIVE", "1") != "0" and sys.platform != "win32" and _compiler() is not None


def native(function: ca.Function) -> ca.Function:
    """``function`` compiled to machine code, or ``function`` itself when that
    is not possible (no compiler, turned off, or the compile failed: then a
    warning says why, once per process).

    The result has the same inputs, outputs and numbers (to rounding: the C
    compiler may contract ``a*b + c``), and can be called, mapped and
    composed like the original.
    """
    global _failed_once
    if not native_available():
        return function
    cc = _compiler()
    name = function.name()
    gen = ca.CodeGenerator(name, {"with_header": False})
    gen.add(function)
    source = gen.dump()
    # the machine is in the key: a cache in a home folder shared by several
    # machines must not hand one's library to another
    key = hashlib.sha256("\0".join([source, *cc, *_FLAGS, ca.__version__, sys.platform, platform.machine()])
                         .encode()).hexdigest()[:24]
    with _lock:
        hit = _loaded.get(key)
        if hit is not None:
            return hit
        if key in _failed:
            return function
        folder = cache_dir()
        lib = folder / f"{name}-{key}.so"
        try:
            if not lib.exists():
                folder.mkdir(parents=True, exist_ok=True)
                _build(cc, source, lib)
            try:
                loaded = ca.external(name, str(lib))
            except RuntimeError:  # a damaged library in the cache: build it again, once
                _build(cc, source, lib)
                loaded = ca.external(name, str(lib))
        except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
            _failed.add(key)
            if not _failed_once:
                _failed_once = True
                warnings.warn(f"compiling {name} to native code failed ({exc}); it runs in CasADi's virtual "
                              f"machine instead (slower, the same numbers). Set MRSUSPENSION_NATIVE=0 to "
                              f"silence this.", RuntimeWarning, stacklevel=3)
            return function
        _loaded[key] = loaded
        return loaded


def _build(cc: list[str], source: str, lib: Path) -> None:
    # compiled in a private folder and renamed into place, so a concurrent
    # process never loads a half-written library
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        src = Path(tmp) / "f.c"
        src.write_text(source)
        out = Path(tmp) / "f.so"
        run = subprocess.run([*cc, *_FLAGS, str(src), "-o", str(out), "-lm"], capture_output=True, text=True,
                             timeout=600)
        if run.returncode != 0:
            raise RuntimeError(f"{cc[0]} exited with {run.returncode}: {run.stderr.strip()[-400:]}")
        os.replace(out, lib)
