"""The reference robot of a path (xr(t), yr(t)), eq (71), and the paper's paths.

From a planar path the reference speed, heading and yaw rate follow by
differentiation::

    vOr   = sqrt(xr'^2 + yr'^2)
    psir  = atan2(yr', xr')
    psir' = (yr'' xr' - xr'' yr') / (xr'^2 + yr'^2)

together with vOr' and the second derivatives vOr'' and psir'' that the exact
derivative of the kinematic law needs. The formulas are written once, in terms
of the path's derivatives (:func:`reference_formulas`), and serve both a
symbolic path and one given by numeric callables.
"""

from __future__ import annotations

import sympy as sm

from symbolic.safe_expr import safe_expr

__all__ = [
    "REFERENCE_SIGNALS",
    "DERIVATIVE_SYMBOLS",
    "reference_formulas",
    "reference_expressions",
    "sim1_path",
    "sim2_path",
    "t",
]

t = sm.Symbol("t", real=True)

#: Names of the reference signals, in the order of :func:`reference_formulas`.
REFERENCE_SIGNALS = ("xr", "yr", "psir", "vr", "vr_dot", "psidot_r", "vr_ddot", "psidot_r_dot")

#: The path and its first three derivatives: X, Y, X1, Y1, X2, Y2, X3, Y3.
DERIVATIVE_SYMBOLS = sm.symbols("X Y X1 Y1 X2 Y2 X3 Y3", real=True)


def sim1_path() -> tuple[sm.Expr, sm.Expr]:
    """Simulation I, eq (69): ``xr = sin(0.6 t)``, ``yr = sin(1.2 t)``."""
    return sm.sin(sm.Rational(3, 5) * t), sm.sin(sm.Rational(6, 5) * t)


def sim2_path() -> tuple[sm.Expr, sm.Expr]:
    """Simulation II, eq (72): a circle of radius 0.4 m with a small ripple."""
    rho = sm.Rational(1, 50) * (20 + sm.cos(sm.Rational(36, 35) * t))
    return rho * sm.cos(sm.Rational(6, 35) * t), rho * sm.sin(sm.Rational(6, 35) * t)


#: Functions whose derivative is not a function (DiracDelta, Heaviside …): a
#: path using them has no continuous reference speed or yaw rate.
NON_SMOOTH = (sm.Abs, sm.sign, sm.Heaviside, sm.Min, sm.Max, sm.floor, sm.ceiling, sm.Piecewise)


def _path_expr(value, label: str) -> sm.Expr:
    """A path coordinate as an expression of :data:`t`, checked.

    A string is parsed safely (:mod:`symbolic.safe_expr`); a user's own
    ``Symbol("t")`` (any assumptions) is taken as time, matched by name.
    """
    expr = safe_expr(value, name=label, symbols={"t": t})
    if not isinstance(expr, sm.Expr):
        raise ValueError(f"{label} = {value!r} is invalid: must be an expression of t")
    others = {s for s in expr.free_symbols if s != t}
    renames = {s: t for s in others if isinstance(s, sm.Symbol) and s.name == "t"}
    if renames:
        expr = expr.xreplace(renames)
    extra = expr.free_symbols - {t}
    if extra:
        raise ValueError(
            f"path: {label} = {expr} is invalid: xr and yr may depend on t only, "
            f"found {sorted(map(str, extra))}"
        )
    if expr.atoms(sm.core.function.AppliedUndef):
        raise ValueError(f"path: {label} = {expr} is invalid: undefined functions are not allowed")
    rough = sorted({type(a).__name__ for a in expr.atoms(*NON_SMOOTH)})
    if rough:
        raise ValueError(
            f"path: {label} = {expr} is invalid: {', '.join(rough)} is not smooth; the reference "
            "speed, heading and yaw rate need three continuous derivatives of the path "
            "(use a smooth path, e.g. sqrt(x**2 + eps**2) for Abs(x))"
        )
    for bad in (sm.nan, sm.zoo, sm.oo, -sm.oo):
        if expr.has(bad):
            raise ValueError(f"path: {label} = {expr} is invalid: it contains {bad}")
    return expr


def reference_formulas() -> list:
    """Eq (71) and its derivatives in terms of the path's derivatives.

    Returns the eight signals of :data:`REFERENCE_SIGNALS` as expressions of
    :data:`DERIVATIVE_SYMBOLS`.
    """
    X, Y, X1, Y1, X2, Y2, X3, Y3 = DERIVATIVE_SYMBOLS
    speed_sq = X1**2 + Y1**2
    vr = sm.sqrt(speed_sq)
    vr_dot = (X1 * X2 + Y1 * Y2) / vr
    psidot_r = (Y2 * X1 - X2 * Y1) / speed_sq
    chain = {X: X1, Y: Y1, X1: X2, Y1: Y2, X2: X3, Y2: Y3}

    def ddt(expr):
        return sum((expr.diff(sym) * rate for sym, rate in chain.items()), sm.S.Zero)

    return [X, Y, sm.atan2(Y1, X1), vr, vr_dot, psidot_r, ddt(vr_dot), ddt(psidot_r)]


def reference_expressions(xr: sm.Expr, yr: sm.Expr) -> dict:
    """Reference signals of eq (71) as expressions of :data:`t`.

    Parameters
    ----------
    xr, yr : Expr
        The path of O (m), expressions of :data:`t` only.

    Returns
    -------
    dict
        ``xr, yr`` (m), ``psir`` (rad, wrapped atan2), ``vr`` (m/s),
        ``vr_dot`` (m/s^2), ``psidot_r`` (rad/s), ``vr_ddot`` (m/s^3),
        ``psidot_r_dot`` (rad/s^2).
    """
    xr = _path_expr(xr, "xr")
    yr = _path_expr(yr, "yr")
    derivatives = [xr, yr]
    for _ in range(3):
        derivatives += [derivatives[-2].diff(t), derivatives[-1].diff(t)]
    values = dict(zip(DERIVATIVE_SYMBOLS, derivatives))
    return {
        name: expr.xreplace(values)
        for name, expr in zip(REFERENCE_SIGNALS, reference_formulas(), strict=True)
    }
