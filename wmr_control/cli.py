"""The ``wmr-control`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main"]

VARIANT_FLAGS = ("payload", "caster", "wheel_diametral_inertia", "unequal_wheel_radii")


def _variant(names: str):
    from symbolic.wmr_model import WMRVariant

    chosen = [n.strip() for n in names.split(",") if n.strip()] if names else []
    unknown = [n for n in chosen if n not in VARIANT_FLAGS]
    if unknown:
        raise SystemExit(
            f"--variant: unknown option(s) {unknown}; allowed: {', '.join(VARIANT_FLAGS)}"
        )
    return WMRVariant(**{n: True for n in chosen})


def _derive(args: argparse.Namespace) -> int:
    import sympy as sm

    from symbolic.wmr_model import wmr_model

    model = wmr_model(_variant(args.variant))
    v, w = model.speeds
    plain = {v: sm.Symbol("v_O"), w: sm.Symbol("psidot")}
    mass = model.mass_matrix
    forcing = model.forcing.xreplace(plain)
    accel = sm.Matrix([sm.Symbol("vdot_O"), sm.Symbol("psiddot")])
    print("Equations of motion of the WMR by the Gibbs-Appell method, eq (43):")
    print("  I_Theta * [vdot_O, psiddot]^T = T")
    print("\nI_Theta (mass matrix, eq (44)):")
    sm.pprint(mass, use_unicode=False)
    print("\nT (forcing, eq (46); F_f: friction force at O, tau_f: friction torque per wheel):")
    sm.pprint(forcing, use_unicode=False)
    print("\nPose kinematics: x' = v_O cos(psi), y' = v_O sin(psi), psi' = psidot")
    if args.latex:
        text = (
            "% Gibbs-Appell equations of the WMR (wmr-control derive)\n"
            "\\begin{equation}\n"
            f"{sm.latex(mass)} {sm.latex(accel)} = {sm.latex(forcing)}\n"
            "\\end{equation}\n"
        )
        with open(args.latex, "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"\nLaTeX written to {args.latex}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from wmr_control.errors import SimulationError
    from wmr_control.progress import ProgressBar
    from wmr_control.reproduce import RUNS, reproduce, table3_text

    bar = ProgressBar(len(RUNS))
    try:
        out = reproduce(args.out, args.json, t_final=args.t_final, progress=bar.update)
    except (SimulationError, ValueError) as exc:
        print(f"\nwmr-control reproduce: a simulation failed: {exc}", file=sys.stderr)
        return 1
    print("Table 3 (integrals over [0, t_f]): ours, the paper's, ours/paper")
    print(table3_text(out))
    runs = out["settings"]["runs"]
    total = sum(r["wall_time_s"] for r in runs.values())
    print(f"\n4 simulations, {total:.2f} s of integration; settings in --json")
    if args.out:
        print(f"figures written to {args.out}/")
        for path in out["settings"]["figures"]:
            print(f"  {path}")
    if args.json:
        print(f"metrics and settings written to {args.json}")
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    import json

    from wmr_control.errors import SimulationError
    from wmr_control.progress import ProgressBar
    from wmr_control.sensitivity import VARIANTS, count_runs, sensitivity, sensitivity_text

    variants = VARIANTS
    if args.only:
        wanted = {"defaults", *args.only.split(",")}
        variants = tuple(v for v in VARIANTS if v.name in wanted)
        unknown = wanted - {v.name for v in variants}
        if unknown:
            raise SystemExit(
                f"--only: unknown variant(s) {sorted(unknown)}; known: {[v.name for v in VARIANTS]}"
            )
    bar = ProgressBar(count_runs(variants))
    try:
        rows = sensitivity(variants, progress=bar.update)
    except (SimulationError, ValueError) as exc:
        print(f"\nwmr-control sensitivity: a simulation failed: {exc}", file=sys.stderr)
        return 1
    print(sensitivity_text(rows))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=2)
        print(f"rows written to {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmr-control",
        description="Composite optimal-robust (OASMC) control of a wheeled mobile robot "
        "(Shafei & Bahrami 2021) on python-control.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("derive", help="print the robot's equations of motion (Gibbs-Appell)")
    p.add_argument("--latex", metavar="FILE", help="also write the equations as LaTeX")
    p.add_argument(
        "--variant",
        default="",
        metavar="OPTS",
        help=f"comma-separated variant options: {', '.join(VARIANT_FLAGS)}",
    )
    p.set_defaults(func=_derive)

    p = sub.add_parser(
        "reproduce", help="run Simulations I and II with OASMC and ASMC: Table 3, Figs 6-11"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default="results",
        help="folder for the PNG figures (default: results)",
    )
    p.add_argument("--json", metavar="FILE", help="write the metrics and settings as JSON")
    p.add_argument(
        "--t-final", type=float, default=None, metavar="S", help="final time (s), default 20"
    )
    p.set_defaults(func=_reproduce)

    p = sub.add_parser("sensitivity", help="how each open choice moves the Table 3 numbers")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.add_argument(
        "--only", metavar="NAMES", help="comma-separated variant names (defaults always run)"
    )
    p.set_defaults(func=_sensitivity)

    from wmr_control.commands import register

    register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
