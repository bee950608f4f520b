"""Sub-commands of ``wmr-control`` that live in their own modules.

Each module in :data:`COMMAND_MODULES` defines ``add_parser(subparsers)``,
which adds its sub-command and sets ``func`` (a callable taking the parsed
arguments and returning the exit status). ``wmr_control.cli.main`` registers them.
"""

from __future__ import annotations

import importlib

__all__ = ["COMMAND_MODULES", "register"]

#: Modules of this package that add a sub-command (imported lazily, in order).
COMMAND_MODULES = ("montecarlo", "bound", "animate")


def register(subparsers) -> None:
    """Add every available sub-command of :data:`COMMAND_MODULES`."""
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"wmr_control.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"wmr_control.cli.{name}":
                raise
            continue  # not written yet
        module.add_parser(subparsers)
