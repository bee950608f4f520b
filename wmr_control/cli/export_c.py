"""``wmr-control export-c``: the controller as a self-contained C99 library.

Writes ``wmr_<controller>.h`` and ``wmr_<controller>.c`` into ``--out``: the
kinematic law and the dynamic one (OASMC or ASMC) generated from the same
SymPy expressions as the Python blocks, one sample per call of
``wmr_<controller>_step``; no malloc, no globals, only ``<math.h>``; the
guards (eq (60)'s denominator, a h) as return codes. ``--sample-time`` sets
the default of ``p->sample_time`` (s). ``--check`` compiles the files with
``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic``. ``--reference sim1``
also writes the reference signals of eq (71) for that path as C. How to
call them on a board: docs/embedded.md.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export-c",
        help="write the controller as a C99 library (wmr_<controller>.h/.c)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("--controller", required=True, metavar="NAME", help="oasmc or asmc")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--sample-time", default="0.005", metavar="S", help="default sample time (s), 0.005"
    )
    p.add_argument(
        "--sdot",
        default="difference",
        metavar="MODE",
        help="OASMC s': difference (of the measured velocities, default) or filter",
    )
    p.add_argument(
        "--reference",
        default=None,
        metavar="PATH",
        help="also write wmr_reference_<PATH>.h/.c, the reference signals of sim1 or sim2",
    )
    p.add_argument("--check", action="store_true", help="compile the files with -Werror")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from wmr_control.core.atomic import UsageError, check_output_path

    if args.controller not in ("oasmc", "asmc"):
        raise UsageError(f"--controller {args.controller}: allowed names are oasmc, asmc")
    try:
        ts = float(args.sample_time)
    except ValueError:
        raise UsageError(f"--sample-time {args.sample_time}: not a number (s)") from None
    if not (math.isfinite(ts) and ts > 0):
        raise UsageError(f"--sample-time {args.sample_time}: must be a finite time > 0 (s)")
    if args.sdot not in ("difference", "filter"):
        raise UsageError(f"--sdot {args.sdot}: allowed values are difference, filter")
    if args.sdot == "filter" and args.controller != "oasmc":
        raise UsageError("--sdot filter: only the OASMC has an s' filter")
    if args.sdot == "filter":
        # the program's own rules (its declarations' constraints), not a copy
        from wmr_control.engine.discrete import SAMPLE_TIME_KEY
        from wmr_control.loop.sampled import controller_program

        try:
            controller_program(args.controller, sdot="filter").defaults({SAMPLE_TIME_KEY: ts})
        except ValueError as exc:
            raise UsageError(
                f"--sample-time {args.sample_time} with --sdot filter: {exc}"
            ) from None
    if args.reference is not None and args.reference not in ("sim1", "sim2"):
        raise UsageError(f"--reference {args.reference}: allowed paths are sim1, sim2")
    out = check_output_path(args.out, kind="folder", option="--out")
    if args.check:
        from wmr_control.engine.ccode import c_compiler

        if c_compiler() is None:
            raise UsageError("--check: no C compiler found ($CC, cc, gcc or clang)")

    from wmr_control.loop.sampled import export_c

    options = {"sdot": args.sdot} if args.controller == "oasmc" else {}
    h, c = export_c(args.controller, out, sample_time=ts, **options)
    written = [(h, c)]
    if args.reference is not None:
        from wmr_control.loop.sampled import export_reference_c

        written.append(export_reference_c(args.reference, out))
    for h, c in written:
        print(f"written {h} ({h.stat().st_size} bytes) and {c} ({c.stat().st_size} bytes)")
    if args.check:
        import tempfile
        from pathlib import Path

        from wmr_control.engine.ccode import CFLAGS, compile_library

        for _, c in written:
            with tempfile.TemporaryDirectory() as tmp:
                so = compile_library(c, Path(tmp) / f"lib{c.stem}.so")
                print(f"{c.name} compiled with {' '.join(CFLAGS)}: {so.stat().st_size} bytes")
    return 0
