"""A control-affine model as a stage of its own (for :mod:`symbolic.program`).

The laws of this project need the nominal model ``x' = f(x) + h(x) u`` only
through the values of ``f``, ``h`` and the Jacobian of ``h`` at the current
state. Building a law on the full expressions of ``f`` and ``h`` makes it as
big as the model times the law (a variant robot's mass matrix inverse
copied into every Lie derivative and inverse); building it on placeholder
functions ``F_i(x)``, ``H_ij(x)`` keeps the law small, and one *model stage*
computes the placeholders' values once per evaluation::

    law = composite_law(F, H, x)           # F, H from placeholders(x, n, m)
    model = ModelStage(f, h, x, F, H)      # the stage and the signal symbols
    exprs = [model.unstage(e) for e in law["outputs"]]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import sympy as sm

from symbolic.program import Stage

__all__ = ["placeholders", "ModelStage", "replace_symbols"]


def placeholders(x: Sequence[sm.Symbol], n: int, m: int) -> tuple[sm.Matrix, sm.Matrix]:
    """Undefined real functions ``F_i(x)`` (n) and ``H_ij(x)`` (n x m)."""
    F = sm.Matrix([sm.Function(f"F{i}", real=True)(*x) for i in range(n)])
    H = sm.Matrix(n, m, lambda i, j: sm.Function(f"H{i}{j}", real=True)(*x))
    return F, H


def replace_symbols(expr: sm.Expr, mapping: Mapping) -> sm.Expr:
    """``expr.xreplace(mapping)`` without evaluating the rebuilt nodes again.

    Replacing symbols by symbols changes nothing that evaluation could
    simplify, and evaluating again can be ruinous: ``Abs`` of a long argument
    may expand it into ``sqrt(arg conjugate(arg))``.
    """
    with sm.evaluate(False):
        return expr.xreplace(dict(mapping))


class ModelStage:
    """The stage that computes ``F``, ``H`` and ``dH/dx`` of a model.

    Parameters
    ----------
    f, h : Matrix
        The model's drift (n) and input matrix (n x m) in the symbols ``x``.
    x : sequence of Symbol
    F, H : Matrix
        The placeholders the law was built on (:func:`placeholders`).
    name : str
        Stage name, for messages.
    prefix : str
        Prefix of the signal symbols (keep them apart from other stages').
    bind : dict, optional
        Replacements applied to the model expressions (e.g. the model's
        parameter symbols by the program's parameter symbols, its state by
        the program's state).
    """

    def __init__(self, f, h, x, F, H, *, name="nominal model", prefix="S_", bind=None):
        f, h = sm.Matrix(f), sm.Matrix(h)
        n, m = h.shape
        x = list(x)
        self.signals: dict = {}
        targets, exprs = [], []
        bind = dict(bind or {})

        def add(key, placeholder, expr):
            sym = sm.Symbol(f"{prefix}{key}", real=True)
            self.signals[placeholder] = sym
            targets.append(sym)
            exprs.append(replace_symbols(expr, bind))

        for i in range(n):
            add(f"F{i}", F[i], f[i])
        for i in range(n):
            for j in range(m):
                add(f"H{i}{j}", H[i, j], h[i, j])
        for i in range(n):
            for j in range(m):
                for k in range(n):
                    add(f"dH{i}{j}_{k}", H[i, j].diff(x[k]), h[i, j].diff(x[k]))
        self.stage = Stage(name, tuple(targets), tuple(exprs))
        self.F = sm.Matrix([self.signals[F[i]] for i in range(n)])
        self.H = sm.Matrix(n, m, lambda i, j: self.signals[H[i, j]])
        self._derivatives = {k: v for k, v in self.signals.items() if isinstance(k, sm.Derivative)}
        self._values = {k: v for k, v in self.signals.items() if not isinstance(k, sm.Derivative)}

    def unstage(self, expr: sm.Expr, bind: Mapping | None = None) -> sm.Expr:
        """``expr`` with the placeholders (and their derivatives) replaced by
        the stage's signals, then ``bind`` applied."""
        out = replace_symbols(expr, self._derivatives)  # derivatives first: they contain F, H
        out = replace_symbols(out, self._values)
        return replace_symbols(out, bind) if bind else out
