"""Optional dependencies: one line naming the extra to install when one is missing."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtra", "require"]


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the pip extra."""


def require(module: str, extra: str, purpose: str = "") -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtra` naming ``extra``.

    Parameters
    ----------
    module : str
        The module to import (``"casadi"``, ``"dask.distributed"``).
    extra : str
        The pip extra that installs it (``"optimal"``, ``"cluster"``).
    purpose : str, optional
        What needs it, for the message (``"physical limits"``).

    Examples
    --------
    >>> require("math", "core").sqrt(4.0)
    2.0
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        if exc.name is not None and exc.name.split(".")[0] != top:
            raise  # a broken install of something else: not a missing extra
        what = f" for {purpose}" if purpose else ""
        raise MissingExtra(
            f'{module} is not installed{what}: pip install "wmr-control[{extra}]"'
        ) from None
