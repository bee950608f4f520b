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


def placeholders(
    x: Sequence[sm.Symbol], n: int, m: int, f=None, h=None
) -> tuple[sm.Matrix, sm.Matrix]:
    """Placeholders ``F_i`` (n) and ``H_ij`` (n x m) for a model's entries.

    Without ``f``, ``h``: undefined real functions of ``x``. With them, the
    structure of the model is kept, which keeps the law small: an entry that
    is zero stays 0, one that does not depend on ``x`` becomes a plain symbol
    (its derivative is then 0), the others functions of ``x``.
    """
    xs = set(x)

    def make(name, entry):
        if entry is not None and entry == 0:
            return sm.S.Zero
        if entry is not None and not (sm.S.Zero + entry).free_symbols & xs:
            return sm.Symbol(name, real=True)
        return sm.Function(name, real=True)(*x)

    F = sm.Matrix([make(f"F{i}", None if f is None else f[i]) for i in range(n)])
    H = sm.Matrix(n, m, lambda i, j: make(f"H{i}{j}", None if h is None else h[i, j]))
    return F, H


def replace_symbols(expr: sm.Expr, mapping: Mapping) -> sm.Expr:
    """``expr.xreplace(mapping)`` without evaluating the rebuilt nodes again,
    visiting each shared subexpression once.

    Replacing symbols by symbols changes nothing that evaluation could
    simplify, and evaluating again can be ruinous: ``Abs`` of a long argument
    may expand it into ``sqrt(arg conjugate(arg))``. The laws are DAGs with
    much sharing (a pseudo-inverse appears in every entry); a plain tree walk
    would visit a shared node once per path to it.
    """
    mapping = dict(mapping)
    if not mapping or not isinstance(expr, sm.Basic):
        return expr
    done: dict = {}

    def walk(node):
        key = id(node)
        if key in done:
            return done[key][1]
        if node in mapping:
            out = mapping[node]
        elif not node.args:
            out = node
        else:
            args = tuple(walk(a) for a in node.args)
            out = node if all(a is b for a, b in zip(args, node.args)) else node.func(*args)
        done[key] = (node, out)  # keep node alive so that its id stays unique
        return out

    with sm.evaluate(False):
        return walk(expr)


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
            if placeholder == 0 or placeholder in self.signals:
                return  # a structural zero, or already assigned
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
                if isinstance(H[i, j], sm.core.function.AppliedUndef):
                    for k in range(n):
                        add(f"dH{i}{j}_{k}", H[i, j].diff(x[k]), h[i, j].diff(x[k]))
        self.stage = Stage(name, tuple(targets), tuple(exprs))
        self.F = sm.Matrix([self.signals.get(F[i], sm.S.Zero) for i in range(n)])
        self.H = sm.Matrix(n, m, lambda i, j: self.signals.get(H[i, j], sm.S.Zero))
        self._derivatives = {k: v for k, v in self.signals.items() if isinstance(k, sm.Derivative)}
        self._values = {k: v for k, v in self.signals.items() if not isinstance(k, sm.Derivative)}

    def unstage(self, expr: sm.Expr, bind: Mapping | None = None) -> sm.Expr:
        """``expr`` with the placeholders (and their derivatives) replaced by
        the stage's signals, then ``bind`` applied."""
        out = replace_symbols(expr, self._derivatives)  # derivatives first: they contain F, H
        out = replace_symbols(out, self._values)
        return replace_symbols(out, bind) if bind else out
