"""The ``wmr-control`` command line.

Every output path is checked before any work (:func:`check_output_path`); a
usage or file error prints one line on stderr and exits with status 2, a
failed simulation exits with 1. Sub-commands in :mod:`wmr_control.cli.commands`
use the same helpers: raise :class:`UsageError` (or call
:func:`check_output_path`) and :func:`main` does the rest. A missing optional
dependency (:class:`wmr_control.core.extras.MissingExtra`) is one line naming
the pip extra, with exit status 2.

Every command runs on ``--scenario`` and ``--controller`` (comma-separated
lists where a command can run several). Only the standard library is
imported until a command runs: ``wmr-control --version`` and ``--help``
answer at once.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path

from wmr_control.core.atomic import (
    ConcurrentWriterError,
    UsageError,
    check_folder_free,
    check_output_path,
)

__all__ = [
    "PAPER_T_FINAL",
    "OneLineParser",
    "UsageError",
    "check_output_path",
    "main",
    "name_list",
]

#: The paper's final time (s): Table 3's values are integrals over [0, 20 s].
PAPER_T_FINAL = 20.0
#: Suffixes ``--signals`` accepts.
SIGNAL_SUFFIXES = (".parquet", ".pq", ".csv")

VARIANT_FLAGS = ("payload", "caster", "wheel_diametral_inertia", "unequal_wheel_radii")
SCENARIOS = ("sim1", "sim2")
CONTROLLERS = ("oasmc", "asmc")
#: Optional modules and the pip extra that installs each (for a module that
#: imports one directly instead of through ``core.extras.require``).
OPTIONAL_MODULES = {
    "casadi": ("optimal", "physical limits (wmr-control bound)"),
    "dask": ("cluster", "a Dask cluster"),
    "distributed": ("cluster", "a Dask cluster"),
    "pyarrow": ("parquet", "Parquet tables (or write .csv)"),
    "ipywidgets": ("notebooks", "the notebooks"),
    "ipykernel": ("notebooks", "the notebooks"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse's interface
        print(f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def name_list(text: str, option: str, allowed: tuple) -> list[str]:
    """A comma-separated option as a list of names, or :class:`UsageError`
    naming the option, the value and what is allowed.

    >>> name_list("sim2, sim1", "--scenario", ("sim1", "sim2"))
    ['sim2', 'sim1']
    """
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise UsageError(f"{option} {text!r}: allowed names are {', '.join(allowed)}")
    if len(set(names)) != len(names):
        raise UsageError(f"{option} {text!r}: a name is given twice")
    return names


def file_backend() -> None:
    """Draw into files (Agg) in a command's own process, without changing the
    backend of a session that already uses pyplot (a notebook calling
    :func:`main`): only the default of a process that has not chosen one."""
    if "matplotlib.pyplot" in sys.modules:
        return  # pyplot is in use here: its backend is the user's
    if "matplotlib" in sys.modules:
        import matplotlib

        if "MPLBACKEND" not in os.environ:
            matplotlib.rcParams["backend"] = "Agg"
    else:
        os.environ.setdefault("MPLBACKEND", "Agg")


def _variant(names: str):
    from symbolic.wmr_model import WMRVariant

    chosen = [n.strip() for n in names.split(",") if n.strip()] if names else []
    unknown = [n for n in chosen if n not in VARIANT_FLAGS]
    if unknown:
        raise UsageError(
            f"--variant: unknown option(s) {unknown}; allowed: {', '.join(VARIANT_FLAGS)}"
        )
    return WMRVariant(**{n: True for n in chosen})


def _derive(args: argparse.Namespace) -> int:
    import sympy as sm

    from symbolic.wmr_model import wmr_model

    if args.latex:
        check_output_path(args.latex, kind="file", option="--latex")
    if args.urdf and args.variant:
        raise UsageError("--urdf and --variant: give one robot (a URDF file or variant options)")
    from wmr_control.cli.commands import robot_option

    description = robot_option(args.urdf) or _variant(args.variant)
    from wmr_control.output.progress import step

    with step("deriving the equations of motion (SymPy, Gibbs-Appell)", after=1.0):
        model = wmr_model(description)
    v, w = model.speeds
    plain = {v: sm.Symbol("v_O"), w: sm.Symbol("psidot")}
    mass = model.mass_matrix
    forcing = model.forcing.xreplace(plain)
    accel = sm.Matrix([sm.Symbol("vdot_O"), sm.Symbol("psiddot")])
    width = shutil.get_terminal_size((100, 24)).columns
    print("Equations of motion of the WMR by the Gibbs-Appell method, eq (43):")
    print("  I_Theta * [vdot_O, psiddot]^T = T")
    print("\nI_Theta (mass matrix, eq (44)):")
    print(_matrix_text(mass, "I_Theta", width))
    print("\nT (forcing, eq (46); F_f friction force at O, tau_f friction torque per wheel):")
    print(_matrix_text(forcing, "T", width))
    print("\nPose kinematics: x' = v_O cos(psi), y' = v_O sin(psi), psi' = psidot")
    if args.latex:
        text = (
            "% Gibbs-Appell equations of the WMR (wmr-control derive)\n"
            "\\begin{equation}\n"
            f"{sm.latex(mass)} {sm.latex(accel)} = {sm.latex(forcing)}\n"
            "\\end{equation}\n"
        )
        from wmr_control.core.atomic import atomic_write_text

        atomic_write_text(args.latex, text)
        print(f"\nLaTeX written to {args.latex}")
    return 0


def _matrix_text(matrix, name: str, width: int) -> str:
    """A SymPy matrix for a terminal ``width`` columns wide: drawn as a matrix
    when it fits; otherwise entry by entry (``T[1] = ...``), each drawn when
    it fits and else as one plain expression wrapped at its + and - signs
    (SymPy's own wrapping cuts a wide matrix into unreadable strips)."""
    import sympy as sm

    drawn = sm.pretty(matrix, use_unicode=False, wrap_line=False)
    if max(map(len, drawn.splitlines())) <= width:
        return drawn
    rows, cols = matrix.shape
    out = []
    for i in range(rows):
        for j in range(cols):
            entry = matrix[i, j]
            label = f"{name}[{i + 1}]" if cols == 1 else f"{name}[{i + 1},{j + 1}]"
            pretty = sm.pretty(entry, use_unicode=False, wrap_line=False)
            if max(map(len, pretty.splitlines())) + 4 <= width:
                out.append(f"{label} =")
                out.extend("    " + line for line in pretty.splitlines())
            else:
                out.append(
                    textwrap.fill(
                        f"{label} = {sm.sstr(entry)}",
                        width=max(40, width),
                        subsequent_indent="    ",
                        break_on_hyphens=False,
                    )
                )
    return "\n".join(out)


def _check_json_beside(path: str, option: str, out_dir: str | None) -> None:
    """A file option may go into ``out_dir`` (created by the command) or an
    existing folder."""
    if out_dir is not None:
        parent = Path(path).parent.resolve()
        out = Path(out_dir).resolve()
        if parent == out or out in parent.parents:
            check_output_path(out_dir, kind="folder", option="--out")
            for part in Path(path).parts:
                if len(os.fsencode(part)) > 255:
                    raise UsageError(
                        f"{option} {path}: a name in the path is longer than 255 bytes"
                    )
            return
    check_output_path(path, kind="file", option=option)


def _check_signals_format(path: str) -> None:
    """A ``.parquet`` signals file needs pyarrow (the ``parquet`` extra)."""
    if Path(path).suffix.lower() in (".parquet", ".pq"):
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise UsageError(
                f"--signals {path}: writing Parquet needs pyarrow: "
                'pip install "wmr-control[parquet]", or give a .csv name'
            )


def _reproduce(args: argparse.Namespace) -> int:
    scenarios = name_list(args.scenario, "--scenario", SCENARIOS)
    controllers = name_list(args.controller, "--controller", CONTROLLERS)
    # Every output is checked before any simulation runs.
    check_output_path(args.out, kind="folder", option="--out")
    check_folder_free(args.out)
    if args.json:
        _check_json_beside(args.json, "--json", args.out)
    if args.signals:
        if Path(args.signals).suffix.lower() not in SIGNAL_SUFFIXES:
            raise UsageError(
                f"--signals {args.signals}: unknown format; the name must end in "
                f"{', '.join(SIGNAL_SUFFIXES)}"
            )
        _check_json_beside(args.signals, "--signals", args.out)
        _check_signals_format(args.signals)
    if args.t_final is not None and not (0 < args.t_final < float("inf")):
        raise UsageError(f"--t-final {args.t_final}: must be a finite time > 0 (s)")
    if args.max_rhs_calls is not None:
        import inspect

        from wmr_control.loop.simulate import run_scenario

        if args.max_rhs_calls <= 0:
            raise UsageError(f"--max-rhs-calls {args.max_rhs_calls}: must be a positive integer")
        if "max_rhs_calls" not in inspect.signature(run_scenario).parameters:
            raise UsageError("--max-rhs-calls: this version's run_scenario has no such budget")
    if args.t_final is not None and args.t_final != PAPER_T_FINAL:
        print(
            f"wmr-control reproduce: warning: --t-final {args.t_final:g} s is not the paper's "
            f"{PAPER_T_FINAL:g} s; the comparison with the paper's Table 3 is not like-for-like",
            file=sys.stderr,
        )

    from wmr_control.cli.main import file_backend

    file_backend()
    from wmr_control.core.errors import SimulationError
    from wmr_control.output.progress import ProgressBar
    from wmr_control.studies.reproduce import discrepancies, reproduce, select_runs, table3_text

    runs = select_runs(scenarios, controllers)
    options = {}
    if args.max_rhs_calls is not None:
        options["max_rhs_calls"] = args.max_rhs_calls
    if runs != select_runs():
        options["runs"] = runs
    with ProgressBar(len(runs), desc="reproduce", log_lines=True) as bar:
        try:
            out = reproduce(
                args.out,
                args.json,
                t_final=args.t_final,
                progress=bar.update,
                signals_path=args.signals,
                **options,
            )
        except (SimulationError, ValueError) as exc:
            bar.close()
            print(f"wmr-control reproduce: a simulation failed: {exc}", file=sys.stderr)
            return 1
    print("Table 3 (integrals over [0, t_f]): ours, the paper's, ours/paper")
    print(table3_text(out))
    notes = discrepancies(out)
    if notes:
        print("Marked entries, and where docs/design.md explains them:")
        for line in notes:
            print(f"  {line}")
    done = out["settings"]["runs"]
    total = sum(r["wall_time_s"] for r in done.values())
    print(f"\n{len(done)} simulations, {total:.2f} s of integration; settings in --json")
    if args.out:
        print(f"figures and manifest.json written to {args.out}/")
        for path in out["settings"]["figures"]:
            print(f"  {path}")
    if args.json:
        print(f"metrics and settings written to {args.json}")
    if args.signals:
        print(f"every signal of every run written to {args.signals}")
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    import json

    from wmr_control.core.errors import SimulationError
    from wmr_control.output.progress import ProgressBar
    from wmr_control.studies.sensitivity import VARIANTS, count_runs, sensitivity, sensitivity_text

    scenarios = name_list(args.scenario, "--scenario", SCENARIOS)
    controllers = name_list(args.controller, "--controller", CONTROLLERS)
    variants = VARIANTS
    if args.only:
        wanted = {"defaults", *args.only.split(",")}
        variants = tuple(v for v in VARIANTS if v.name in wanted)
        unknown = wanted - {v.name for v in variants}
        if unknown:
            raise UsageError(
                f"--only: unknown variant(s) {sorted(unknown)}; known: {[v.name for v in VARIANTS]}"
            )
    if args.json:
        check_output_path(args.json, kind="file", option="--json")
    total = count_runs(variants, scenarios, controllers)
    with ProgressBar(total, desc="sensitivity", log_lines=True) as bar:
        try:
            rows = sensitivity(
                variants, scenarios=scenarios, controllers=controllers, progress=bar.update
            )
        except (SimulationError, ValueError) as exc:
            bar.close()
            print(f"wmr-control sensitivity: a simulation failed: {exc}", file=sys.stderr)
            return 1
    print(sensitivity_text(rows))
    if args.json:
        from wmr_control.core.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(rows, indent=2) + "\n")
        print(f"rows written to {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="wmr-control",
        description="Composite optimal-robust (OASMC) control of a wheeled mobile robot "
        "(Shafei & Bahrami 2021) on python-control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "derive",
        help="print the robot's equations of motion (Gibbs-Appell)",
        description="Derive and print the equations of motion of the robot (or a variant) "
        "by the Gibbs-Appell method. It runs no scenario and no controller.",
    )
    p.add_argument("--latex", metavar="FILE", help="also write the equations as LaTeX")
    p.add_argument(
        "--urdf",
        metavar="FILE",
        help="derive the robot described by this URDF file (its two driven wheels, "
        "fixed bodies merged, casters lumped; see docs/robots.md)",
    )
    p.add_argument(
        "--variant",
        default="",
        metavar="OPTS",
        help=f"comma-separated variant options: {', '.join(VARIANT_FLAGS)}",
    )
    p.set_defaults(func=_derive)

    def runs_options(p, what: str) -> None:
        p.add_argument(
            "--scenario",
            default="sim1,sim2",
            metavar="NAMES",
            help=f"comma-separated scenarios {what}: sim1, sim2 (default both)",
        )
        p.add_argument(
            "--controller",
            default="oasmc,asmc",
            metavar="NAMES",
            help=f"comma-separated controllers {what}: oasmc, asmc (default both)",
        )

    p = sub.add_parser(
        "reproduce",
        help="run Simulations I and II with OASMC and ASMC: Table 3, Figs 6-11",
        description="Run the paper's Simulations I and II with the OASMC and the ASMC, "
        "print Table 3 beside the paper's values (with a line for each marked "
        "discrepancy and the section of docs/design.md that explains it) and write "
        "Figs 6-11. The first run on a machine compiles the loops to machine code "
        "(once per machine, about half a minute).",
    )
    runs_options(p, "to run")
    p.add_argument(
        "--out",
        metavar="DIR",
        default="results",
        help="folder for the PNG figures (default: results)",
    )
    p.add_argument("--json", metavar="FILE", help="write the metrics and settings as JSON")
    p.add_argument(
        "--t-final",
        type=float,
        default=None,
        metavar="S",
        help="final time (s), default 20 (the paper's; another value warns)",
    )
    p.add_argument(
        "--max-rhs-calls",
        type=int,
        default=None,
        metavar="N",
        help="right-hand-side budget of each simulation (default: scaled with t_final)",
    )
    p.add_argument(
        "--signals",
        metavar="FILE",
        help="save every signal of every run (.parquet or .csv, by the suffix)",
    )
    p.set_defaults(func=_reproduce)

    p = sub.add_parser(
        "sensitivity",
        help="how each open choice moves the Table 3 numbers",
        description="Run every open choice of the paper (docs/design.md) and print how "
        "each moves the Table 3 integrals from the defaults.",
    )
    runs_options(p, "to run")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.add_argument(
        "--only", metavar="NAMES", help="comma-separated variant names (defaults always run)"
    )
    p.set_defaults(func=_sensitivity)

    from wmr_control.cli.commands import register

    register(sub)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("wmr-control")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "unknown"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status.

    0: done; 1: a simulation failed; 2: a usage or file error (one line on
    stderr, before any work); 130: interrupted (Ctrl-C); 143: terminated
    (SIGTERM, cleaned up as Ctrl-C is); 141: the reader of stdout went away
    (``wmr-control derive | head``).
    """
    from wmr_control.core.processes import Terminated, terminate_as_interrupt

    terminate_as_interrupt()
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"wmr-control {getattr(args, 'command', '')}".strip()
    from wmr_control.core.extras import MissingExtra

    try:
        status = args.func(args)
        sys.stdout.flush()
        return status
    except (UsageError, ConcurrentWriterError, MissingExtra) as exc:
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        top = (exc.name or "").split(".")[0]
        if top not in OPTIONAL_MODULES:
            raise
        extra, purpose = OPTIONAL_MODULES[top]
        print(
            f"{prog}: error: {top} is not installed for {purpose}: "
            f'pip install "wmr-control[{extra}]"',
            file=sys.stderr,
        )
        return 2
    except BrokenPipeError:
        # Python flushes stdout at exit too: point it at /dev/null first.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except KeyboardInterrupt as exc:
        terminated = isinstance(exc, Terminated)
        print(f"{prog}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return 143 if terminated else 130
    except OSError as exc:
        # A file error the checks could not foresee (disk full, permission
        # changed meanwhile): one line, no traceback.
        name = exc.filename if exc.filename is not None else ""
        print(
            f"{prog}: error: {name}: {exc.strerror or exc}".replace(": : ", ": "), file=sys.stderr
        )
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
