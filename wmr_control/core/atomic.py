"""Results written whole or not at all.

- :func:`atomic_write_bytes` / :func:`atomic_write_text` write a file through
  a temporary file in the same folder, ``fsync`` it, and ``os.replace`` it
  over the target: a reader sees the old file or the new one, never a part.
- :class:`ResultFolder` writes a *set* of files into one folder as one
  commit. Files are staged in a hidden sub-folder; :meth:`ResultFolder.commit`
  writes a manifest (files with their SHA-256, settings, versions) into the
  stage, then a journal listing the renames, then moves the files into place
  (the manifest last) and removes the journal. A writer killed before the
  journal exists leaves the previous result untouched; one killed after it
  leaves a journal that the next :class:`ResultFolder` or
  :func:`read_results` completes (roll-forward), so the folder always reads
  as the previous complete result or the new complete one.
- A second concurrent writer into the same folder is refused with
  :class:`ConcurrentWriterError` (an ``fcntl`` lock on ``.wmr-control.lock``).
- :func:`check_output_path` checks, before any work, that a file can be
  created at a path; the command line turns its :class:`UsageError` into one
  line on stderr and exit status 2.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

__all__ = [
    "ConcurrentWriterError",
    "IncompleteResultError",
    "MANIFEST",
    "ResultFolder",
    "UsageError",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_folder_free",
    "check_output_path",
    "read_results",
    "recover",
]

#: Name of the manifest a committed folder holds (written last).
MANIFEST = "manifest.json"
LOCK = ".wmr-control.lock"
JOURNAL = ".wmr-control.commit.json"
STAGE_PREFIX = ".wmr-control.stage-"


class UsageError(ValueError):
    """A bad command-line argument or output path: one line, exit status 2."""


class ConcurrentWriterError(RuntimeError):
    """Another process is writing results into the same folder."""


class IncompleteResultError(RuntimeError):
    """A result folder's files do not match its manifest."""


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _file_mode(path: Path) -> int:
    """The mode of an existing ``path``, else ``0o666`` less the umask (as ``open``)."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def atomic_write_bytes(path: str | Path, data: bytes, *, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, replace).

    ``mode``: the file's permissions (default: an existing file's, else
    ``0o666`` less the umask, as ``open``); generated code uses ``0o600``.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        os.fchmod(fd, _file_mode(path) if mode is None else mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)
    return path


#: Table formats of :func:`write_table`, by file suffix.
TABLE_SUFFIXES = (".parquet", ".pq", ".csv")


def write_table(frame, path: str | Path) -> Path:
    """Write a ``pandas.DataFrame`` atomically as Parquet or CSV (by the suffix
    of ``path``: ``.parquet``/``.pq`` or ``.csv``)."""
    import io

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise ValueError(f"{path}: unknown table format {suffix!r}; use .parquet or .csv")
    if suffix == ".csv":
        return atomic_write_text(path, frame.to_csv(index=False))
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    return atomic_write_bytes(path, buffer.getvalue())


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | Path, payload) -> Path:
    """Write ``payload`` as indented JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def check_output_path(path: str | Path, *, kind: str = "file", option: str | None = None) -> Path:
    """Check, before any work, that ``path`` can be written; return it.

    Parameters
    ----------
    path : path
        A file to create (``kind="file"``) or a folder to create or write
        into (``kind="folder"``).
    kind : {"file", "folder"}
    option : str, optional
        The command-line option, for the message (``"--json"``).

    Raises
    ------
    UsageError
        Naming the option and the path: a missing parent folder, a name too
        long, a path that is the wrong kind, or no write permission.
    """
    label = f"{option} {path}" if option else str(path)
    if kind not in ("file", "folder"):
        raise ValueError(f"kind = {kind!r} is invalid: allowed values are ('file', 'folder')")
    text = os.fspath(path)
    if not text or "\x00" in text:
        raise UsageError(f"{label}: not a valid path")
    p = Path(text)
    try:
        max_name = os.pathconf(p.parent if p.parent.exists() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        max_name = 255
    for part in p.parts:
        if len(os.fsencode(part)) > max_name:
            raise UsageError(f"{label}: a name in the path is longer than {max_name} bytes")
    if kind == "folder":
        if p.exists():
            if not p.is_dir():
                raise UsageError(f"{label}: exists and is not a folder")
            _probe(p, label, "the folder is not writable")
            return p
        parent = next((q for q in p.parents if q.exists()), Path("."))
        if not parent.is_dir():
            raise UsageError(f"{label}: {parent} is not a folder")
        _probe(parent, label, f"cannot create the folder in {parent}")
        return p
    if p.exists() and p.is_dir():
        raise UsageError(f"{label}: is a folder, expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{label}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise UsageError(f"{label}: {parent} is not a folder")
    _probe(parent, label, f"cannot create files in {parent}")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{label}: the file is not writable")
    return p


def _probe(folder: Path, label: str, what: str) -> None:
    """Create and remove a temporary file in ``folder`` (as root, permission
    bits do not tell whether a folder is writable: /proc, read-only mounts)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".wmr-control.probe-", dir=folder)
    except OSError as exc:
        raise UsageError(f"{label}: {what} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(tmp)


def take_lock(folder: Path) -> int:
    """The writer's lock of ``folder`` (a descriptor holding ``flock`` on
    its lock file), or :class:`ConcurrentWriterError` if another process
    holds it. The holder removes the file before it lets go
    (:func:`release_lock`), so no lock file is left behind; a lock taken on
    a file removed meanwhile is another inode than the path's, so it is
    taken again on the path's."""
    import fcntl

    path = Path(folder) / LOCK
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise ConcurrentWriterError(
                    f"{folder}: another wmr-control process is writing results into "
                    "this folder; wait for it to finish or choose another folder"
                ) from None
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def release_lock(folder: Path, fd: int) -> None:
    """Remove the lock file of ``folder`` and let go of ``fd`` (:func:`take_lock`)."""
    import fcntl

    with contextlib.suppress(FileNotFoundError):
        os.unlink(Path(folder) / LOCK)
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


def check_folder_free(folder: str | Path) -> None:
    """Raise :class:`ConcurrentWriterError` if a writer holds ``folder`` now.

    A check before any work; :class:`ResultFolder` takes the lock itself.
    """
    import fcntl

    lock = Path(folder) / LOCK
    if not lock.exists():
        return
    fd = os.open(lock, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConcurrentWriterError(
                f"{folder}: another wmr-control process is writing results into this "
                "folder; wait for it to finish or choose another folder"
            ) from None
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def recover(folder: str | Path) -> bool:
    """Finish a commit interrupted after its journal was written.

    Returns True if there was one. Call with the folder's lock held, or when
    no writer can be running (:func:`read_results` takes the lock).
    """
    folder = Path(folder)
    journal = folder / JOURNAL
    if not journal.exists():
        return False
    try:
        plan = json.loads(journal.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        # The journal is written atomically, so it is whole or absent; an
        # unreadable one means it is not ours: leave the folder alone.
        raise IncompleteResultError(f"{journal}: unreadable commit journal") from None
    stage = folder / plan["stage"]
    for name in plan["files"]:
        src = stage / name
        if src.exists():
            dst = folder / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    _fsync_dir(folder)
    os.unlink(journal)
    _fsync_dir(folder)
    shutil.rmtree(stage, ignore_errors=True)
    return True


class ResultFolder:
    """One writer's commit of a set of files into ``folder``.

    Use as a context manager::

        with ResultFolder("results") as out:
            out.write_text("table.txt", text)
            fig.savefig(out.stage_path("fig.png"))   # any writer into the stage
            out.commit(settings={...}, versions={...})

    Leaving the block without :meth:`commit` (an exception) discards the
    stage: the folder keeps its previous result.

    Raises
    ------
    ConcurrentWriterError
        If another writer holds the folder.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.stage: Path | None = None
        self._lock_fd: int | None = None
        self._staged: list[str] = []
        self.committed = False

    # -- locking ----------------------------------------------------------
    def __enter__(self) -> ResultFolder:
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = take_lock(self.folder)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._lock_fd = fd
        try:
            recover(self.folder)
            for old in self.folder.glob(STAGE_PREFIX + "*"):
                shutil.rmtree(old, ignore_errors=True)  # stages of killed writers
            self.stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=self.folder))
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if (self.folder / JOURNAL).exists():
                # Past the commit point: the stage is the new result; finish
                # moving it in (or leave it to the next reader or writer).
                with contextlib.suppress(Exception):
                    recover(self.folder)
            elif self.stage is not None and self.stage.exists():
                shutil.rmtree(self.stage, ignore_errors=True)
        finally:
            self._unlock()

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            release_lock(self.folder, self._lock_fd)
            self._lock_fd = None

    # -- staging ----------------------------------------------------------
    def _check_name(self, name: str) -> str:
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise ValueError(f"name = {name!r} is invalid: must be a relative path in the folder")
        if rel.name in (MANIFEST, LOCK, JOURNAL):
            raise ValueError(f"name = {name!r} is invalid: reserved")
        return rel.as_posix()

    def stage_path(self, name: str) -> Path:
        """Where to write file ``name`` (relative) before the commit."""
        if self.stage is None:
            raise RuntimeError("ResultFolder: use it as a context manager (with ... as out)")
        rel = self._check_name(name)
        if rel not in self._staged:
            self._staged.append(rel)
        path = self.stage / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def adopt(self, path: str | Path) -> str:
        """Register a file written directly into the stage; return its name."""
        rel = Path(path).resolve().relative_to(self.stage.resolve()).as_posix()
        return Path(self.stage_path(rel)).relative_to(self.stage).as_posix()

    def write_bytes(self, name: str, data: bytes) -> Path:
        return atomic_write_bytes(self.stage_path(name), data)

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write_text(self.stage_path(name), text)

    def write_json(self, name: str, payload) -> Path:
        return atomic_write_json(self.stage_path(name), payload)

    def write_figures(self, figures: Mapping, prefix: str, dpi: int = 110) -> list[str]:
        """Each Matplotlib figure of ``{key: figure}`` as ``<prefix>_<key>.png``
        (closed once written); returns the names."""
        import io

        import matplotlib.pyplot as plt

        names = []
        for key, fig in figures.items():
            png = io.BytesIO()
            fig.savefig(png, format="png", dpi=dpi)
            plt.close(fig)
            names.append(f"{prefix}_{key}.png")
            self.write_bytes(names[-1], png.getvalue())
        return names

    # -- commit -----------------------------------------------------------
    def commit(self, *, settings: Mapping | None = None, versions: Mapping | None = None) -> dict:
        """Move the staged files into the folder, the manifest last.

        Returns the manifest.
        """
        if self.committed:
            raise RuntimeError("ResultFolder: already committed")
        missing = [n for n in self._staged if not (self.stage / n).is_file()]
        if missing:
            raise IncompleteResultError(f"{self.folder}: staged files were not written: {missing}")
        files = {}
        for name in self._staged:
            path = self.stage / name
            if path.stat().st_size == 0:
                raise IncompleteResultError(f"{self.folder}: staged file {name} is empty")
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())
            files[name] = {"sha256": _sha256(path), "bytes": path.stat().st_size}
        manifest = {
            "format": "wmr-control results 1",
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "files": files,
            "settings": dict(settings or {}),
            "versions": dict(versions or {}),
        }
        atomic_write_json(self.stage / MANIFEST, manifest)
        _fsync_dir(self.stage)
        plan = {"stage": self.stage.name, "files": [*self._staged, MANIFEST]}
        atomic_write_json(self.folder / JOURNAL, plan)  # the commit point
        recover(self.folder)
        self.committed = True
        return manifest


def read_results(folder: str | Path, *, verify: bool = True) -> dict:
    """The manifest of a committed result folder, checked against its files.

    An interrupted commit is completed first (when no writer holds the
    folder). Raises :class:`IncompleteResultError` when a file is missing or
    differs from the manifest, ``FileNotFoundError`` when there is no result.
    """

    folder = Path(folder)
    if (folder / JOURNAL).exists():
        try:
            fd = take_lock(folder)
        except ConcurrentWriterError:
            raise ConcurrentWriterError(f"{folder}: a writer is committing; retry") from None
        try:
            recover(folder)
        finally:
            release_lock(folder, fd)
    manifest_path = folder / MANIFEST
    if not manifest_path.exists():
        raise FileNotFoundError(f"{folder}: no committed result ({MANIFEST} missing)")
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    if verify:
        for name, info in manifest["files"].items():
            path = folder / name
            if not path.is_file():
                raise IncompleteResultError(f"{folder}: {name} listed in the manifest is missing")
            if _sha256(path) != info["sha256"]:
                raise IncompleteResultError(f"{folder}: {name} does not match the manifest")
    return manifest
