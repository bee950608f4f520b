"""Where generated code (and numba's machine code for it) is kept on disk,
and why it can be trusted.

The cache only ever runs code this process would have generated:

- **Private folders only.** Code is imported, and numba's on-disk cache is
  used, only from a folder owned by this user (or root) that no one else can
  write, below folders that no one else can rename it out of (owned by this
  user or root, not writable by others unless sticky, like ``/tmp``). A
  folder that fails is not used: a warning names it and its mode, and the
  code is compiled in memory (:func:`trusted_folder`).
- **Every file verified on load.** A keyed module (its name digested from
  what generates it, :func:`load_module`) has a sidecar ``<stem>.sha256``
  with the SHA-256 of its content and :func:`code_key`; a file that does not
  match (edited, truncated, another code version) is regenerated with a
  warning, and numba's machine code for it removed. Content-addressed
  modules (:func:`import_source`) are compared with the
  source the caller generated. Imports run the verified bytes held in
  memory, never a second read of the file, and no ``.pyc`` is written or read.
- **Atomic writes and a lock per entry.** Files are written to a temporary
  name and renamed; the generation and writing of one entry is serialised
  across processes by an ``fcntl`` lock (``locks/<stem>.lock``).
- **Degrade, never fail forever.** A read-only, full or broken cache
  folder, a module that does not import, a numba cache that does not load:
  each gives one warning and the code is compiled in memory; a broken entry
  is removed so that the next run regenerates it.

``wmr-control cache info|clear|prune`` shows and manages the folder
(:func:`cache_info`, :func:`clear_cache`, :func:`prune_cache`), the compiled
C libraries of :mod:`wmr_control.engine.c_build` (``c/``) too; none of them
follows a symbolic link out of the folder.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.abc
import importlib.util
import os
import shutil
import stat
import sys
import time
import warnings
from pathlib import Path

from symbolic.program import Program, program_source, source_digest

__all__ = [
    "CacheWarning",
    "UnsafeCacheError",
    "cache_dir",
    "cache_info",
    "check_private_folder",
    "clear_cache",
    "code_key",
    "entry_lock",
    "environment",
    "load_module",
    "numba_cache_allowed",
    "prune_cache",
    "purge_entry",
    "trusted_folder",
    "StaleCacheEntry",
    "import_source",
    "python_function",
    "write_atomically",
]

#: Files of the package whose content shapes generated code (relative to the
#: repository root): the key of every cache entry covers them.
GENERATING = (
    "symbolic/*.py",
    "wmr_control/core/*.py",
    "wmr_control/engine/*.py",
    "wmr_control/blocks/*.py",
    "wmr_control/loop/*.py",
    "wmr_control/studies/batch.py",
)
SIDECAR = ".sha256"
LOCKS = "locks"


class CacheWarning(UserWarning):
    """The cache folder or one of its files was not used (and why)."""


class UnsafeCacheError(RuntimeError):
    """A folder or file of the cache can be written by another user."""


def cache_dir() -> Path:
    """``$WMR_CONTROL_CACHE`` if set, else ``$XDG_CACHE_HOME/wmr-control`` or
    ``~/.cache/wmr-control``. Files there are named by the content that
    generates them, so deleting the folder only costs regeneration."""
    root = os.environ.get("WMR_CONTROL_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wmr-control"


# --------------------------------------------------------------------------
# What shapes the code
# --------------------------------------------------------------------------

_KEY: dict = {}


def environment() -> dict:
    """Versions and options that change the generated or compiled code."""
    import importlib.metadata as md

    import numpy
    import sympy

    env = {
        "python": sys.version,
        "cache_tag": sys.implementation.cache_tag,
        "numpy": numpy.__version__,
        "sympy": sympy.__version__,
    }
    try:
        env["wmr-control"] = md.version("wmr-control")
    except md.PackageNotFoundError:  # pragma: no cover - a bare source tree
        env["wmr-control"] = "source"
    for dist in ("numba", "llvmlite"):
        try:
            env[dist] = md.version(dist)
        except md.PackageNotFoundError:  # pragma: no cover - numba is a core dependency
            env[dist] = None
    try:
        import llvmlite.binding as llvm  # 25 ms; numba's own import is 0.5 s

        env["llvm"] = ".".join(map(str, llvm.llvm_version_info))
    except ImportError:  # pragma: no cover
        env["llvm"] = None
    # numba's options (NUMBA_OPT, NUMBA_FASTMATH, NUMBA_CPU_NAME ...)
    env["numba_options"] = {k: v for k, v in sorted(os.environ.items()) if k.startswith("NUMBA_")}
    return env


def code_key() -> str:
    """A digest of every generating module (:data:`GENERATING`) and of
    :func:`environment`: what a cache entry's name and sidecar are keyed by."""
    if "key" not in _KEY:
        import json

        root = Path(__file__).resolve().parents[2]
        h = hashlib.sha256()
        for pattern in GENERATING:
            for path in sorted(root.glob(pattern)):
                h.update(path.relative_to(root).as_posix().encode() + b"\0")
                h.update(path.read_bytes() + b"\0")
        h.update(json.dumps(environment(), sort_keys=True).encode())
        _KEY["key"] = h.hexdigest()[:20]
    return _KEY["key"]


# --------------------------------------------------------------------------
# Trust: owner and mode of folders and files
# --------------------------------------------------------------------------

_WARNED: set = set()
_CHECKED: dict = {}


def warn_once(message: str) -> None:
    """A :class:`CacheWarning`, once per process and message."""
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, CacheWarning, stacklevel=3)


def _mode(st) -> str:
    return oct(stat.S_IMODE(st.st_mode))


def _owner_ok(st) -> bool:
    return st.st_uid in (os.getuid(), 0)


def check_private_folder(folder: Path) -> None:
    """Raise :class:`UnsafeCacheError` unless ``folder`` is a directory of this
    user that only this user can write, and every folder above it is owned
    by this user or root and not writable by others (or sticky)."""
    folder = Path(folder)
    st = os.lstat(folder)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise UnsafeCacheError(f"{folder}: not a folder (a symbolic link or a file)")
    if st.st_uid != os.getuid():
        raise UnsafeCacheError(
            f"{folder}: owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
        )
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(
            f"{folder}: mode {_mode(st)} lets other users write into it (needs 0o700 or 0o755)"
        )
    for parent in folder.resolve().parents:
        pst = os.stat(parent)
        if not _owner_ok(pst):
            raise UnsafeCacheError(
                f"{folder}: the folder above it, {parent}, is owned by uid {pst.st_uid}"
            )
        if pst.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not pst.st_mode & stat.S_ISVTX:
            raise UnsafeCacheError(
                f"{folder}: the folder above it, {parent}, has mode {_mode(pst)} (others can "
                "replace what is below it)"
            )


def check_private_file(path: Path) -> None:
    """Raise :class:`UnsafeCacheError` unless ``path`` is a regular file of
    this user that others cannot write."""
    st = os.lstat(path)
    if not stat.S_ISREG(st.st_mode):
        raise UnsafeCacheError(f"{path}: not a regular file")
    if st.st_uid != os.getuid():
        raise UnsafeCacheError(f"{path}: owned by uid {st.st_uid}, not by this user")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(f"{path}: mode {_mode(st)} lets other users change it")


def _make_private(folder: Path) -> None:
    if not folder.exists():
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)


def trusted_folder(folder: Path | None = None) -> Path | None:
    """``folder`` (default :func:`cache_dir`, created with mode 0o700) when
    code may be imported from it and written into it; else ``None`` after one
    warning naming the folder and why (then compile in memory)."""
    folder = Path(cache_dir() if folder is None else folder)
    key = str(folder)
    now = time.monotonic()
    hit = _CHECKED.get(key)
    if hit is not None and now - hit[1] < 1.0:
        return hit[0]
    result: Path | None = folder
    try:
        _make_private(folder)
        check_private_folder(folder)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OSError(f"{folder}: not writable")
    except UnsafeCacheError as exc:
        warn_once(f"wmr-control cache not used: {exc}; compiling in memory")
        result = None
    except OSError as exc:
        warn_once(
            f"wmr-control cache {folder} cannot be used ({exc.strerror or exc}); "
            "compiling in memory"
        )
        result = None
    _CHECKED[key] = (result, now)
    return result


def numba_cache_folder(folder: Path) -> Path:
    """Where numba keeps the machine code of modules in ``folder``."""
    custom = os.environ.get("NUMBA_CACHE_DIR")
    if custom:
        return Path(custom)
    return Path(folder) / "__pycache__"


def numba_cache_allowed(folder: Path, stem: str) -> bool:
    """Whether numba may keep (and load, its index files are pickles) the
    machine code of module ``stem`` of ``folder`` on disk: its cache folder
    is private and every file of the entry is this user's and not writable
    by others (those that are not are removed, with a warning)."""
    nb_folder = numba_cache_folder(folder)
    try:
        _make_private(nb_folder)
        check_private_folder(nb_folder)
    except (OSError, UnsafeCacheError) as exc:
        warn_once(f"numba's cache not used: {exc}; compiling in memory")
        return False
    for path in nb_folder.glob(f"{stem}.*"):
        try:
            check_private_file(path)
        except UnsafeCacheError as exc:
            warn_once(f"numba's cache file removed: {exc}")
            with contextlib.suppress(OSError):
                path.unlink()
        except OSError:
            pass
    return True


def purge_entry(folder: Path, stem: str) -> None:
    """Remove a cache entry: its module, sidecar and numba's files."""
    folder = Path(folder)
    for path in (folder / f"{stem}.py", folder / f"{stem}{SIDECAR}"):
        with contextlib.suppress(OSError):
            path.unlink()
    for path in numba_cache_folder(folder).glob(f"{stem}.*"):
        with contextlib.suppress(OSError):
            path.unlink()


@contextlib.contextmanager
def entry_lock(folder: Path | None, stem: str):
    """An exclusive ``fcntl`` lock on one cache entry (across processes); no
    lock when ``folder`` is None or locks cannot be taken."""
    if folder is None:
        yield
        return
    import fcntl

    fd = None
    try:
        locks = Path(folder) / LOCKS
        _make_private(locks)
        fd = os.open(locks / f"{stem}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        if fd is not None:
            os.close(fd)
        fd = None
    try:
        yield
    finally:
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def read_sidecar(folder: Path, stem: str) -> tuple[str, str] | None:
    """``(sha256, code_key)`` recorded for an entry, or None."""
    path = Path(folder) / f"{stem}{SIDECAR}"
    try:
        check_private_file(path)
        parts = path.read_text().split()
    except (OSError, UnicodeError, UnsafeCacheError):
        return None
    return (parts[0], parts[1]) if len(parts) == 2 else None


def write_sidecar(folder: Path, stem: str, text: str) -> None:
    write_atomically(Path(folder) / f"{stem}{SIDECAR}", f"{sha256_text(text)} {code_key()}\n")


def _read_verified(folder: Path, stem: str) -> str | None:
    """The content of a keyed entry when it matches its sidecar (this code
    version), else None (with a warning when a file was there)."""
    path = Path(folder) / f"{stem}.py"
    if not path.exists():
        return None
    try:
        check_private_file(path)
        text = path.read_bytes().decode()
    except (OSError, UnicodeError, UnsafeCacheError) as exc:
        warn_once(f"wmr-control cache: {path} cannot be used ({exc}); regenerating it")
        return None
    recorded = read_sidecar(folder, stem)
    if recorded is None or recorded[0] != sha256_text(text):
        warn_once(
            f"wmr-control cache: {path} does not match its recorded SHA-256 (edited or "
            "corrupted); regenerating it"
        )
        return None
    if recorded[1] != code_key():
        return None  # written by another code version: regenerated silently
    return text


def load_module(stem: str, make_source):
    """The generated module ``stem`` from the cache folder, generating its
    source with ``make_source()`` when it is absent or does not match its
    sidecar (module doc); compiled in memory when the folder cannot be used.

    The one place where keyed generated code is read from disk.
    """
    if stem in sys.modules:
        return sys.modules[stem]
    folder = trusted_folder()
    if folder is None:
        return import_source(make_source(), stem, None)
    with entry_lock(folder, stem):
        text = _read_verified(folder, stem)
        if text is None:
            purge_entry(folder, stem)
            text = make_source()
        try:
            return import_source(text, stem, folder, locked=True)
        except Exception as exc:  # a module that does not run: never kept
            purge_entry(folder, stem)
            warn_once(f"wmr-control cache: {stem} failed to import ({exc}); regenerated")
            return import_source(make_source(), stem, None)


# --------------------------------------------------------------------------
# info, clear, prune
# --------------------------------------------------------------------------


# -- the compiled C libraries' entries (wmr_control.engine.c_build builds them) --------------

#: The cache's sub-folder of compiled C libraries.
C_FOLDER = "c"
SIDECAR = ".sha256"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _names(prefix: str) -> tuple[str, str, str, str]:
    lib = f"lib{prefix}.so"
    return f"{prefix}.h", f"{prefix}.c", lib, lib + SIDECAR


def _prefix_of(entry: Path) -> str:
    """The prefix of an entry folder ``<prefix>_<digest>``."""
    return entry.name.rsplit("_", 1)[0]


def _read_private(path: Path) -> bytes:
    """The bytes of a regular file of this user that others cannot write
    (opened without following a symbolic link)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeCacheError(f"{path}: not a regular file")
        if st.st_uid != os.getuid():
            raise UnsafeCacheError(f"{path}: owned by uid {st.st_uid}, not by this user")
        if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            raise UnsafeCacheError(
                f"{path}: mode {oct(stat.S_IMODE(st.st_mode))} lets other users change it"
            )
        return fh.read()


def c_entry_problem(entry: Path, header: str | None = None, source: str | None = None):
    """None when the entry folder may be loaded from, else why not (one
    line); ``"absent"`` when there is none. With ``header`` and ``source``,
    its files must also hold exactly that text."""
    entry = Path(entry)
    try:
        os.lstat(entry)
    except FileNotFoundError:
        return "absent"
    except OSError as exc:
        return f"{entry}: {exc.strerror or exc}"
    h_name, c_name, lib_name, side_name = _names(_prefix_of(entry))
    try:
        check_private_folder(entry)
        recorded = {}
        for line in _read_private(entry / side_name).decode().splitlines():
            digest, _, name = line.partition("  ")
            recorded[name] = digest
        data = {name: _read_private(entry / name) for name in (h_name, c_name, lib_name)}
    except FileNotFoundError as exc:
        return f"{exc.filename} is missing"
    except (OSError, UnicodeError, UnsafeCacheError) as exc:
        return str(exc)
    for name, content in data.items():
        if recorded.get(name) != _sha256(content):
            return (
                f"{entry / name} does not match its recorded SHA-256 (edited, truncated or planted)"
            )
    for name, text in ((h_name, header), (c_name, source)):
        if text is not None and data[name] != text.encode():
            return f"{entry / name} is not the code generated for it"
    return None


def _remove(path: Path) -> None:
    """Remove an entry folder (or whatever is at its name) without following
    a symbolic link."""
    with contextlib.suppress(OSError):
        if path.is_symlink() or not path.is_dir():
            path.unlink()
        else:
            shutil.rmtree(path)


def c_entries(root: Path) -> dict:
    """``{"c/<name>": [files]}`` of the entry folders under ``root/c`` (and
    staging folders left by a killed build), never following a symbolic
    link: a ``c`` that is a link gives the link itself as its one file."""
    folder = Path(root) / C_FOLDER
    out: dict = {}
    try:
        st = os.lstat(folder)
    except OSError:
        return out
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        return {C_FOLDER: [folder]}
    for item in os.scandir(folder):
        if item.name == LOCKS:
            continue
        path = Path(item.path)
        if item.is_dir(follow_symlinks=False):
            files = [path / f for f in sorted(os.listdir(path))] or [path]
            out[f"{C_FOLDER}/{item.name}"] = files
        else:
            out[f"{C_FOLDER}/{item.name}"] = [path]
    return out


def c_entry_current(root: Path, stem: str) -> bool:
    """Whether a current run could use this entry: a folder whose files
    match their sidecar (:func:`c_entry_problem`), not a staging folder."""
    name = stem.split("/", 1)[-1]
    if stem == C_FOLDER or name.startswith("."):
        return False
    return c_entry_problem(Path(root) / C_FOLDER / name) is None


def remove_c_entry(root: Path, stem: str) -> int:
    """Remove one entry of :func:`c_entries` (no link followed); the number of files."""
    entries = c_entries(root)
    files = entries.get(stem, [])
    path = Path(root) / stem
    n = sum(1 for f in files if f != path)
    _remove(path)
    return max(n, 1) if files else 0


def _real_dir(path: Path) -> bool:
    """Whether ``path`` is a folder itself (not a symbolic link to one)."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def _files_named(folder: Path, prefix: str = "wmr_"):
    """The entries of ``folder`` whose name starts with ``prefix`` that are
    files or symbolic links (a link is listed, never followed)."""
    for item in os.scandir(folder):
        if item.name.startswith(prefix) and not item.is_dir(follow_symlinks=False):
            yield Path(item.path)


def _entries(folder: Path) -> dict:
    """``{stem: [paths]}`` of every file of the cache folder, never following
    a symbolic link out of it: the modules, numba's machine code
    (``__pycache__``; a ``__pycache__`` that is a link is itself an entry,
    its target untouched) and the compiled C libraries (``c/<name>``,
    :mod:`wmr_control.engine.c_build`)."""
    entries: dict = {}
    if not _real_dir(folder):
        return entries
    for path in _files_named(folder):
        entries.setdefault(path.name.split(".", 1)[0], []).append(path)
    nb = numba_cache_folder(folder)
    inside = nb == Path(folder) / "__pycache__"
    if _real_dir(nb):
        for path in _files_named(nb):
            entries.setdefault(path.name.split(".", 1)[0], []).append(path)
    elif inside and nb.is_symlink():
        entries[nb.name] = [nb]
    entries.update(c_entries(folder))
    return entries


def _unlink(path: Path) -> int:
    """Remove a file or a symbolic link (never what a link points to); a
    C library's entry folder as a whole. The number of files removed."""
    try:
        if _real_dir(path):
            n = sum(len(files) for _, _, files in os.walk(path))
            shutil.rmtree(path)
            return n
        path.unlink()
        return 1
    except OSError:
        return 0


def _remove_entry(folder: Path, stem: str, paths) -> int:
    if stem.startswith("c/") or stem == "c":
        return remove_c_entry(folder, stem)
    return sum(_unlink(path) for path in paths)


def _entry_current(folder: Path, stem: str, paths) -> bool:
    """Whether a current run would use this entry: a content-addressed module
    (its name ends with the digest of its content) that matches its sidecar;
    a keyed module whose sidecar has its SHA-256 and this code key; a data
    file (``.json``). Machine code or a sidecar without its module is not."""
    from symbolic.program import source_digest

    if stem == "c" or stem.startswith("c/"):
        return c_entry_current(folder, stem)
    if any(p.is_symlink() for p in paths):
        return False  # a link in the cache is never used (nor followed)
    module = folder / f"{stem}.py"
    if not module.exists():
        return all(p.suffix == ".json" and p.parent == folder for p in paths)
    try:
        text = module.read_text()
    except (OSError, UnicodeError):
        return False
    recorded = read_sidecar(folder, stem)
    if stem.endswith(source_digest(text)):
        return recorded is None or recorded[0] == sha256_text(text)
    return recorded is not None and recorded == (sha256_text(text), code_key())


def cache_info(folder: Path | None = None) -> dict:
    """What the cache holds: folder, whether it is trusted (and why not),
    entries, files, bytes, and the entries that a current run would not use
    (a sidecar of another code version, or a mismatched file)."""
    folder = Path(cache_dir() if folder is None else folder)
    info = {"folder": str(folder), "exists": folder.is_dir(), "trusted": True, "problem": None}
    if folder.is_dir():
        try:
            check_private_folder(folder)
        except (OSError, UnsafeCacheError) as exc:
            info["trusted"], info["problem"] = False, str(exc)
    entries = _entries(folder)
    stale = [stem for stem, paths in entries.items() if not _entry_current(folder, stem, paths)]
    info.update(
        entries=len(entries),
        files=sum(len(p) for p in entries.values()),
        bytes=sum(_size(p) for ps in entries.values() for p in ps),
        stale=sorted(stale),
        code_key=code_key(),
    )
    return info


def _size(path: Path) -> int:
    try:
        return os.lstat(path).st_size
    except OSError:
        return 0


def _last_use(path: Path) -> float:
    try:
        st = os.lstat(path)
    except OSError:
        return 0.0
    return max(st.st_atime, st.st_mtime)


def clear_cache(folder: Path | None = None) -> int:
    """Remove every entry of the cache folder (modules, numba's machine code,
    compiled C libraries; a symbolic link is removed, never followed); the
    number of files removed."""
    folder = Path(cache_dir() if folder is None else folder)
    return sum(_remove_entry(folder, stem, paths) for stem, paths in _entries(folder).items())


def prune_cache(folder: Path | None = None, *, older_than_days: float | None = None) -> int:
    """Remove the entries a current run would not use (:func:`cache_info`'s
    ``stale``), and with ``older_than_days`` those not used for that long;
    the number of files removed."""
    folder = Path(cache_dir() if folder is None else folder)
    info = cache_info(folder)
    doomed = set(info["stale"])
    if older_than_days is not None:
        limit = time.time() - older_than_days * 86400.0
        for stem, paths in _entries(folder).items():
            if all(_last_use(p) < limit for p in paths):
                doomed.add(stem)
    return sum(
        _remove_entry(folder, stem, paths)
        for stem, paths in _entries(folder).items()
        if stem in doomed
    )


# --------------------------------------------------------------------------
# writing and importing generated modules
# --------------------------------------------------------------------------


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (mode 0o600,
    ``fsync``) and ``os.replace``; the folder is created with mode 0o700.

    A module (``.py``) gets a sidecar ``<stem>.sha256`` first, recording its
    SHA-256 and the code key (:func:`wmr_control.engine.code_key`), so
    that a later load can tell this file from an edited or foreign one.
    """
    path = Path(path)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    if path.suffix == ".py":
        digest = hashlib.sha256(text.encode()).hexdigest()
        _write(path.with_name(path.stem + SIDECAR), f"{digest} {code_key()}\n")
    _write(path, text)


def _write(path: Path, text: str) -> None:
    from wmr_control.core.atomic import atomic_write_bytes

    atomic_write_bytes(path, text.encode(), mode=0o600)


class StaleCacheEntry(RuntimeError):
    """A cached module read back from disk did not match what was recorded
    when it was written; it has been removed (generate it again)."""


class _VerifiedLoader(importlib.abc.SourceLoader):
    """Runs the verified source held in memory: never a second read of the
    file, never a ``.pyc`` (``path_stats`` refuses, so none is read or written)."""

    def __init__(self, source: str, filename: str) -> None:
        self._source, self._filename = source, filename

    def get_filename(self, fullname):
        return self._filename

    def get_data(self, path):
        return self._source.encode()

    def path_stats(self, path):
        raise OSError("generated modules are never cached as bytecode")


def _verify_on_disk(source: str, stem: str, folder: Path) -> None:
    """Make ``folder/stem.py`` hold ``source`` (lock held): check the file
    that is there against the source and its sidecar, rewrite what differs."""

    path = folder / f"{stem}.py"
    digest = hashlib.sha256(source.encode()).hexdigest()
    on_disk = None
    if path.exists() or path.is_symlink():
        try:
            check_private_file(path)
            on_disk = path.read_bytes().decode()
        except (OSError, UnicodeError, UnsafeCacheError) as exc:
            warn_once(f"wmr-control cache: {path} cannot be used ({exc}); rewriting it")
    if on_disk == source:
        recorded = read_sidecar(folder, stem)
        named = stem.endswith(source_digest(source))
        if recorded is None and not named:
            write_sidecar(folder, stem, source)  # written before sidecars existed
        elif recorded is not None and recorded[0] != digest and not named:
            # The caller read this file from disk, and it is not what was written.
            purge_entry(folder, stem)
            raise StaleCacheEntry(
                f"{path} does not match its recorded SHA-256 (edited or corrupted); removed, "
                "it is generated again on the next load"
            )
        return
    if on_disk is not None:
        warn_once(f"wmr-control cache: {path} does not match the code generated for it; rewritten")
    purge_entry(folder, stem)
    write_atomically(path, source)


def import_source(source: str, stem: str, folder: Path | None, *, locked: bool = False):
    """Import generated ``source`` as the module ``stem``.

    With ``folder`` a trusted cache folder
    (:func:`wmr_control.engine.trusted_folder`), the source is kept
    there as ``stem.py`` (written once, atomically, under the entry's lock;
    a file that differs from ``source`` is rewritten with a warning) — a
    file is what numba's on-disk cache and tracebacks need. The module runs
    the verified ``source`` held in memory. With ``folder`` None, or one
    that cannot be trusted or written, it is imported from memory only.

    The module gets ``NUMBA_CACHE``: whether numba may keep its machine
    code on disk (:func:`wmr_control.engine.numba_cache_allowed`).
    """
    digest = hashlib.sha256(source.encode()).hexdigest()
    module = sys.modules.get(stem)
    if module is not None and getattr(module, "__wmr_sha256__", None) == digest:
        return module

    trusted = trusted_folder(folder) if folder is not None else None
    numba_cache = False
    filename = f"<wmr-control generated {stem}>"
    if trusted is not None:
        try:
            if locked:
                _verify_on_disk(source, stem, trusted)
            else:
                with entry_lock(trusted, stem):
                    _verify_on_disk(source, stem, trusted)
            filename = str(trusted / f"{stem}.py")
            numba_cache = numba_cache_allowed(trusted, stem)
        except OSError as exc:
            warn_once(
                f"wmr-control cache {trusted} cannot be written ({exc.strerror or exc}); "
                "compiling in memory"
            )
    loader = _VerifiedLoader(source, filename)
    spec = importlib.util.spec_from_loader(stem, loader, origin=filename)
    module = importlib.util.module_from_spec(spec)
    module.__file__ = filename
    module.__wmr_sha256__ = digest
    module.NUMBA_CACHE = numba_cache
    if filename.startswith("<"):
        import linecache

        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    sys.modules[stem] = module
    try:
        loader.exec_module(module)
    except BaseException:
        sys.modules.pop(stem, None)
        raise
    return module


def python_function(program: Program, folder: Path):
    """The function of ``program`` (Python flavour, catching a division by
    zero), imported from a content-addressed file in ``folder``. The source
    is generated here from SymPy expressions, never taken from a user."""
    source = program_source(program, catch_zero_division=True)
    module = import_source(source, f"wmr_law_{source_digest(source)}", folder)
    return getattr(module, program.name)
