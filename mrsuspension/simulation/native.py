"""Native code for the hot CasADi functions: C generated once, compiled, cached on disk.

CasADi evaluates an SX function in a virtual machine, one instruction at a
time (about 4 ns each here). The closed loop's period (measure, control, a
SDIRK step) is a few thousand instructions and runs a thousand times per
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

Security
--------
A library in the cache is machine code that every later run loads and
runs, and its name is a hash of public inputs: whoever can write to the
cache folder can plant code that runs as the next user of it. So the
folder is created private (``0700``), and, as ssh treats its keys, a folder
or library that is not owned by this user, or that others (group or world)
can write to, is never loaded from: the function is then compiled into a
private folder of this process instead (removed at exit), and a warning
says so once. Do not point ``MRSUSPENSION_CACHE`` at a folder shared with
other users; a cache shared by one user's machines (a home folder on a
network file system) is fine, the machine is in the key.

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

import atexit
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

__all__ = ["native", "native_many", "native_available", "cache_dir"]

#: Optimisation flags: -O2 compiles the closed loop's period in about 0.5 s
#: and runs it 4 % faster than -O1 (measured); -O3 is no faster. No
#: -march=native: a cache shared by machines of one architecture stays valid.
_FLAGS = ("-O2", "-fPIC", "-shared")

_loaded: dict[str, ca.Function] = {}
#: Keys whose compile or load failed in this process: not tried again.
_failed: set[str] = set()
_lock = threading.Lock()
_failed_once = False
#: This process's private build folder, when the cache is not private.
_private: dict = {"folder": None, "warned": False}


def cache_dir() -> Path:
    """Where compiled functions are kept."""
    env = os.environ.get("MRSUSPENSION_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mrsuspension"


def unsafe_reason(path: Path) -> str | None:
    """Why ``path`` (the cache folder or a library in it) must not be
    loaded from, or ``None``: not owned by this user, or writable by the
    group or others (a symbolic link is judged by what it points to, and a
    link itself is refused for a library)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"cannot be checked ({exc.strerror or exc})"
    uid = os.getuid() if hasattr(os, "getuid") else None
    if uid is not None and st.st_uid != uid:
        return f"is owned by user id {st.st_uid}, not by this user ({uid})"
    if st.st_mode & 0o022:
        return f"is writable by {'others' if st.st_mode & 0o002 else 'its group'} (mode {st.st_mode & 0o777:o})"
    return None


def _private_folder() -> Path:
    """A folder of this process alone (``0700``, removed at exit)."""
    if _private["folder"] is None:
        folder = Path(tempfile.mkdtemp(prefix="mrsuspension-native-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        _private["folder"] = folder
    return _private["folder"]


def _folder_for(folder: Path, depth: int = 0) -> Path:
    """``folder``, created private if missing, or this process's private
    folder if ``folder`` is not safe to load from (warned once)."""
    if not folder.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        except OSError:
            pass  # reported by the build as before
    why = unsafe_reason(folder) if folder.exists() else None
    if why is None:
        return folder
    private = _private_folder()
    if not _private["warned"]:
        _private["warned"] = True
        warnings.warn(f"the native-code cache {folder} {why}: its libraries could have been planted by another "
                      f"user, so none is loaded from it; compiling into the private folder {private} instead "
                      f"(not kept). Make the cache yours and private (chmod 700) or set MRSUSPENSION_CACHE to "
                      f"a private folder", RuntimeWarning, stacklevel=4 + depth)
    return private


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
    return _native([function], 1)[0]


def native_many(functions, names: list[str] | None = None, identity: str | None = None) -> list[ca.Function]:
    """Several functions compiled into one library, each loaded back by its
    name; or the functions themselves when that is not possible, as
    :func:`native` says.

    One library, not one per function: what they share (the closed loop's
    blocks of 1024, 128, 16 and 1 periods all call the same period) is
    generated and compiled once.

    Parameters
    ----------
    functions : list of casadi.Function, or a callable returning it
        A callable is called only when the library has to be built (or
        cannot be): building the functions can cost more than loading them
        (a ``mapaccum`` of a thousand periods takes 0.4 s to build, its
        library milliseconds to load).
    names : list of str, optional
        The functions' names, which must differ; required with a callable.
    identity : str, optional
        Text that determines the generated C entirely (with CasADi's
        version, which is in the key anyway), hashed instead of the source;
        required with a callable.
    """
    return _native(functions, 1, names, identity)


def _native(functions, depth: int, names=None, identity=None) -> list[ca.Function]:
    """:func:`native_many`; ``depth``: the caller's frames above it, for the
    warnings to name the user's line."""
    global _failed_once
    lazy = callable(functions)
    if lazy and (names is None or identity is None):
        raise ValueError("native_many: a callable needs the functions' names and an identity")
    made: list = [] if lazy else list(functions)

    def build() -> list[ca.Function]:
        if not made:
            made.extend(functions())
            if [f.name() for f in made] != list(names):
                raise ValueError(f"native_many: the functions are named {[f.name() for f in made]}, "
                                 f"not {list(names)}")
        return made
    if not native_available():
        return build()
    if names is None:
        names = [f.name() for f in made]
    names = list(names)
    if len(set(names)) != len(names):
        raise ValueError(f"native_many: the functions' names must differ, got {names}")
    cc = _compiler()
    name = names[0]

    def generate() -> str:
        gen = ca.CodeGenerator(name, {"with_header": False})
        for f in build():
            gen.add(f)
        return gen.dump()
    source = None if lazy else generate()
    # the machine is in the key: a cache in a home folder shared by several
    # machines must not hand one's library to another
    head = source if identity is None else "\0".join(["identity", identity, *names])
    key = hashlib.sha256("\0".join([head, *cc, *_FLAGS, ca.__version__, sys.platform, platform.machine()])
                         .encode()).hexdigest()[:24]
    with _lock:
        hit = _loaded.get(key)
        if hit is not None:
            return list(hit)
        if key in _failed:
            return build()
        folder = _folder_for(cache_dir(), depth)
        lib = folder / f"{name}-{key}.so"
        try:
            if os.path.lexists(lib) and (os.path.islink(lib) or unsafe_reason(lib) is not None):
                # not ours, or others could have changed it: replaced by our own build
                why = "is a symbolic link" if os.path.islink(lib) else unsafe_reason(lib)
                folder = _private_folder()
                lib = folder / lib.name
                if not _private["warned"]:
                    _private["warned"] = True
                    warnings.warn(f"the cached library {cache_dir() / lib.name} {why}: not loaded; compiling "
                                  f"into the private folder {folder} instead (not kept)", RuntimeWarning,
                                  stacklevel=3 + depth)
            if not lib.exists():
                folder.mkdir(parents=True, exist_ok=True, mode=0o700)
                _build(cc, source if source is not None else generate(), lib)
            try:
                loaded = [ca.external(nm, str(lib)) for nm in names]
            except RuntimeError:  # a damaged library in the cache: build it again, once
                _build(cc, source if source is not None else generate(), lib)
                loaded = [ca.external(nm, str(lib)) for nm in names]
        except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
            _failed.add(key)
            if not _failed_once:
                _failed_once = True
                warnings.warn(f"compiling {name} to native code failed ({exc}); it runs in CasADi's virtual "
                              f"machine instead (slower, the same numbers). Set MRSUSPENSION_NATIVE=0 to "
                              f"silence this.", RuntimeWarning, stacklevel=3 + depth)
            return build()
        _loaded[key] = loaded
        return list(loaded)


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
        os.chmod(out, 0o700)  # nobody else may change what later runs load
        os.replace(out, lib)
