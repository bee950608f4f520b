"""Where generated code (and numba's machine code for it) is kept on disk."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "load_module"]


def cache_dir() -> Path:
    """``$WMR_CONTROL_CACHE`` if set, else ``$XDG_CACHE_HOME/wmr-control`` or
    ``~/.cache/wmr-control``. Files there are named by the content that
    generates them, so deleting the folder only costs regeneration."""
    root = os.environ.get("WMR_CONTROL_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wmr-control"


def load_module(stem: str, make_source):
    """The generated module ``stem`` from the cache folder, generating its
    source with ``make_source()`` (and writing it atomically) when absent.

    The one place where generated code is read from disk and imported (its
    trust checks belong here).
    """
    from symbolic.program import import_source, write_atomically

    folder = cache_dir()
    path = folder / f"{stem}.py"
    if not path.exists():
        write_atomically(path, make_source())
    return import_source(path.read_text(), stem, folder)
