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
        raise SystemExit(f"--variant: unknown option(s) {unknown}; allowed: {', '.join(VARIANT_FLAGS)}")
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
        "--variant", default="", metavar="OPTS",
        help=f"comma-separated variant options: {', '.join(VARIANT_FLAGS)}",
    )
    p.set_defaults(func=_derive)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
