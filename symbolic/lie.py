"""Lie derivatives and Sontag's universal formula for a control-Lyapunov function.

For a control-affine system ``x' = f(x) + h(x) u`` and a CLF ``V(x)``:

- eq (6): ``V' = L_f V + L_h V u`` with ``L_f V = dV/dx f`` (scalar) and
  ``L_h V = dV/dx h`` (a 1 x m row);
- eq (8), Sontag's formula with the weight ``R`` (the general form of the
  paper's ``R = rho I`` print, see ``docs/equations.md``), with ``m = L_f V`` and
  ``n = (L_h V)^T``::

      u1 = -R^-1 n (m + sqrt(m^2 + r(x) n^T R^-1 n)) / (n^T R^-1 n),  n != 0
      u1 = 0,                                                          n == 0

  which gives ``V' = -sqrt(m^2 + r n^T R^-1 n) <= 0``.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sm

from symbolic.functions import small_inverse
from symbolic.safe_expr import safe_expr, safe_matrix, safe_symbols, symbol_map

__all__ = ["lie_derivatives", "sontag_law", "sontag_vdot"]


def _column(x, name: str = "x", symbols=None) -> sm.Matrix:
    m = safe_matrix(x, name=name, symbols=symbols)
    return m if m.cols == 1 else m.T


def lie_derivatives(f, h, V: sm.Expr, x: Sequence) -> tuple[sm.Expr, sm.Matrix]:
    """Return ``(L_f V, L_h V)`` for ``x' = f(x) + h(x) u``.

    Parameters
    ----------
    f : sequence or Matrix (n)
        Drift vector field.
    h : Matrix (n x m)
        Input matrix; a sequence of n entries is taken as one input column.
    V : Expr
        Lyapunov-function candidate in the symbols ``x``.
    x : sequence of Symbol (n)
        The state.

    Returns
    -------
    LfV : Expr
    LhV : Matrix (1 x m)
    """
    x = sm.Matrix(safe_symbols(list(x) if not isinstance(x, str) else x, name="x"))
    known = symbol_map(x)
    f = _column(f, "f", known)
    h = safe_matrix(h, name="h", symbols=known)
    V = safe_expr(V, name="V", symbols=known)
    if h.rows != x.rows and h.cols == x.rows and h.rows == 1:
        h = h.T
    if f.rows != x.rows or h.rows != x.rows:
        raise ValueError(
            f"shapes: x has {x.rows} entries but f has {f.rows} and h has {h.rows} rows"
        )
    grad = sm.Matrix([V]).jacobian(x)
    return (grad * f)[0, 0], grad * h


def sontag_law(LfV: sm.Expr, LhV, r: sm.Expr, R) -> sm.Matrix:
    """Sontag's formula (8) as a symbolic column (a ``Piecewise`` at ``n = 0``).

    Parameters
    ----------
    LfV : Expr
        ``m(x) = L_f V``.
    LhV : Matrix (1 x m) or sequence
        ``L_h V``; ``n = (L_h V)^T``.
    r : Expr
        State weight ``r(x) >= 0`` of the cost (5).
    R : Matrix (m x m)
        Input weight, symmetric positive definite.
    """
    n = _column(LhV, "LhV")
    known = symbol_map(n.free_symbols)
    LfV = safe_expr(LfV, name="LfV", symbols=known)
    r = safe_expr(r, name="r", symbols=known)
    R = safe_matrix(R, name="R", symbols=known)
    if R.shape != (n.rows, n.rows):
        raise ValueError(f"R must be {n.rows} x {n.rows}, got {R.shape}")
    r_inv = small_inverse(R)
    q = (n.T * r_inv * n)[0, 0]
    # The n = 0 branch must also be safe in generated code, where common
    # subexpressions are computed before the Piecewise picks a branch.
    q_safe = sm.Piecewise((1, sm.Eq(q, 0)), (q, True))
    gain = (LfV + sm.sqrt(LfV**2 + r * q)) / q_safe
    return sm.Matrix([sm.Piecewise((0, sm.Eq(q, 0)), (-gain * e, True)) for e in (r_inv * n)])


def sontag_vdot(LfV: sm.Expr, LhV, r: sm.Expr, R) -> sm.Expr:
    """``V'`` under Sontag's law: ``-sqrt(m^2 + r n^T R^-1 n)`` (for ``n != 0``)."""
    n = _column(LhV, "LhV")
    known = symbol_map(n.free_symbols)
    LfV = safe_expr(LfV, name="LfV", symbols=known)
    r = safe_expr(r, name="r", symbols=known)
    q = (n.T * small_inverse(safe_matrix(R, name="R", symbols=known)) * n)[0, 0]
    return -sm.sqrt(LfV**2 + r * q)
