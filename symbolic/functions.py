"""Sign-safe building blocks used by the control laws, written symbolically.

- :func:`sat` — the saturation that replaces ``sgn`` (the paper's Remark 1):
  ``sat(x / width)``, linear inside the boundary layer ``|x| < width``;
- :func:`sig` — the signed power ``sign(x) |x|^p``, the real value of ``x^p``
  for the odd-over-odd exponents of eqs (12)–(15); it never takes a fractional
  power of a negative number.

Both are written as SymPy expressions (a ``Piecewise`` and ``sign*Abs``) so that
they can be differentiated and generated like every other equation.
"""

from __future__ import annotations

import sympy as sm

__all__ = ["sat", "sig", "abs_pow"]


def sat(x: sm.Expr, width: sm.Expr = sm.S.One) -> sm.Expr:
    """Unit saturation of ``x / width``: ``-1``, ``x / width`` or ``1``."""
    z = x / width
    return sm.Piecewise((-1, z < -1), (1, z > 1), (z, True))


def sig(x: sm.Expr, power: sm.Expr) -> sm.Expr:
    """Signed power ``sign(x) |x|**power`` (odd in ``x``, real for ``x < 0``)."""
    return sm.sign(x) * sm.Abs(x) ** power


def abs_pow(x: sm.Expr, power: sm.Expr) -> sm.Expr:
    """``|x|**power``: the real value of ``x**power`` for an even-over-odd power."""
    return sm.Abs(x) ** power
