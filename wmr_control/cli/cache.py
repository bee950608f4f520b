"""``wmr-control cache info|clear|prune``: the folder of generated and compiled code.

``info`` prints the folder (``$WMR_CONTROL_CACHE``, else
``~/.cache/wmr-control``), whether it is trusted (owned by you, writable by
no one else), its entries, files and size, and the entries a current run
would not use (edited, or of another code version); the compiled C
libraries (``c/``) among them. ``clear`` removes every entry; ``prune``
removes those a current run would not use and, with ``--older-than DAYS``,
those not used for that long. Everything removed is regenerated (and
compiled again) when needed. No command follows a symbolic link out of the
folder (a link is removed, not what it points to); a cache path that is a
file is one line, exit 2.
"""

from __future__ import annotations

import argparse
import math
import os

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``cache`` to the ``wmr-control`` sub-commands."""
    p = subparsers.add_parser(
        "cache",
        help="show or manage the cache of generated and compiled code",
        description="Show (info), empty (clear) or prune the folder where wmr-control keeps "
        "generated code and numba's machine code for it.",
    )
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    actions.add_parser("info", help="the folder, whether it is trusted, its entries and size")
    actions.add_parser("clear", help="remove every entry")
    prune = actions.add_parser("prune", help="remove the entries a current run would not use")
    prune.add_argument(
        "--older-than",
        type=float,
        default=None,
        metavar="DAYS",
        help="also remove entries not used for DAYS days",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from wmr_control.core.atomic import UsageError
    from wmr_control.engine import cache

    days = getattr(args, "older_than", None)
    if days is not None and not (math.isfinite(days) and days >= 0):
        raise UsageError(f"--older-than {days:g}: must be a finite number of days >= 0")
    folder = cache.cache_dir()
    if os.path.lexists(folder) and not os.path.isdir(folder):
        raise UsageError(
            f"the cache folder {folder} ($WMR_CONTROL_CACHE or ~/.cache/wmr-control) is not a "
            "folder"
        )
    if args.action == "info":
        info = cache.cache_info(folder)
        trust = "trusted" if info["trusted"] else f"NOT trusted: {info['problem']}"
        if not info["exists"]:
            trust = "does not exist yet"
        print(f"cache folder {info['folder']} ({trust})")
        print(
            f"  {info['entries']} entries, {info['files']} files, "
            f"{info['bytes'] / 1e6:.1f} MB; code key {info['code_key']}"
        )
        if info["stale"]:
            print(f"  {len(info['stale'])} not used by this version (wmr-control cache prune):")
            for stem in info["stale"]:
                print(f"    {stem}")
        return 0
    if args.action == "clear":
        n = cache.clear_cache(folder)
    else:
        n = cache.prune_cache(folder, older_than_days=days)
    print(f"{folder}: removed {n} file(s)")
    return 0
