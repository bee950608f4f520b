"""``wmr-control export-c``: the controller as a self-contained C99 library.

Writes ``wmr_<controller>.h`` and ``wmr_<controller>.c`` into ``--out``: the
kinematic law and the dynamic one (OASMC, ASMC, or a declared block of your
own, ``--controller FILE.py:NAME``) generated from the same SymPy
expressions as the Python blocks, one sample per call of
``wmr_<controller>_step``; no malloc, no globals, only ``<math.h>``; the
guards (eq (60)'s denominator, a h) as return codes. ``--sample-time`` sets
the default of ``p->sample_time`` (s), from 1e-6 s (the sampled loop's
bound, 1 MHz) to 1 s. ``--check`` compiles the files with ``$CC`` (else
``cc``) ``-std=c99 -O2 -Wall -Wextra -Werror -pedantic`` before writing
them: a missing or failing compiler is one line, exit 2, nothing written. ``--reference sim1``
also writes the reference signals of eq (71) for that path as C. How to
call them on a board: docs/embedded.md.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["MAX_SAMPLE_TIME", "add_parser", "run", "user_controller"]

#: The longest default sample time ``export-c`` writes (s): a controller of
#: a wheeled robot sampled slower than once a second is a mistake (a unit
#: slip, ms for s); the shortest is the sampled loop's ``MIN_SAMPLE_TIME``.
MAX_SAMPLE_TIME = 1.0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export-c",
        help="write the controller as a C99 library (wmr_<controller>.h/.c)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument(
        "--controller",
        required=True,
        metavar="NAME",
        help="oasmc, asmc, or FILE.py:NAME, a declared block of your own (wmr_control.Block)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--sample-time", default="0.005", metavar="S", help="default sample time (s), 0.005"
    )
    p.add_argument(
        "--sdot",
        default="measured",
        metavar="MODE",
        help="OASMC s': measured (the backward difference of the measured velocities, "
        "default; 'difference' is its old name) or filter",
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

    controller = args.controller
    if ":" in controller and controller.split(":", 1)[0].endswith(".py"):
        controller = user_controller(controller)
    elif controller not in ("oasmc", "asmc"):
        raise UsageError(
            f"--controller {args.controller}: allowed names are oasmc, asmc, or FILE.py:NAME "
            "(a declared block of your own)"
        )
    try:
        ts = float(args.sample_time)
    except ValueError:
        raise UsageError(f"--sample-time {args.sample_time}: not a number (s)") from None
    from wmr_control.loop.sampled import MIN_SAMPLE_TIME

    if not (math.isfinite(ts) and MIN_SAMPLE_TIME <= ts <= MAX_SAMPLE_TIME):
        raise UsageError(
            f"--sample-time {args.sample_time}: must be a finite time from "
            f"{MIN_SAMPLE_TIME:g} s (1 MHz) to {MAX_SAMPLE_TIME:g} s"
        )
    if args.sdot == "difference":  # its name before 0.2
        args.sdot = "measured"
    if args.sdot not in ("measured", "filter"):
        raise UsageError(f"--sdot {args.sdot}: allowed values are measured, filter")
    if args.sdot == "filter" and controller != "oasmc":
        raise UsageError("--sdot filter: only the OASMC has an s' filter")
    if args.sdot == "filter":
        # the program's own rules (its declarations' constraints), not a copy
        from wmr_control.engine.discrete import SAMPLE_TIME_KEY
        from wmr_control.loop.sampled import controller_program

        try:
            controller_program(controller, sdot="filter").defaults({SAMPLE_TIME_KEY: ts})
        except ValueError as exc:
            raise UsageError(
                f"--sample-time {args.sample_time} with --sdot filter: {exc}"
            ) from None
    if args.reference is not None and args.reference not in ("sim1", "sim2"):
        raise UsageError(f"--reference {args.reference}: allowed paths are sim1, sim2")
    out = check_output_path(args.out, kind="folder", option="--out")
    from wmr_control.engine.ccode import CompilerError, CompilerNotFound

    if args.check:
        from wmr_control.engine.ccode import compiler_command

        try:
            compiler_command()
        except CompilerNotFound as exc:
            raise UsageError(f"--check: {exc}") from None

    from wmr_control.engine.ccode import write_c_library
    from wmr_control.loop.sampled import c_source

    options = {"sdot": args.sdot} if controller == "oasmc" else {}
    try:
        header, source, _, prefix = c_source(controller, sample_time=ts, **options)
    except (TypeError, ValueError) as exc:  # a block of your own that is no controller
        raise UsageError(f"--controller {args.controller}: {exc}") from None
    libraries = [(prefix, header, source)]
    if args.reference is not None:
        from wmr_control.loop.sampled import reference_c_source

        h, c, ref_prefix = reference_c_source(args.reference)
        libraries.append((ref_prefix, h, c))
    checked = []
    if args.check:  # before anything is written: a failed check leaves --out as it was
        try:
            checked = [_compiled_size(*lib) for lib in libraries]
        except (CompilerError, CompilerNotFound) as exc:
            raise UsageError(f"--check: {exc}") from None
    for prefix, header, source in libraries:
        h, c = write_c_library(out, prefix, header, source)
        print(f"written {h} ({h.stat().st_size} bytes) and {c} ({c.stat().st_size} bytes)")
    from wmr_control.engine.ccode import CFLAGS

    for (prefix, _, _), size in zip(libraries, checked):
        print(f"{prefix}.c compiled with {' '.join(CFLAGS)}: {size} bytes")
    return 0


def user_controller(text: str):
    """The declared block ``NAME`` of the user's file ``FILE.py`` (``--controller
    FILE.py:NAME``): the file is the user's own (owned by them or root, not
    writable by others, nor is its folder), run as Python once, as
    ``python FILE.py`` would; any problem is one line (a UsageError)."""
    import importlib.util
    import os
    import stat
    from pathlib import Path

    from wmr_control.core.atomic import UsageError
    from wmr_control.engine.declaration import BlockSpec

    file, name = text.rsplit(":", 1)
    path = Path(file).expanduser()
    where = f"--controller {text}"
    if not name.isidentifier():
        raise UsageError(f"{where}: {name!r} is not a Python name")
    try:
        info = path.stat()
        folder = path.resolve().parent.stat()
    except OSError as exc:
        raise UsageError(f"{where}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise UsageError(f"{where}: {file} is not a file")
    for what, st in (("the file", info), ("its folder", folder)):
        foreign = st.st_uid not in (os.getuid(), 0)
        sticky = what == "its folder" and st.st_mode & stat.S_ISVTX
        if foreign or (st.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not sticky):
            raise UsageError(
                f"{where}: {what} can be changed by another user (owner uid {st.st_uid}, mode "
                f"{stat.S_IMODE(st.st_mode):o}); code is run only from your own files"
            )
    spec = importlib.util.spec_from_file_location(f"wmr_user_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise UsageError(f"{where}: {file} cannot be imported as Python")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # the user's own code: its error, in one line
        raise UsageError(f"{where}: running {file} raised {type(exc).__name__}: {exc}") from None
    if not hasattr(module, name):
        raise UsageError(f"{where}: {file} defines no {name!r}")
    block = getattr(module, name)
    if not isinstance(block, BlockSpec) and not isinstance(getattr(block, "spec", None), BlockSpec):
        raise UsageError(
            f"{where}: {name} is a {type(block).__name__}, not a declared block "
            "(wmr_control.Block, a BlockSpec or declared_block(...))"
        )
    return block


def _compiled_size(prefix: str, header: str, source: str) -> int:
    """Compile the library in a private temporary folder; its size (bytes)."""
    import tempfile
    from pathlib import Path

    from wmr_control.engine.ccode import compile_library, write_c_library

    with tempfile.TemporaryDirectory(prefix="wmr-check-") as tmp:
        _, c = write_c_library(tmp, prefix, header, source)
        return compile_library(c, Path(tmp) / f"lib{prefix}.so").stat().st_size
