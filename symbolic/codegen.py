"""Code generation: symbolic expressions to fast numeric functions.

Every numeric function the blocks call is generated here from a SymPy
expression with :func:`sympy.lambdify` and common-subexpression elimination:

- the *scalar* form uses Python's ``math`` module on floats (several times
  faster than NumPy on scalars) and returns a list of floats;
- the *vectorized* form uses NumPy and broadcasts over arrays of states, for
  batches (Monte Carlo, grids).

Generated functions are cached by :func:`functools.lru_cache` at the level of
the model builders that call :func:`generate`, so a process derives and
generates each model once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sm

from symbolic.safe_expr import safe_expr, safe_symbols, symbol_map

__all__ = ["GeneratedFunction", "generate"]


@dataclass(frozen=True)
class GeneratedFunction:
    """A pair of numeric functions generated from one list of expressions.

    Attributes
    ----------
    name : str
        What the function computes (for error messages and repr).
    args : tuple of Symbol
        The positional arguments, in order.
    exprs : tuple of Expr
        The expressions, one per output.
    scalar : callable
        ``scalar(*floats) -> list[float]`` using ``math``.
    vectorized : callable
        ``vectorized(*arrays) -> ndarray`` of shape ``(len(exprs), ...)``.
    """

    name: str
    args: tuple
    exprs: tuple
    scalar: Callable
    vectorized: Callable

    def __call__(self, *values: float) -> list:
        return self.scalar(*values)

    def __repr__(self) -> str:
        names = ", ".join(str(a) for a in self.args)
        return f"<GeneratedFunction {self.name}({names}) -> {len(self.exprs)} outputs>"


def generate(
    name: str, exprs: Sequence | sm.Matrix, args: Sequence[sm.Symbol]
) -> GeneratedFunction:
    """Generate scalar and vectorized numeric functions of ``exprs``.

    Parameters
    ----------
    name : str
        A label for the function.
    exprs : sequence of Expr or Matrix
        The outputs; a Matrix is flattened row by row.
    args : sequence of Symbol
        The positional arguments. Every free symbol of ``exprs`` must be one.

    Returns
    -------
    GeneratedFunction

    Raises
    ------
    ValueError
        If an expression has a free symbol that is not an argument, or still
        depends on time through a ``dynamicsymbol``.
    """
    args = safe_symbols(args, name=f"generate({name!r}): args")
    known = symbol_map(args)
    if isinstance(exprs, (str, sm.Basic)) and not isinstance(exprs, sm.MatrixBase):
        exprs = [exprs]
    flat = [
        safe_expr(e, name=f"generate({name!r}): exprs[{i}]", symbols=known)
        for i, e in enumerate(exprs)
    ]
    free = set().union(*(e.free_symbols for e in flat)) if flat else set()
    missing = free - set(args)
    if missing:
        raise ValueError(
            f"generate({name!r}): expressions use symbols that are not arguments: "
            f"{sorted(map(str, missing))}"
        )
    undefined = (
        set().union(*(e.atoms(sm.core.function.AppliedUndef) for e in flat)) if flat else set()
    )
    if undefined:
        raise ValueError(
            f"generate({name!r}): replace time-dependent symbols first: "
            f"{sorted(map(str, undefined))}"
        )
    scalar = sm.lambdify(args, flat, modules="math", cse=True)
    numpy_fn = sm.lambdify(args, flat, modules="numpy", cse=True)

    def vectorized(*values):
        arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in values])
        out = numpy_fn(*arrays)
        shape = arrays[0].shape if arrays else ()
        return np.array([np.broadcast_to(o, shape) for o in out], dtype=float)

    return GeneratedFunction(name, args, tuple(flat), scalar, vectorized)
