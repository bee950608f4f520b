"""Compiled C libraries, built once per content and verified before every load.

:func:`build_c_library` turns the text of a generated C library (the header
and source of :func:`wmr_control.engine.ccode.c_library`) into the path of a
shared object that may be given to ``ctypes.CDLL`` (or
:class:`~wmr_control.engine.ccode.CController`):

- **Content-addressed.** The entry ``<cache>/c/<prefix>_<digest>/`` is named
  by a SHA-256 of the header, the source, the compiler command (``$CC`` split
  with ``shlex``, its program's path, size and time), the flags
  (:data:`~wmr_control.engine.ccode.CFLAGS` ``-shared -fPIC -lm``) and the
  platform. It holds ``<prefix>.h``, ``<prefix>.c``, ``lib<prefix>.so`` and
  ``lib<prefix>.so.sha256`` (the SHA-256 of the three, ``sha256sum`` format).
- **Built from memory, published whole.** The library is compiled from the
  text in memory, in a private staging folder (mode 0o700) of the cache's
  ``c`` folder, its sidecar written, then the folder renamed into place: an
  entry is complete or absent. One ``fcntl`` lock per entry (and a thread
  lock) serialises builders, so two threads or processes build it once.
- **Trusted folder, verified files.** The cache folder and its ``c`` folder
  must pass :func:`wmr_control.engine.cache.trusted_folder` (this user's,
  writable by no one else, nor the folders above). Before every return the
  entry folder and each file are checked (owner, mode, a regular file), the
  header and source are compared with the text in memory and the library
  with its recorded SHA-256. A library or source that was planted, edited,
  truncated, given to another user or made writable by others is never
  loaded: the entry is removed and the library is built in a private
  temporary folder of this process (mode 0o700, removed at exit), with one
  :class:`CBuildWarning` (a ``RuntimeWarning``). An untrusted, read-only or
  full cache falls back to the same private build.

What it cannot tell apart: someone who can write this user's private cache
folder (this user, or root) can plant a library together with a matching
sidecar; the folder checks are what keeps others out.
"""

from __future__ import annotations

import atexit
import json
import os
import platform
import shutil
import sys
import tempfile
import threading
import warnings
from pathlib import Path

from wmr_control.engine import cache as _cache
from wmr_control.engine.cache import (
    C_FOLDER,
    _names,
    _read_private,
    _remove,
    _sha256,
    c_entry_problem,
)
from wmr_control.engine.ccode import (
    _ident,
    compiler_command,
    run_compiler,
    shared_library_command,
)

__all__ = [
    "C_FOLDER",
    "CBuildError",
    "CBuildWarning",
    "build_c_library",
    "c_entry_problem",
    "library_digest",
]

STAGE = ".stage-"
#: The format of an entry (in its digest: a new layout gets new names).
LAYOUT = 1


class CBuildWarning(_cache.CacheWarning, RuntimeWarning):
    """A cached C library (or the cache folder) was not used; built privately."""


class CBuildError(RuntimeError):
    """Neither the cache nor a private temporary folder could hold the library."""


_LOCK = threading.Lock()
_THREAD_LOCKS: dict = {}
_PRIVATE: dict = {}  # name -> (path, sha256) of the libraries built privately
_PRIVATE_ROOT: list = []


def _compiler_identity(cc: list[str]) -> list:
    """The compiler's program by real path, size and modification time: an
    upgraded compiler gives another key."""
    real = os.path.realpath(cc[0])
    try:
        st = os.stat(real)
        return [real, st.st_size, st.st_mtime_ns]
    except OSError:  # pragma: no cover - compiler_command found it
        return [real, None, None]


def library_digest(header: str, source: str, cc: list[str] | None = None) -> str:
    """The digest an entry is named by: SHA-256 of the header, the source,
    the compiler command and identity, the flags and the platform."""
    cc = compiler_command() if cc is None else list(cc)
    material = {
        "layout": LAYOUT,
        "header": header,
        "source": source,
        "cc": cc,
        "cc_identity": _compiler_identity(cc),
        "flags": shared_library_command([], "<prefix>.c", "lib<prefix>.so"),
        "platform": [sys.platform, platform.machine(), platform.libc_ver()],
    }
    return _sha256(json.dumps(material, sort_keys=True).encode())[:24]


def _write_new(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _compile_into(stage: Path, prefix: str, header: str, source: str, cc: list[str]) -> None:
    """Write the text into the (private, empty) ``stage``, compile it there
    and record the SHA-256 of the three files."""
    h_name, c_name, lib_name, side_name = _names(prefix)
    _write_new(stage / h_name, header.encode())
    _write_new(stage / c_name, source.encode())
    run_compiler(shared_library_command(cc, c_name, lib_name), cwd=stage)
    lib = stage / lib_name
    os.chmod(lib, 0o700)
    with open(lib, "rb") as fh:
        os.fsync(fh.fileno())
    lines = [
        f"{_sha256(data)}  {name}"
        for name, data in (
            (h_name, header.encode()),
            (c_name, source.encode()),
            (lib_name, lib.read_bytes()),
        )
    ]
    _write_new(stage / side_name, ("\n".join(lines) + "\n").encode())


def _build_entry(folder: Path, name: str, prefix: str, header: str, source: str, cc) -> None:
    """Build the entry ``folder/name`` in a staging folder and rename it into
    place (the lock is held); nothing is left behind on failure."""
    stage = Path(tempfile.mkdtemp(prefix=STAGE, dir=folder))
    try:
        _compile_into(stage, prefix, header, source, cc)
        os.rename(stage, folder / name)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _private_root() -> Path:
    if not _PRIVATE_ROOT:
        root = Path(tempfile.mkdtemp(prefix="wmr-c-"))  # mode 0o700
        atexit.register(shutil.rmtree, root, True)
        _PRIVATE_ROOT.append(root)
    return _PRIVATE_ROOT[0]


def _private_build(name: str, prefix: str, header: str, source: str, cc, why: str) -> Path:
    """The library built in this process's private temporary folder (one
    warning saying why the cache was not used)."""
    lib_name = _names(prefix)[2]
    hit = _PRIVATE.get(name)
    if hit is not None:
        path, digest = hit
        try:
            if _sha256(_read_private(path)) == digest:
                return path
        except (OSError, _cache.UnsafeCacheError):
            pass
    warnings.warn(
        f"wmr-control: compiled C library {prefix} not taken from the cache: {why}; "
        "built in a private temporary folder",
        CBuildWarning,
        stacklevel=3,
    )
    try:
        root = _private_root()
        _cache.check_private_folder(root)
        target = root / name
        _remove(target)
        target.mkdir(mode=0o700)
        _compile_into(target, prefix, header, source, cc)
        path = target / lib_name
        _PRIVATE[name] = (path, _sha256(_read_private(path)))
    except (OSError, _cache.UnsafeCacheError) as exc:
        raise CBuildError(
            f"the C library {prefix} cannot be built in a private temporary folder either: "
            f"{getattr(exc, 'strerror', None) or exc}"
        ) from None
    return path


def _thread_lock(name: str) -> threading.Lock:
    with _LOCK:
        return _THREAD_LOCKS.setdefault(name, threading.Lock())


def build_c_library(prefix: str, header: str, source: str) -> Path:
    """The path of the compiled, verified shared object of this C library
    (module doc): taken from the cache when its entry checks out, else built
    there (once, under a lock), else built privately with a warning.

    Parameters
    ----------
    prefix : str
        The library's prefix (a C identifier): the source includes
        ``"<prefix>.h"`` and the file is ``lib<prefix>.so``.
    header, source : str
        The text of ``<prefix>.h`` and ``<prefix>.c``.

    Raises
    ------
    CompilerNotFound
        No compiler, or ``$CC`` names none (one line).
    CompilerError
        The compiler failed (one line: its command and first error).
    CBuildError
        Not even a private temporary folder could hold it.
    """
    prefix = _ident(prefix, "prefix")
    cc = compiler_command()
    name = f"{prefix}_{library_digest(header, source, cc)}"
    lib_name = _names(prefix)[2]
    with _thread_lock(name):
        if name in _PRIVATE:
            return _private_build(name, prefix, header, source, cc, "built privately before")
        root = _cache.trusted_folder()
        folder = _cache.trusted_folder(root / C_FOLDER) if root is not None else None
        if folder is None:
            why = "the cache folder cannot be used (see the CacheWarning)"
            return _private_build(name, prefix, header, source, cc, why)
        entry = folder / name
        try:
            with _cache.entry_lock(folder, name):
                problem = c_entry_problem(entry, header, source)
                if problem is None:
                    return entry / lib_name
                if problem != "absent":
                    _remove(entry)
                    return _private_build(name, prefix, header, source, cc, problem)
                _build_entry(folder, name, prefix, header, source, cc)
                problem = c_entry_problem(entry, header, source)
                if problem is None:
                    return entry / lib_name
                _remove(entry)
        except OSError as exc:
            problem = f"{folder} cannot be written ({exc.strerror or exc})"
        return _private_build(name, prefix, header, source, cc, problem)
