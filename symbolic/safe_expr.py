"""SymPy objects from user input without running any code.

``sympy.sympify``, ``sympy.Matrix`` and ``parse_expr`` evaluate a string as
Python, so a string given to a public function could run anything
(``"__import__('os').system(...)"``). Every public entry point of
:mod:`symbolic` and :mod:`wmr_control` that takes an expression converts it
here instead:

- a **string** is parsed with Python's :mod:`ast` (parsing never runs code)
  and the tree is turned into SymPy objects from an allow-list: numbers,
  names (which become symbols), ``+ - * / **``, unary ``+``/``-``, and calls
  of the functions of :data:`ALLOWED_FUNCTIONS` with positional arguments;
  anything else (attributes, subscripts, keywords, lambdas, comparisons,
  strings, names starting with ``_`` …) raises :class:`ValueError` naming the
  argument and the construct;
- a **SymPy object** is taken as it is; an **int** or **float** (NumPy scalars
  included) becomes a SymPy number; anything else is refused.

Nothing here calls ``sympify``, ``parse_expr`` or ``eval``.
"""

from __future__ import annotations

import ast
import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np
import sympy as sm

__all__ = [
    "ALLOWED_FUNCTIONS",
    "MAX_LENGTH",
    "parse_expression",
    "safe_expr",
    "safe_matrix",
    "safe_symbols",
]

#: Functions a string may call, by the name it uses.
ALLOWED_FUNCTIONS = {
    "sin": sm.sin,
    "cos": sm.cos,
    "tan": sm.tan,
    "cot": sm.cot,
    "sec": sm.sec,
    "csc": sm.csc,
    "asin": sm.asin,
    "acos": sm.acos,
    "atan": sm.atan,
    "atan2": sm.atan2,
    "sinh": sm.sinh,
    "cosh": sm.cosh,
    "tanh": sm.tanh,
    "asinh": sm.asinh,
    "acosh": sm.acosh,
    "atanh": sm.atanh,
    "exp": sm.exp,
    "log": sm.log,
    "sqrt": sm.sqrt,
    "Abs": sm.Abs,
    "abs": sm.Abs,
    "sign": sm.sign,
    "Min": sm.Min,
    "Max": sm.Max,
}

#: Names that stand for constants rather than symbols.
CONSTANTS = {"pi": sm.pi, "E": sm.E}

#: Longest string accepted (characters), and deepest expression tree.
MAX_LENGTH = 10_000
MAX_DEPTH = 400
#: A power of two numbers is refused when its result would have more digits.
MAX_DIGITS = 1_000

_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
}

_ALLOWED_TEXT = "numbers, names, + - * / **, unary -, and calls of " + ", ".join(
    sorted(ALLOWED_FUNCTIONS)
)


def _refuse(name: str, text: str, construct: str) -> ValueError:
    shown = text if len(text) <= 80 else text[:77] + "..."
    return ValueError(
        f"{name} = {shown!r} is invalid: {construct} is not allowed in an expression "
        f"(allowed: {_ALLOWED_TEXT})"
    )


def _check_power(base, exp, name, text):
    if isinstance(base, sm.Number) and isinstance(exp, sm.Number) and base != 0:
        digits = abs(float(exp)) * abs(math.log10(abs(float(base)))) if abs(base) != 1 else 0
        if not digits <= MAX_DIGITS:
            raise _refuse(name, text, f"a power with a result of about {digits:.3g} digits")


def parse_expression(text: str, *, name: str = "expression", symbols: Mapping | None = None):
    """Parse ``text`` into a SymPy expression (or nested lists of them).

    Parameters
    ----------
    text : str
        E.g. ``"0.4*cos(0.2*t) + sin(t)**2"``.
    name : str
        The argument's name, for error messages.
    symbols : mapping of str to Symbol, optional
        Names that stand for given symbols (``{"t": t}``); other names become
        ``Symbol(name)``.

    Raises
    ------
    ValueError
        On a syntax error or any construct outside the allow-list.
    """
    if len(text) > MAX_LENGTH:
        raise ValueError(
            f"{name} is invalid: an expression string of {len(text)} characters is longer "
            f"than the allowed {MAX_LENGTH}"
        )
    known = dict(symbols or {})
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{name} = {text!r} is invalid: not an expression ({exc.msg})") from None
    except (RecursionError, MemoryError):
        raise _refuse(name, text, f"nesting deeper than {MAX_DEPTH}") from None

    def build(node, depth):
        if depth > MAX_DEPTH:
            raise _refuse(name, text, f"nesting deeper than {MAX_DEPTH}")
        if isinstance(node, ast.Expression):
            return build(node.body, depth + 1)
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _refuse(name, text, f"the constant {value!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise _refuse(name, text, f"the non-finite number {value!r}")
            return sm.Integer(value) if isinstance(value, int) else sm.Float(value)
        if isinstance(node, ast.Name):
            ident = node.id
            if ident.startswith("_"):
                raise _refuse(name, text, f"the name {ident!r} (names may not start with _)")
            if ident in known:
                return known[ident]
            if ident in CONSTANTS:
                return CONSTANTS[ident]
            if ident in ALLOWED_FUNCTIONS:
                raise _refuse(name, text, f"the function name {ident!r} without a call")
            return sm.Symbol(ident)
        if isinstance(node, ast.UnaryOp):
            operand = build(node.operand, depth + 1)
            if isinstance(node.op, ast.USub):
                return -operand
            if isinstance(node.op, ast.UAdd):
                return operand
            raise _refuse(name, text, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.BitXor):
                raise _refuse(name, text, "'^' (write powers as **)")
            left, right = build(node.left, depth + 1), build(node.right, depth + 1)
            if isinstance(left, list) or isinstance(right, list):
                raise _refuse(name, text, "arithmetic on a list")
            if isinstance(node.op, ast.Pow):
                _check_power(left, right, name, text)
                return left**right
            op = _BINARY.get(type(node.op))
            if op is None:
                raise _refuse(name, text, f"the operator {type(node.op).__name__}")
            return op(left, right)
        if isinstance(node, ast.Call):
            func = node.func
            if not isinstance(func, ast.Name) or func.id not in ALLOWED_FUNCTIONS:
                what = func.id if isinstance(func, ast.Name) else ast.unparse(func)
                raise _refuse(name, text, f"a call of {what!r}")
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise _refuse(name, text, f"keyword or * arguments in a call of {func.id!r}")
            args = [build(a, depth + 1) for a in node.args]
            if any(isinstance(a, list) for a in args):
                raise _refuse(name, text, f"a list as an argument of {func.id!r}")
            try:
                return ALLOWED_FUNCTIONS[func.id](*args)
            except TypeError as exc:
                raise ValueError(f"{name} = {text!r} is invalid: {func.id}: {exc}") from None
        if isinstance(node, (ast.List, ast.Tuple)):
            return [build(e, depth + 1) for e in node.elts]
        raise _refuse(name, text, f"the construct {type(node).__name__}")

    return build(tree, 0)


def safe_expr(value, *, name: str = "expression", symbols: Mapping | None = None) -> sm.Basic:
    """A SymPy expression from a SymPy object, a number or a string, safely.

    Strings go through :func:`parse_expression`; ints and floats (NumPy
    scalars included) become SymPy numbers; SymPy objects pass unchanged.
    Anything else (bool, complex, lists, arbitrary objects) raises.
    """
    if isinstance(value, sm.Basic):
        return value
    if isinstance(value, str):
        out = parse_expression(value, name=name, symbols=symbols)
        if isinstance(out, list):
            raise ValueError(f"{name} = {value!r} is invalid: expected one expression, got a list")
        return out
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} = {value!r} is invalid: a bool is not an expression")
    if isinstance(value, numbers.Integral):
        return sm.Integer(int(value))
    if isinstance(value, numbers.Real):
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{name} = {value!r} is invalid: must be finite (not NaN or inf)")
        return sm.Float(number)
    raise TypeError(
        f"{name} = {value!r} is invalid: expected a SymPy expression, a real number or an "
        f"expression string, got {type(value).__name__}"
    )


def _nested(value, name, symbols):
    if isinstance(value, sm.MatrixBase):
        return value.tolist()
    if isinstance(value, str):
        parsed = parse_expression(value, name=name, symbols=symbols)
        return parsed
    if isinstance(value, np.ndarray):
        return _nested(value.tolist(), name, symbols)
    if isinstance(value, Sequence):
        return [_nested(v, name, symbols) for v in value]
    if hasattr(value, "__iter__") and not isinstance(value, (sm.Basic, Mapping)):
        return [_nested(v, name, symbols) for v in value]
    return safe_expr(value, name=name, symbols=symbols)


def _to_basic(item, name, symbols):
    if isinstance(item, list):
        return [_to_basic(v, name, symbols) for v in item]
    return safe_expr(item, name=name, symbols=symbols)


def safe_matrix(value, *, name: str = "matrix", symbols: Mapping | None = None) -> sm.Matrix:
    """A (new, mutable) SymPy Matrix from a Matrix, an array, nested sequences
    of expressions/numbers/strings, or a string such as ``"[[1, x], [0, 1]]"``.

    A flat sequence gives a column. Every entry goes through :func:`safe_expr`.
    """
    nested = _to_basic(_nested(value, name, symbols), name, symbols)
    if not isinstance(nested, list):
        nested = [nested]
    try:
        return sm.Matrix(nested)
    except (ValueError, TypeError, IndexError) as exc:
        raise ValueError(f"{name} is invalid: not a matrix ({exc})") from None


def safe_symbols(value, *, name: str = "x", real: bool = True) -> tuple:
    """A tuple of Symbols from Symbols or identifier strings (``"x1"`` or
    ``"x1 x2"``); an identifier string becomes ``Symbol(name, real=real)``."""
    if isinstance(value, str):
        value = value.replace(",", " ").split()
    if isinstance(value, sm.Basic) and not isinstance(value, sm.MatrixBase):
        value = [value]
    out = []
    for item in value:
        if isinstance(item, str):
            if not item.isidentifier() or item.startswith("_"):
                raise ValueError(f"{name}: {item!r} is invalid: a state name must be an identifier")
            item = sm.Symbol(item, real=real)
        if not isinstance(item, sm.Basic):
            raise TypeError(f"{name}: {item!r} is invalid: expected a Symbol or a name")
        out.append(item)
    return tuple(out)


def symbol_map(*groups) -> dict:
    """``{name: symbol}`` of every Symbol in ``groups`` (for :func:`parse_expression`)."""
    out = {}
    for group in groups:
        for item in group or ():
            if isinstance(item, sm.Symbol):
                out.setdefault(item.name, item)
    return out
