"""Sign-safe building blocks used by the control laws, written symbolically.

- :func:`sat` — the saturation that replaces ``sgn`` (the paper's Remark 1):
  ``sat(x / width)``, linear inside the boundary layer ``|x| < width``;
- :func:`sig` — the signed power ``sign(x) |x|^p``, the real value of ``x^p``
  for the odd-over-odd exponents of eqs (12)–(15); it never takes a fractional
  power of a negative number.

``sat`` is a SymPy function (:class:`Sat`) rather than a ``Piecewise``: it
differentiates to :class:`SatSlope`, prints to ``min``/``max`` (``math``) and
``clip`` (NumPy), and stays cheap to build inside large expressions (a
``Piecewise`` would try to simplify its conditions on every construction).
"""

from __future__ import annotations

import sympy as sm

__all__ = [
    "Sat",
    "SatSlope",
    "SmoothSat",
    "SmoothSatSlope",
    "sat",
    "smooth_sat",
    "sig",
    "abs_pow",
    "small_inverse",
    "left_inverse",
    "hadamard_bound",
]


class _Unary(sm.Function):
    """A real function of one argument printed from two templates.

    Subclasses give ``python`` (for ``math`` on floats) and ``numpy`` code
    templates in ``{z}``, and their values at numbers (:meth:`at`).
    """

    nargs = 1
    is_real = True
    python = numpy = ""
    odd = False

    @classmethod
    def at(cls, z):  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    @classmethod
    def eval(cls, z):
        if z.is_Number:
            return cls.at(z)
        if cls.odd and z.could_extract_minus_sign():
            return -cls(-z)
        return None

    def _pythoncode(self, printer):
        return self.python.format(z=printer._print(self.args[0]))

    def _numpycode(self, printer):
        return self.numpy.format(z=printer._print(self.args[0]))

    _lambdacode = _pythoncode


class SatSlope(_Unary):
    """Derivative of :class:`Sat`: 1 inside ``|z| < 1``, 0 outside."""

    python = "(1.0 if abs({z}) < 1.0 else 0.0)"
    numpy = "numpy.where(numpy.abs({z}) < 1.0, 1.0, 0.0)"

    @classmethod
    def at(cls, z):
        return sm.S.One if abs(z) < 1 else sm.S.Zero

    def fdiff(self, argindex=1):
        return sm.S.Zero


class Sat(_Unary):
    """Unit saturation ``min(1, max(-1, z))``."""

    python = "min(1.0, max(-1.0, {z}))"
    numpy = "numpy.clip({z}, -1.0, 1.0)"
    odd = True

    @classmethod
    def at(cls, z):
        return sm.Max(-1, sm.Min(1, z))

    def fdiff(self, argindex=1):
        return SatSlope(self.args[0])


class SmoothSatSlope(_Unary):
    """Derivative of :class:`SmoothSat`: ``1.5 (1 - z^2)`` inside, 0 outside."""

    python = "(1.5 * (1.0 - ({z})*({z})) if abs({z}) < 1.0 else 0.0)"
    numpy = "numpy.where(numpy.abs({z}) < 1.0, 1.5 * (1.0 - ({z})**2), 0.0)"

    @classmethod
    def at(cls, z):
        return sm.Rational(3, 2) * (1 - z**2) if abs(z) < 1 else sm.S.Zero

    def fdiff(self, argindex=1):
        z = self.args[0]
        return sm.Piecewise((-3 * z, sm.Abs(z) < 1), (0, True))


class SmoothSat(_Unary):
    """Saturation with a continuous slope: ``z (3 - z^2) / 2`` inside ``|z| < 1``.

    Equal to ``sat`` outside the boundary layer and odd, with slope 1.5 at 0
    falling to 0 at ``|z| = 1``: its derivative has no jump, so a law that
    is differentiated (the kinematic law, for the exact ``x_d'``) stays
    continuous when a sliding variable enters the layer.
    """

    python = "(0.5 * ({z}) * (3.0 - ({z})*({z})) if abs({z}) < 1.0 else (1.0 if {z} > 0 else -1.0))"
    numpy = "numpy.where(numpy.abs({z}) < 1.0, 0.5 * ({z}) * (3.0 - ({z})**2), numpy.sign({z}))"
    odd = True

    @classmethod
    def at(cls, z):
        return z * (3 - z**2) / 2 if abs(z) < 1 else sm.sign(z)

    def fdiff(self, argindex=1):
        return SmoothSatSlope(self.args[0])


def smooth_sat(x: sm.Expr, width: sm.Expr = sm.S.One) -> sm.Expr:
    """C1 saturation of ``x / width`` (:class:`SmoothSat`)."""
    return SmoothSat(x / width)


def small_inverse(mat: sm.Matrix) -> sm.Matrix:
    """Inverse of a small symbolic matrix by its adjugate.

    SymPy's default (Gaussian elimination) swells on non-diagonal matrices of
    symbols (a variant robot's mass matrix); the adjugate over the
    determinant stays a compact closed form that ``cse`` handles well.
    """
    # adjugate / det, without SymPy's check that det != 0 (``inv`` proves it
    # symbolically, which takes seconds on placeholder entries): invertibility
    # is a property of the numbers, checked numerically where the inverse is
    # used (the a h guard, the condition number of R).
    return mat.adjugate() / mat.det()


def hadamard_bound(mat: sm.Matrix) -> sm.Expr:
    """The product of the norms of the rows of a square ``mat``: the largest
    ``|det(mat)|`` can be (Hadamard's inequality), so ``|det| / bound`` is a
    scale-free measure of how near to singular ``mat`` is."""
    return sm.Mul(*(sm.sqrt(sum(mat[i, j] ** 2 for j in range(mat.cols))) for i in range(mat.rows)))


def left_inverse(h: sm.Matrix) -> sm.Matrix:
    """``h^-1`` for a square ``h``, else the left pseudo-inverse ``(h^T h)^-1 h^T``."""
    if h.rows == h.cols:
        return small_inverse(h)
    return small_inverse(h.T * h) * h.T


def sat(x: sm.Expr, width: sm.Expr = sm.S.One) -> sm.Expr:
    """Unit saturation of ``x / width``: ``-1``, ``x / width`` or ``1``."""
    return Sat(x / width)


def sig(x: sm.Expr, power: sm.Expr) -> sm.Expr:
    """Signed power ``sign(x) |x|**power`` (odd in ``x``, real for ``x < 0``)."""
    return sm.sign(x) * sm.Abs(x) ** power


def abs_pow(x: sm.Expr, power: sm.Expr) -> sm.Expr:
    """``|x|**power``: the real value of ``x**power`` for an even-over-odd power."""
    return sm.Abs(x) ** power
