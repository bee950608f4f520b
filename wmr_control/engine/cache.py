"""Where generated code (and numba's machine code for it) is kept on disk."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir"]


def cache_dir() -> Path:
    """``$WMR_CONTROL_CACHE`` if set, else ``$XDG_CACHE_HOME/wmr-control`` or
    ``~/.cache/wmr-control``. Files there are named by the content that
    generates them, so deleting the folder only costs regeneration."""
    root = os.environ.get("WMR_CONTROL_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wmr-control"
