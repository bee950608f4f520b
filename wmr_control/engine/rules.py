"""The rules between parameters: one SymPy definition each, printed to Python and to C.

A block's :class:`~wmr_control.engine.declaration.Constraint` (a ratio
between two parameters, a symmetric matrix, the smallest eigenvalue of a
symmetric matrix, the condition number of a matrix of parameters) is
checked by the Python block (:meth:`Constraint.check`, the composite law's
``check_ah``) and by the C library's ``<prefix>_check_params``
(:mod:`wmr_control.engine.ccode`). Both come from :func:`rule_form`: a few
intermediate values and a condition, SymPy expressions in the parameters'
entries, printed by the Python printer of :mod:`symbolic.program` (run on
doubles as IEEE arithmetic runs them, :mod:`wmr_control.engine.ieee`) and
by the C printer, so the two give the same verdict on every value, NaN and
infinities included, with no formula written twice.

Closed forms exist up to 2 x 2; a larger matrix has none here (Python
falls back to NumPy, the C library lists the rule as not checked).
"""

from __future__ import annotations

import numbers
import threading
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import sympy as sm

from symbolic.program import Program, Stage

__all__ = ["Hypot", "RuleForm", "condition_number", "field_symbol", "holds", "rule_form"]

#: ``numpy.allclose``'s tolerances, the symmetric rule's.
RTOL, ATOL = 1e-05, 1e-08


class Hypot(sm.Function):
    """``hypot(x, y)``: ``sqrt(x^2 + y^2)`` without overflow or underflow
    (C99's ``hypot``, Python's ``math.hypot``)."""

    nargs = 2

    def _pythoncode(self, printer):
        x, y = (printer._print(a) for a in self.args)
        return f"math.hypot({x}, {y})"

    def _ccode(self, printer):
        x, y = (printer._print(a) for a in self.args)
        return f"hypot({x}, {y})"


@dataclass(frozen=True)
class RuleForm:
    """A rule as SymPy.

    Attributes
    ----------
    lines : tuple of (Symbol, Expr)
        Intermediate values, each in the parameters and the earlier ones.
    ok : Boolean
        True exactly when the rule holds (False when a value in it is NaN).
    fields : tuple of (key, entry)
        The parameter entries it reads (``entry`` None for a scalar), in
        the order of :func:`field_symbol`'s symbols.
    value : Symbol, optional
        The line to report (the ratio, the smallest eigenvalue, the
        condition number).
    """

    lines: tuple
    ok: sm.Basic
    fields: tuple
    value: sm.Symbol | None = None


def field_symbol(key: str, entry=None) -> sm.Symbol:
    """The symbol of the parameter ``key`` (``entry`` ``(i, j)`` of a matrix)
    in a rule's form."""
    name = key if entry is None else f"{key}[{entry[0]}][{entry[1]}]"
    return sm.Symbol(f"rule:{name}", real=True)


def _matrix(key: str, n: int) -> sm.Matrix:
    return sm.Matrix(n, n, lambda i, j: field_symbol(key, (i, j)))


def _line(name: str) -> sm.Symbol:
    # no assumptions: real=True would mean finite, and SymPy would drop the
    # tests "< oo" that refuse an infinite value
    return sm.Symbol(name)


def _ratio(keys, low, high) -> RuleForm:
    a, b = keys[:2]
    ratio = _line("ratio")
    tests = ([ratio > low] if low is not None else []) + (
        [ratio < high] if high is not None else []
    )
    lines = ((ratio, field_symbol(a) / field_symbol(b)),)
    return RuleForm(lines, sm.And(*tests), ((a, None), (b, None)), ratio)


def _symmetric(key: str, n: int) -> RuleForm:
    m = _matrix(key, n)
    pairs = [
        sm.Abs(m[i, j] - m[j, i]) <= ATOL + RTOL * sm.Abs(m[j, i])
        for i in range(n)
        for j in range(n)
        if i != j
    ]
    return RuleForm((), sm.And(*pairs), tuple((key, (i, j)) for i in range(n) for j in range(n)))


def _min_eigenvalue(key: str, n: int, bound: float, inclusive: bool) -> RuleForm:
    """The smallest eigenvalue of the symmetric ``keys[0]`` from its lower
    triangle (as ``numpy.linalg.eigvalsh``), against ``bound``: ``det / (mean + half)`` when
    the mean of the eigenvalues is positive (no cancellation when they
    differ by many orders of magnitude), else ``mean - half``."""
    m = _matrix(key, n)
    low = _line("low")
    if n == 1:
        lines = ((low, m[0, 0]),)
    else:
        a, b, d = m[0, 0], m[1, 0], m[1, 1]
        mean, half = _line("mean"), _line("half")
        h = sm.Rational(1, 2)
        with sm.evaluate(False):  # the order of operations as written
            lines = (
                (mean, h * a + h * d),
                (half, Hypot(h * a - h * d, b)),
                (
                    low,
                    sm.Piecewise(((a * d - b * b) / (mean + half), mean > 0), (mean - half, True)),
                ),
            )
    ok = low >= bound if inclusive else low > bound
    fields = tuple((key, (i, j)) for i in range(n) for j in range(n))
    return RuleForm(lines, ok, fields, low)


def _condition(matrix: sm.Matrix, high: float) -> RuleForm:
    """``cond(matrix) < high`` for a 1 x 1 or 2 x 2 matrix: the largest
    singular value squared over ``|det|``, of the matrix scaled by its
    largest entry (no overflow; a NaN or infinite entry fails)."""
    m = matrix.shape[0]
    e = [[_line(f"ah{i}{j}") for j in range(m)] for i in range(m)]
    lines = [(e[i][j], matrix[i, j]) for i in range(m) for j in range(m)]
    if m == 1:
        x = e[0][0]
        cond = _line("cond")
        invertible = sm.And(sm.Abs(x) < sm.oo, sm.Ne(x, 0))
        lines.append((cond, sm.Piecewise((1.0, invertible), (sm.oo, True))))
        return RuleForm(tuple(lines), invertible, (), cond)
    big, inv, det, f2, gap, smax2, cond = (
        _line(n) for n in ("big", "inv", "det", "f2", "gap", "smax2", "cond")
    )
    flat = [x for row in e for x in row]
    with sm.evaluate(False):
        b = [_line(f"b{i}{j}") for i in range(2) for j in range(2)]
        # the largest entry, two at a time (Python's max: a NaN stays)
        running = [_line(f"big{k}") for k in range(1, 3)] + [big]
        lines += [(running[0], sm.Max(sm.Abs(flat[0]), sm.Abs(flat[1])))]
        lines += [(running[k], sm.Max(running[k - 1], sm.Abs(flat[k + 1]))) for k in (1, 2)]
        lines += [
            (inv, sm.Piecewise((1 / big, sm.And(big > 0, big < sm.oo)), (0, True))),
            *((bij, x * inv) for bij, x in zip(b, flat)),
            (det, sm.Abs(b[0] * b[3] - b[1] * b[2])),
            (f2, b[0] * b[0] + b[1] * b[1] + b[2] * b[2] + b[3] * b[3]),
            # the largest singular value squared; cond = smax^2 / |det|
            (gap, sm.sqrt(sm.Max(0, (f2 - 2 * det) * (f2 + 2 * det)))),
            (smax2, f2 / 2 + gap / 2),
            (cond, sm.Piecewise((smax2 / det, det > 0), (sm.oo, True))),
        ]
    return RuleForm(tuple(lines), sm.And(det > 0, smax2 < high * det), (), cond)


def _number(c, what: str, value):
    """A bound as a float (None stays): never a string for SymPy to parse."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"Constraint {c.name}: {what} = {value!r} must be a number")
    return float(value)


def _sympy_matrix(c) -> sm.Matrix:
    """``c.matrix`` as a SymPy matrix of expressions or numbers (no string)."""
    rows = c.matrix.tolist() if isinstance(c.matrix, sm.MatrixBase) else c.matrix
    try:
        entries = [x for row in rows for x in row]
    except TypeError:
        entries = [None]
    if not entries or not all(
        isinstance(x, sm.Basic) or (isinstance(x, numbers.Real) and not isinstance(x, bool))
        for x in entries
    ):
        raise TypeError(
            f"Constraint {c.name}: matrix must be a SymPy matrix (or rows) of expressions in "
            f"the parameter symbols, got {c.matrix!r}"
        )
    return sm.Matrix(rows)


def rule_form(c, shapes: Mapping) -> RuleForm | str:
    """The form of the constraint ``c`` given the shapes of the parameters
    (``{key: None | (rows, cols)}``), or why it has none."""
    low, high = _number(c, "low", c.low), _number(c, "high", c.high)
    missing = [k for k in c.keys if k not in shapes]
    if missing:
        return f"{', '.join(missing)} not in the parameters"
    if c.kind == "ratio":
        if shapes[c.keys[0]] is not None or shapes[c.keys[1]] is not None:
            return "a ratio of matrices"
        return _ratio(c.keys, low, high)
    if c.kind == "condition":
        matrix = _sympy_matrix(c)
        if matrix.shape[0] != matrix.shape[1] or matrix.shape[0] > 2:
            return "only up to 2 x 2 in closed form"
        return _condition(matrix, high)
    shape = shapes[c.keys[0]]
    if not shape or shape[0] != shape[1]:
        return f"{c.keys[0]} is not a square matrix"
    if c.kind == "symmetric":
        return _symmetric(c.keys[0], shape[0])
    if shape[0] > 2:
        return "only up to 2 x 2 in closed form"
    return _min_eigenvalue(c.keys[0], shape[0], low, c.inclusive)


def _program(form: RuleForm, args: tuple) -> Program:
    """The form as a program: ``x`` the fields (or ``args``), results
    ``[1.0 if ok else 0.0, value]``, one stage per line."""
    stages = tuple(Stage(t.name, (t,), (e,)) for t, e in form.lines)
    value = form.value if form.value is not None else sm.S.Zero
    verdict = sm.Piecewise((1.0, form.ok), (0.0, True))
    return Program("rule", sm.Symbol("t", real=True), args, (), stages, (verdict, value))


_FUNCTIONS: dict = {}
_LOCK = threading.Lock()


def _function(key, form: RuleForm, args: tuple):
    """The Python function of a form (made once per ``key``): the program
    printed from SymPy and imported through the verified code cache, as every
    generated program is (no ``exec`` of a string)."""
    found = _FUNCTIONS.get(key)
    if found is None:
        from wmr_control.engine.cache import cache_dir, python_function
        from wmr_control.engine.ieee import ieee_step

        found = ieee_step(python_function(_program(form, args), cache_dir()))
        with _LOCK:
            _FUNCTIONS[key] = found
    return found


def _run(fn, x) -> tuple[bool, float]:
    out = [0.0, 0.0]
    status = fn(0.0, [float(v) for v in x], [], out)
    # a NaN or an infinite value (the reported line) is no pass
    return (status == 0 or status == -2) and out[0] == 1.0, out[1]


def holds(c, values: Mapping) -> tuple[bool, float | None]:
    """``(the rule c holds for values, the value it tests)`` with ``values``
    by full key (matrices as arrays); a square matrix beyond 2 x 2 goes to
    NumPy (``allclose``, ``eigvalsh``)."""
    shapes = {k: None if np.ndim(values[k]) == 0 else np.shape(values[k]) for k in c.keys}
    form = rule_form(c, shapes)
    if isinstance(form, str):
        mat = np.asarray(values[c.keys[0]], dtype=float)
        if c.kind == "symmetric":
            return bool(np.allclose(mat, mat.T, rtol=RTOL, atol=ATOL)), None
        low = float(np.linalg.eigvalsh(mat).min())
        return bool(low >= c.low if c.inclusive else low > c.low), low
    key = (c.name, c.kind, c.keys, c.low, c.high, c.inclusive, tuple(shapes.items()))
    fn = _function(key, form, tuple(field_symbol(k, e) for k, e in form.fields))
    x = [values[k] if e is None else np.asarray(values[k], dtype=float)[e] for k, e in form.fields]
    ok, value = _run(fn, x)
    return ok, None if form.value is None else value


def condition_number(matrix) -> float:
    """The condition number of a numeric 1 x 1 or 2 x 2 matrix by the rule's
    form (:func:`rule_form` of a ``"condition"`` constraint: ``inf`` when
    singular or not finite); ``numpy.linalg.cond`` beyond."""
    mat = np.asarray(matrix, dtype=float)
    n = mat.shape[0]
    if mat.shape != (n, n) or n > 2:
        return float(np.linalg.cond(mat))
    entries = sm.Matrix(n, n, lambda i, j: _line(f"m{i}{j}"))
    form = _condition(entries, 1.0)
    fn = _function(("condition number", n), form, tuple(entries))
    _, value = _run(fn, mat.reshape(-1))
    return value
