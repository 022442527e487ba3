"""Safe output files: checked before any work, written all or none.

Three layers:

* **Up-front checks** (:func:`check_output`, :func:`check_outputs`): refuse
  a path that cannot be written, before a long run starts, with a message
  naming the option (``"--json out.json: ..."``).
* **Transactions** (:func:`outputs`): several files are written to
  temporary files beside their targets and put in place together at the
  end; if anything fails, no target is left created or changed.
* **Streaming writers** (:func:`write_csv`, :func:`write_npz`,
  :func:`write_table`, :func:`write_simulation_json`): write column data
  to a binary file handle in blocks, never building a whole run as Python
  lists or one string.

A file that exists is never replaced unless ``overwrite`` is true.

Examples
--------
>>> paths = check_outputs({"--json": "run.json", "--table": "run.csv"},
...                       suffixes={"--table": TABLE_SUFFIXES})  # doctest: +SKIP
>>> with outputs() as out:                                       # doctest: +SKIP
...     with out.open(paths["--json"]) as fh:
...         write_simulation_json(fh, metrics, units, t, signals)
...     with out.open(paths["--table"]) as fh:
...         write_table(fh, paths["--table"], columns)
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import math
import os
import secrets
import stat
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from itertools import chain
from pathlib import Path

import numpy as np

from .checks import BadInput

try:  # compiled number formatting; the writers fall back to Python's repr without it
    import orjson as _orjson
except ImportError:  # pragma: no cover - a dependency, absent only in a broken install
    _orjson = None

__all__ = [
    "OutputPathError", "OutputExistsError", "OutputFolderError",
    "check_output", "check_outputs", "check_folder", "check_writable", "free_path", "json_ready",
    "Outputs", "outputs", "write_atomic", "write_json",
    "TABLE_SUFFIXES", "table_format", "write_table", "write_csv", "write_npz",
    "write_simulation_json",
]

#: Values formatted per block: bounds the Python objects alive at once
#: (about 2 MB of floats and their text), large enough to hide loop overhead.
BLOCK = 65536

#: Suffixes :func:`write_table` understands, and the format each selects.
TABLE_SUFFIXES = (".csv", ".npz")


# --------------------------------------------------------------------------
# errors


class OutputPathError(BadInput):
    """An output path that cannot or must not be written.

    A :class:`ValueError` because it is a bad value given by the user; the
    message starts with the label (option) the caller gave, e.g. ``--json``.
    """


class OutputExistsError(OutputPathError, FileExistsError):
    """The output file exists and ``overwrite`` was not given."""


class OutputFolderError(OutputPathError, FileNotFoundError):
    """The folder the output file would go in does not exist."""


# --------------------------------------------------------------------------
# up-front checks


def check_output(path, label: str = "output", overwrite: bool = False,
                 suffixes: Sequence[str] | None = None) -> Path:
    """Check, before any work, that one output file may be written.

    Parameters
    ----------
    path : str or os.PathLike
        The file to be written.
    label : str
        How the user gave it (e.g. ``"--json"``); every message starts with it.
    overwrite : bool
        Whether an existing file may be replaced.
    suffixes : sequence of str, optional
        Accepted suffixes (e.g. ``(".csv", ".npz")``), compared ignoring case.

    Returns
    -------
    pathlib.Path
        ``path`` as given (not resolved), for messages that read as typed.

    Raises
    ------
    OutputExistsError
        The file exists and ``overwrite`` is false (also a FileExistsError).
    OutputFolderError
        Its folder does not exist (also a FileNotFoundError).
    OutputPathError
        The path is empty, not a path, names a folder (an existing one, or
        by ending in a separator), has a suffix not in ``suffixes``, has a
        name or total length the file system refuses, names something other
        than a regular file (device, FIFO), or a file cannot actually be
        created in its folder (read-only mount, ``/proc``, no permission).
    """
    text = _path_text(path, label)
    p = Path(text)
    where = f"{label} {text}"
    if text.endswith(os.sep) or (os.altsep and text.endswith(os.altsep)) or p.name in ("", ".", ".."):
        raise OutputPathError(f"{where}: names a folder; give a file name, e.g. {os.path.join(text, 'out')}")
    if suffixes is not None:
        _check_suffix(p, where, suffixes)
    _check_target(p, where, overwrite)
    _check_folder(p, where)
    return p


def check_outputs(paths: Mapping[str, object], overwrite: bool = False,
                  suffixes: Mapping[str, Sequence[str]] | None = None) -> dict[str, Path]:
    """Check several labelled outputs at once, as :func:`check_output` does,
    and that no two of them name the same file.

    Parameters
    ----------
    paths : mapping of str to path or None
        ``{label: path}``; a ``None`` path (option not given) is skipped,
        an empty string is refused.
    overwrite : bool
        Whether existing files may be replaced.
    suffixes : mapping of str to sequence of str, optional
        Accepted suffixes per label; labels not in it accept any suffix.

    Returns
    -------
    dict of str to pathlib.Path
        The checked paths, in the order given, without the ``None`` ones.

    Raises
    ------
    OutputPathError
        As :func:`check_output` (its subclasses included), or two labels
        name one file: the same resolved path, or, for existing files, the
        same file by :func:`os.path.samefile` (hard links).
    """
    suffixes = suffixes or {}
    checked = {label: check_output(p, label, overwrite, suffixes.get(label))
               for label, p in paths.items() if p is not None}
    items = list(checked.items())
    for i, (la, pa) in enumerate(items):
        for lb, pb in items[i + 1:]:
            if _same_file(pa, pb):
                raise OutputPathError(f"{la} {pa} and {lb} {pb} name the same file; give each its own")
    return checked


def check_folder(directory, label: str = "folder", overwrite: bool = False, files: Sequence[str] | None = None
                 ) -> Path:
    """Check, before any work, that a folder of outputs can be written.

    Parameters
    ----------
    directory : str or os.PathLike
        The folder; it may be missing (with missing parents), and is then
        created when the files are placed.
    label : str
        How messages name it (a flag such as ``--report``, or an argument).
    overwrite : bool
        Whether existing files may be replaced.
    files : sequence of str, optional
        The names written into it: each one that exists is refused without
        ``overwrite``. ``None``: the folder's files are not known in advance
        (an export), so an existing folder must be empty without ``overwrite``.

    Returns
    -------
    pathlib.Path
        ``directory`` as a path.

    Raises
    ------
    OutputPathError
        The path is empty, not a path, an existing file, lies under a file,
        or a folder cannot be created or written there (tried, not only
        asked: as root, ``access()`` says yes to ``/proc`` and to read-only
        mounts).
    OutputExistsError
        A file to be written exists (or the folder is not empty) and
        ``overwrite`` is false.
    """
    text = _path_text(directory, label, "folder path", "a folder path")
    folder = Path(text)
    if os.path.isdir(folder):
        if files is not None:
            for name in files:
                check_output(folder / name, label, overwrite)
        elif not overwrite and os.listdir(folder):
            existing = sorted(os.listdir(folder))
            shown = ", ".join(existing[:5]) + (", ..." if len(existing) > 5 else "")
            raise OutputExistsError(f"{label} {text!r} is a folder that is not empty ({shown}): give an empty or "
                                    f"new folder, or {'--overwrite' if label.startswith('--') else 'overwrite=True'} to write "
                                    f"into it (its files of the same names are replaced, others are left alone)")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputPathError(f"{label} {text!r}: the folder is not writable")
        return folder
    if os.path.lexists(folder):
        what = "a dangling symbolic link" if os.path.islink(folder) else "an existing file"
        raise OutputPathError(f"{label} {text}: is {what}, not a folder; give a folder path")
    parent = Path(os.path.abspath(folder))
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not os.path.isdir(parent):
        raise OutputPathError(f"{label} {text}: {parent} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".mrsuspension-probe-", dir=parent))
    except OSError as exc:
        raise OutputPathError(f"{label} {text}: cannot create a folder in {parent} ({exc.strerror})") from None
    return folder


def json_ready(obj):
    """``obj`` as strict JSON takes it: numpy scalars as Python numbers,
    tuples as lists, keys as strings, and NaN or infinity as ``None``."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def check_writable(path, overwrite: bool = False) -> Path:
    """Check one output path before any work (kept for existing callers).

    Same as ``check_output(path, "output", overwrite)``.
    """
    return check_output(path, "output", overwrite)


def free_path(stem: str, suffix: str, folder=".") -> Path:
    """First of ``stem.suffix``, ``stem-1.suffix``, ... that does not exist.

    A dangling symbolic link counts as existing: writing there would fail.
    """
    folder = Path(folder)
    p = folder / f"{stem}{suffix}"
    k = 1
    while os.path.lexists(p):
        p = folder / f"{stem}-{k}{suffix}"
        k += 1
    return p


def table_format(path, label: str = "output") -> str:
    """The table format ``path``'s suffix selects: ``"csv"`` or ``"npz"``.

    Raises
    ------
    OutputPathError
        The suffix is not one of :data:`TABLE_SUFFIXES`.
    """
    text = _path_text(path, label)
    _check_suffix(Path(text), f"{label} {text}", TABLE_SUFFIXES)
    return Path(text).suffix.lower()[1:]


def _path_text(path, label: str, kind: str = "file path", give: str = "a file name") -> str:
    """``path`` (a file's, or with ``kind``/``give`` a folder's) as text,
    refused naming ``label`` when it is no path, empty or holds a NUL."""
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not isinstance(path, (str, os.PathLike)):
        raise OutputPathError(f"{label}: expected a {kind} (str or os.PathLike), got {type(path).__name__}")
    text = os.fspath(path)
    text = os.fsdecode(text) if isinstance(text, bytes) else text
    if text == "":
        raise OutputPathError(f"{label}: the path is empty; give {give}")
    if "\0" in text:
        raise OutputPathError(f"{label} {text!r}: the path contains a NUL character")
    return text


def _check_suffix(p: Path, where: str, suffixes: Sequence[str]) -> None:
    accepted = tuple(s.lower() for s in suffixes)
    if p.suffix.lower() not in accepted:
        raise OutputPathError(f"{where}: the format comes from the suffix, one of {', '.join(accepted)}"
                              f" (got {p.suffix or 'none'})")


def _check_target(p: Path, where: str, overwrite: bool) -> None:
    """The target itself: its name's length, and what is there now."""
    limit = _name_max(p.parent)
    if len(os.fsencode(p.name)) > limit:
        raise OutputPathError(f"{where}: the file name is {len(os.fsencode(p.name))} bytes long; "
                              f"the file system allows at most {limit}")
    try:
        lst = os.lstat(p)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        return  # a part of the folder is a file: _check_folder says so
    except OSError as exc:
        raise OutputPathError(f"{where}: {_reason(exc)}") from None
    try:
        st = os.stat(p)
    except OSError:
        st = lst  # a dangling symbolic link: replacing it replaces the link
    if stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{where}: is an existing folder; give a file name, e.g. {os.path.join(p, 'out')}")
    if not overwrite:
        raise OutputExistsError(f"{where}: the file exists; choose another path or pass overwrite "
                                f"(--overwrite) to replace it")
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        # replacing a device or FIFO by rename would destroy it, not write to it
        raise OutputPathError(f"{where}: is not a regular file (a device, FIFO or socket); it cannot be replaced")


def _check_folder(p: Path, where: str) -> None:
    """The folder exists, and a file can really be created there.

    Permission bits say nothing for root, nor about read-only mounts or
    /proc, so the probe creates and removes a file, named as the
    transaction's temporary files are.
    """
    folder = p.parent
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        raise OutputFolderError(f"{where}: the folder {folder} does not exist") from None
    except NotADirectoryError:
        raise OutputPathError(f"{where}: a part of the folder {folder} is a file, not a folder") from None
    except OSError as exc:
        raise OutputPathError(f"{where}: cannot reach the folder {folder} ({_reason(exc)})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{where}: {folder} is a file, not a folder")
    try:
        fd, tmp = _create_temp(p, ".probe")
    except OSError as exc:
        raise OutputPathError(f"{where}: cannot create a file in the folder {folder} ({_reason(exc)})") from None
    os.close(fd)
    os.unlink(tmp)


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255  # folder missing (reported later) or no pathconf: the common limit


def _reason(exc: OSError) -> str:
    if exc.errno == errno.ENAMETOOLONG:
        return "the path is too long for the file system"
    return exc.strerror or str(exc)


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False  # one does not exist yet, so they cannot be one file


# --------------------------------------------------------------------------
# transactions


def _create_temp(target: Path, suffix: str) -> tuple[int, str]:
    """Create a new empty file beside ``target``; return its descriptor and path.

    Opened with mode 0o666 so the kernel applies the umask (and any default
    ACL) exactly as for a plain ``open()``; mkstemp would make it 0600, and
    reading the umask to fix that is not thread safe. The name keeps only
    the start of the target's, so a long target name still leaves room.
    """
    stem = target.name[:40]
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = os.path.join(target.parent, f".{stem}.{secrets.token_hex(4)}{suffix}")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary file name", str(target.parent))


class _Entry:
    """One output: its target, temporary file, and how it was placed."""

    def __init__(self, target: Path):
        self.target = target
        fd, self.tmp = _create_temp(target, ".tmp")
        self.fh = os.fdopen(fd, "wb")
        self.ino = os.fstat(fd)[stat.ST_DEV], os.fstat(fd)[stat.ST_INO]
        self.backup: str | None = None  # the replaced file, kept until commit ends
        self.created = False  # target did not exist: undo removes it

    def finish(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())  # data on disk before the name points at it
        self.fh.close()

    def discard(self) -> None:
        self.fh.close()
        _unlink_quietly(self.tmp)


class Outputs:
    """Files written together: on :meth:`commit` all are put in place, or none.

    Use through :func:`outputs`. Each file is written to a temporary file
    in its target's folder (so placing it is a rename or link, atomic, on
    one file system) and fsynced. Placing happens only at :meth:`commit`;
    if anything fails before or during it, no target is left created or
    changed: temporary files are removed, files already placed are removed
    again, and files replaced under ``overwrite`` are restored.

    Parameters
    ----------
    overwrite : bool
        Whether existing targets may be replaced. Without it, placing uses
        a hard link, which fails if the target exists, so a file created
        by someone else meanwhile is never clobbered.
    before_commit : callable, optional
        Called with no arguments just before the files are placed; if it
        raises (``KeyboardInterrupt`` when a signal came, say), none is.
    """

    def __init__(self, overwrite: bool = False, before_commit: Callable[[], None] | None = None):
        self.overwrite = overwrite
        self.before_commit = before_commit
        self._entries: list[_Entry] = []
        self._failed: str | None = None
        self._done = False
        self._folders: list[Path] = []  # created by mkdir, outermost first
        self._committed = False

    # -- writing --------------------------------------------------------

    @contextlib.contextmanager
    def open(self, path):
        """Write ``path``: yields a binary file handle to its temporary file.

        Use as ``with out.open(path) as fh:``. If the block raises, the
        file is dropped and the whole transaction fails at commit.

        Raises
        ------
        ValueError
            ``path`` is already part of this transaction.
        RuntimeError
            The transaction has been committed or aborted.
        OSError
            The temporary file cannot be created (use :func:`check_output`
            first to refuse such paths with a clear message).
        """
        try:
            entry = self._add(path)
        except OSError:
            self._failed = str(path)  # a caught failure must not let the others be placed alone
            raise
        try:
            yield entry.fh
            entry.finish()
        except BaseException:
            entry.discard()
            self._entries.remove(entry)
            self._failed = str(entry.target)
            raise

    def mkdir(self, path) -> Path:
        """Create folder ``path`` (with missing parents) for files of this
        transaction; if the transaction does not commit, the folders it
        created are removed again (those still empty). Returns ``Path(path)``."""
        if self._done:
            raise RuntimeError("this output transaction is already committed or aborted")
        folder = Path(path)
        missing, p = [], Path(os.path.abspath(folder))
        while not os.path.lexists(p) and p != p.parent:
            missing.append(p)
            p = p.parent
        folder.mkdir(parents=True, exist_ok=True)
        self._folders.extend(reversed(missing))
        return folder

    def write_bytes(self, path, data) -> Path:
        """Write ``data`` (bytes-like) as the whole of ``path``; return ``Path(path)``."""
        with self.open(path) as fh:
            fh.write(data)
        return Path(path)

    def _add(self, path) -> _Entry:
        if self._done:
            raise RuntimeError("this output transaction is already committed or aborted")
        target = Path(path)
        for e in self._entries:
            if _same_file(e.target, target):
                raise ValueError(f"{target} is already written in this transaction (as {e.target})")
        entry = _Entry(target)
        self._entries.append(entry)
        return entry

    # -- ending ---------------------------------------------------------

    def commit(self) -> None:
        """Put every file in place, or, if any cannot be, none.

        Raises
        ------
        FileExistsError
            A target exists (created meanwhile) and ``overwrite`` is false.
        RuntimeError
            The writing of a file raised earlier, or a file is still open.
        OSError
            Placing a file failed; every target is as before.
        """
        if self._done:
            raise RuntimeError("this output transaction is already committed or aborted")
        try:
            if self._failed is not None:
                raise RuntimeError(f"{self._failed} was not completely written, so no output was placed")
            if self.before_commit is not None:
                self.before_commit()
            for e in self._entries:
                if not e.fh.closed:
                    raise RuntimeError(f"{e.target} is still open; commit after its 'with' block")
            placed: list[_Entry] = []
            try:
                for e in self._entries:
                    self._place(e)
                    placed.append(e)
            except BaseException as exc:
                _undo(placed, exc)
                raise
            for e in self._entries:
                if e.backup:
                    _unlink_quietly(e.backup)
            _sync_folders({e.target.parent for e in self._entries})
            self._committed = True
        finally:
            self.abort()

    def abort(self) -> None:
        """Remove every temporary file, and, unless the transaction committed,
        the folders :meth:`mkdir` created; no target is touched. Idempotent."""
        self._done = True
        for e in self._entries:
            e.discard()
        if not self._committed:
            for folder in reversed(self._folders):  # innermost first: leave no empty folder behind
                try:
                    os.rmdir(folder)
                except OSError:
                    break
            self._folders = []

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.commit()
        else:
            self.abort()
        return False

    def _place(self, e: _Entry) -> None:
        exists = os.path.lexists(e.target)
        if exists and stat.S_ISDIR(os.lstat(e.target).st_mode):
            raise IsADirectoryError(errno.EISDIR, "is a folder; not replaced", str(e.target))
        if not self.overwrite or not exists:
            try:
                _link_new(e.tmp, e.target)
                e.created = True
                return
            except FileExistsError:
                if not self.overwrite:
                    raise
                # created meanwhile: replace it as any existing file, with a backup
        e.backup, moved = _backup(e.target)
        try:
            os.replace(e.tmp, e.target)
        except BaseException:
            if moved:
                os.replace(e.backup, e.target)
            else:
                _unlink_quietly(e.backup)
            e.backup = None
            raise


def outputs(overwrite: bool = False, before_commit: Callable[[], None] | None = None) -> Outputs:
    """Start writing several files all or none; use as a context manager.

    Parameters
    ----------
    overwrite : bool
        Whether existing targets may be replaced.
    before_commit : callable, optional
        Called just before the files are placed; if it raises, none is.

    Returns
    -------
    Outputs
        On normal exit of the ``with`` block every file is put in place; if
        the block raises, or placing any file fails, no target is left
        created or changed.

    Examples
    --------
    >>> with outputs(overwrite=False) as out:      # doctest: +SKIP
    ...     with out.open("a.csv") as fh:
    ...         write_csv(fh, columns)
    ...     out.write_bytes("b.png", png)
    """
    return Outputs(overwrite, before_commit)


def _link_new(tmp: str, target: Path) -> None:
    """Give ``tmp`` the name ``target``, failing if that exists."""
    try:
        os.link(tmp, target)  # fails if target exists: no clobbering, even in a race
    except FileExistsError:
        raise FileExistsError(f"{target} exists; pass overwrite (--overwrite) to replace it") from None
    except OSError:
        # file systems without hard links: a checked rename, not atomic
        if os.path.lexists(target):
            raise FileExistsError(f"{target} exists; pass overwrite (--overwrite) to replace it") from None
        os.rename(tmp, target)


def _backup(target: Path) -> tuple[str, bool]:
    """Keep the file at ``target`` under a hidden name beside it.

    A hard link, so the old file stays at ``target`` until the atomic
    replace and readers never find it missing; where links are not
    supported, a rename. Returns the backup's path and whether the file was
    moved (renamed) away.
    """
    for _ in range(100):
        backup = os.path.join(target.parent, f".{target.name[:40]}.{secrets.token_hex(4)}.bak")
        try:
            os.link(target, backup, follow_symlinks=False)  # a symlink is kept as a symlink
            return backup, False
        except FileExistsError:
            continue
        except OSError:
            if os.path.lexists(backup):
                continue
            os.rename(target, backup)
            return backup, True
    raise FileExistsError(errno.EEXIST, "no free backup file name", str(target.parent))


def _undo(placed: list[_Entry], exc: BaseException) -> None:
    """Put back what ``placed`` changed, newest first; failures become notes on ``exc``."""
    for e in reversed(placed):
        try:
            if e.backup is not None:
                os.replace(e.backup, e.target)
                e.backup = None
            elif e.created and _is_ours(e):
                os.unlink(e.target)
        except OSError as undo_exc:
            exc.add_note(f"could not undo writing {e.target}: {undo_exc}")


def _is_ours(e: _Entry) -> bool:
    try:
        st = os.lstat(e.target)
    except OSError:
        return False
    return (st.st_dev, st.st_ino) == e.ino


def _unlink_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _sync_folders(folders: Iterable[Path]) -> None:
    """Make the new names durable too, not only the data."""
    for folder in folders:
        try:
            fd = os.open(folder, os.O_RDONLY)
        except OSError:
            continue
        try:
            os.fsync(fd)
        except OSError:
            pass  # some file systems cannot sync a folder; the data already is
        finally:
            os.close(fd)


def write_atomic(path, data: bytes, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically: a reader sees the old file or
    the whole new one, never a part.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false; it is left alone (the
        check and the final link are one atomic step).
    OSError
        The file cannot be written; nothing is left behind.
    """
    with outputs(overwrite) as out:
        return out.write_bytes(path, data)


def write_json(path, obj, overwrite: bool = False) -> Path:
    """Write ``obj`` as strict JSON, atomically.

    Raises
    ------
    ValueError
        ``obj`` holds NaN or infinity (give ``None`` for null); nothing is written.
    FileExistsError
        As :func:`write_atomic`.
    """
    return write_atomic(path, json.dumps(obj, allow_nan=False).encode(), overwrite)


# --------------------------------------------------------------------------
# streaming writers


def _columns(columns, reserved: tuple[str, ...] = ()) -> list[tuple[str, str, np.ndarray]]:
    """Check ``[(name, unit, array), ...]``: 1-D real arrays of one length."""
    out: list[tuple[str, str, np.ndarray]] = []
    seen: set[str] = set()
    for i, col in enumerate(columns):
        if isinstance(col, (str, bytes)) or not isinstance(col, Sequence) or len(col) != 3:
            raise ValueError(f"columns[{i}]: expected a (name, unit, array) triple, got {col!r:.60}")
        name, unit, values = col
        if not isinstance(name, str) or not name:
            raise ValueError(f"columns[{i}]: the name must be a non-empty str, got {name!r}")
        if name in seen:
            raise ValueError(f"column {name!r}: the name is used twice")
        if name in reserved:
            raise ValueError(f"column {name!r}: the name is taken by the file's own {name!r} entry; rename it")
        if unit is None:
            unit = ""
        if not isinstance(unit, str):
            raise ValueError(f"column {name!r}: the unit must be a str (\"\" for none), got {unit!r}")
        arr = _real_1d(f"column {name!r}", values)
        if out and len(arr) != len(out[0][2]):
            raise ValueError(f"column {name!r} has {len(arr)} samples; column {out[0][0]!r} has {len(out[0][2])}")
        seen.add(name)
        out.append((name, unit, arr))
    if not out:
        raise ValueError("columns: expected at least one (name, unit, array) triple")
    return out


def _real_1d(what: str, values, length: int | None = None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1 or arr.dtype.kind not in "biuf":
        raise ValueError(f"{what}: expected a 1-D array of real numbers, got shape {arr.shape} dtype {arr.dtype}")
    if length is not None and len(arr) != length:
        raise ValueError(f"{what}: has {len(arr)} samples, t has {length}")
    return arr


def write_csv(fh, columns, header: bool = True) -> None:
    """Write columns as CSV to the binary file handle ``fh``, in blocks.

    Format: one header row, then one row per sample, ``\\n`` line ends,
    UTF-8 (the numbers are ASCII). A header cell is ``name [unit]``, or
    just ``name`` when the unit is empty (dimensionless), quoted by CSV
    rules only if it holds a comma, quote or line break. Numbers are the
    shortest text that reads back as the same value (Python's ``repr``, or
    the same digits formatted by orjson for float64 columns), so ``float(text)``
    gives back exactly the same float64 (float32 columns are written as
    the float64 of their value); integers as integers, booleans as 0/1.
    NaN and infinities are written ``nan``, ``inf``, ``-inf``, which
    ``float()``, :func:`numpy.loadtxt` and pandas read back.

    Parameters
    ----------
    fh : binary file object
        Written from its current position; not closed.
    columns : sequence of (str, str, array_like)
        ``(name, unit, values)``: 1-D real arrays, all of one length.
    header : bool
        Write the header row (default). ``False`` appends rows only, to
        stream a run chunk by chunk into one file.

    Raises
    ------
    ValueError
        A column is malformed (the message names it); nothing is written.
    """
    cols = _columns(columns)
    if header:
        head = io.StringIO()
        csv.writer(head, lineterminator="\n").writerow(f"{n} [{u}]" if u else n for n, u, _ in cols)
        fh.write(head.getvalue().encode("utf-8"))
    rows = max(1, BLOCK // len(cols))
    line = ",".join(["%r"] * len(cols)) + "\n"
    arrays = [a.astype(np.uint8) if a.dtype.kind == "b" else a for _, _, a in cols]
    fast = _orjson is not None and all(a.dtype == np.float64 for a in arrays)
    for start in range(0, len(arrays[0]), rows):
        if fast:
            block = np.column_stack([a[start:start + rows] for a in arrays])
            if np.all(np.isfinite(block)):
                # compiled formatting of the rows, '[[a,b],[c,d]]' -> 'a,b\nc,d\n'
                text = _orjson.dumps(block, option=_orjson.OPT_SERIALIZE_NUMPY)
                fh.write(text[2:-2].replace(b"],[", b"\n") + b"\n")
                continue
        lists = [a[start:start + rows].tolist() for a in arrays]
        # one %-format per block, values in row order: half the objects of a format per row
        values = tuple(chain.from_iterable(zip(*lists)))
        fh.write((line * len(lists[0]) % values).encode("ascii"))


def write_npz(fh, columns) -> None:
    """Write columns as an uncompressed NumPy ``.npz`` archive to ``fh``.

    One array per column, named by the column's name, with its own dtype;
    plus ``units``, a ``(n, 2)`` string array of ``(name, unit)`` rows, so
    ``dict(np.load(f)["units"].tolist())`` maps each name to its unit.
    Readable by :func:`numpy.load` without ``allow_pickle``. Arrays are
    copied out in 1 MiB pieces, never whole.

    Parameters
    ----------
    fh : binary file object
        Written from its current position; best seekable (zip headers are
        then completed in place); not closed.
    columns : sequence of (str, str, array_like)
        As for :func:`write_csv`; no column may be named ``units``.

    Raises
    ------
    ValueError
        A column is malformed or named ``units``; nothing is written.
    """
    cols = _columns(columns, reserved=("units",))
    units = np.array([[n, u] for n, u, _ in cols], dtype=str)
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, _, arr in cols:
            _write_npy(zf, name, arr)
        _write_npy(zf, "units", units)


def _write_npy(zf: zipfile.ZipFile, name: str, arr: np.ndarray) -> None:
    # np.lib.format.write_array would copy 16 MiB pieces; these are 1 MiB
    with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
        np.lib.format.write_array_header_1_0(member, np.lib.format.header_data_from_array_1_0(arr))
        flat = arr.reshape(-1)
        step = max(1, (1 << 20) // max(arr.itemsize, 1))
        for start in range(0, flat.size, step):
            member.write(flat[start:start + step].tobytes())


def write_table(fh, path, columns, label: str = "output") -> None:
    """Write columns to ``fh`` as CSV or NPZ, as ``path``'s suffix says.

    Parameters
    ----------
    fh : binary file object
        Where to write (e.g. from :meth:`Outputs.open`).
    path : str or os.PathLike
        Only its suffix is used: ``.csv`` (:func:`write_csv`) or ``.npz``
        (:func:`write_npz`), any case.
    columns : sequence of (str, str, array_like)
        ``(name, unit, values)``.
    label : str
        Names the path in messages.

    Raises
    ------
    OutputPathError
        The suffix is not one of :data:`TABLE_SUFFIXES`; check up front with
        ``check_output(path, label, overwrite, suffixes=TABLE_SUFFIXES)``.
    ValueError
        A column is malformed.
    """
    writer = {"csv": write_csv, "npz": write_npz}[table_format(path, label)]
    writer(fh, columns)


def write_simulation_json(fh, metrics: Mapping, units: Mapping, t, signals: Mapping) -> None:
    """Write a simulation result as strict JSON to ``fh``, arrays in blocks.

    The same document as ``json.dumps(SimulationResult.to_dict())``::

        {"metrics": {...}, "units": {...}, "t": [...], "signals": {name: [...]}}

    Floats are written as the shortest text that reads back as the same
    float64, so :func:`json.loads` gives back exactly the values. Metrics
    are converted with ``float``; NaN, infinities and ``None`` become
    ``null``. Non-finite samples (not expected: the simulation stops on
    them) are ``null`` too, so the file stays strict JSON.

    Parameters
    ----------
    fh : binary file object
        Written from its current position; not closed.
    metrics : mapping of str to float
    units : mapping of str to str
    t : array_like
        1-D, the output times.
    signals : mapping of str to array_like
        1-D real arrays of ``len(t)`` samples, states included, in order.

    Raises
    ------
    ValueError
        ``t`` or a signal is not a 1-D real array of ``len(t)`` samples, or
        a metric is not a number (the message names it); nothing is written.
    """
    t = _real_1d("t", t)
    arrays = {str(k): _real_1d(f"signals[{k!r}]", v, len(t)) for k, v in signals.items()}
    head = {"metrics": {k: _metric(k, v) for k, v in metrics.items()}, "units": dict(units)}
    fh.write(json.dumps(head, allow_nan=False)[:-1].encode() + b', "t": ')
    _write_json_array(fh, t)
    fh.write(b', "signals": {')
    for i, (name, arr) in enumerate(arrays.items()):
        fh.write((", " if i else "").encode() + json.dumps(name).encode() + b": ")
        _write_json_array(fh, arr)
    fh.write(b"}}")


def _metric(name, value) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"metrics[{name!r}]: expected a number or None, got {value!r}") from None
    return v if math.isfinite(v) else None


def _write_json_array(fh, arr: np.ndarray) -> None:
    fh.write(b"[")
    for start in range(0, len(arr), BLOCK):
        fh.write((", " if start else "").encode() + _json_items(arr[start:start + BLOCK]).encode())
    fh.write(b"]")


def _json_items(block: np.ndarray) -> str:
    """``block`` as JSON list items, without the brackets.

    With orjson (a dependency), float64 blocks are formatted in compiled
    code, twenty times faster than Python's ``repr``: the shortest text that
    reads back as the same float64, non-finite values as ``null``.
    """
    if _orjson is not None and block.dtype == np.float64:
        return _orjson.dumps(np.ascontiguousarray(block), option=_orjson.OPT_SERIALIZE_NUMPY)[1:-1].decode()
    items = block.tolist()
    try:
        text = json.dumps(items, allow_nan=False)  # the C encoder: repr of each float
    except ValueError:
        text = json.dumps([x if math.isfinite(x) else None for x in items])
    return text[1:-1]
