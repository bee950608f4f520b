"""Declared blocks as CasADi expressions (for optimal control).

:func:`casadi_program` evaluates the stages of a program made by
:func:`wmr_control.engine.assemble.assemble` on CasADi symbols, stage by
stage (each stage's expressions once, as in the generated code), so the
physical-limit problem of :mod:`wmr_control.studies.optimal` is built from
the same declarations as the block loop and the fused loop. Guards are
not part of an optimisation problem and are left out; ``Piecewise`` becomes
CasADi's ``if_else``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import sympy as sm

from wmr_control.core.extras import require

__all__ = ["casadi_program", "CASADI_FUNCTIONS"]


def _namespace(ca) -> dict:
    def piecewise(*pairs):
        out = None
        for value, cond in reversed(pairs):
            out = value if out is None else ca.if_else(cond, value, out)
        return out

    return {
        "sin": ca.sin,
        "cos": ca.cos,
        "tan": ca.tan,
        "atan": ca.atan,
        "atan2": ca.atan2,
        "asin": ca.asin,
        "acos": ca.acos,
        "sqrt": ca.sqrt,
        "exp": ca.exp,
        "log": ca.log,
        "Abs": ca.fabs,
        "sign": ca.sign,
        "tanh": ca.tanh,
        "sinh": ca.sinh,
        "cosh": ca.cosh,
        "Min": ca.fmin,
        "Max": ca.fmax,
        "floor": ca.floor,
        "pi": math.pi,
        "Piecewise": piecewise,
    }


#: The SymPy functions the translation knows (others are refused by name).
CASADI_FUNCTIONS = (
    "sin cos tan atan atan2 asin acos sqrt exp log Abs sign tanh sinh cosh Min Max floor Piecewise"
).split()


def _translator(ca, env: dict):
    """``to_casadi(expr)``: a walk over the SymPy DAG (each shared node once);
    no code is printed or executed."""
    namespace = _namespace(ca)
    relations = {
        sm.GreaterThan: lambda a, b: a >= b,
        sm.StrictGreaterThan: lambda a, b: a > b,
        sm.LessThan: lambda a, b: a <= b,
        sm.StrictLessThan: lambda a, b: a < b,
    }
    done: dict = {}

    def walk(node):
        key = id(node)
        if key in done:
            return done[key][1]
        if node in env:
            out = env[node]
        elif isinstance(node, (sm.Number, sm.NumberSymbol)):
            out = float(node)
        elif node is sm.true:
            out = 1
        elif node is sm.false:
            out = 0
        elif isinstance(node, sm.Add):
            out = walk(node.args[0])
            for a in node.args[1:]:
                out = out + walk(a)
        elif isinstance(node, sm.Mul):
            out = walk(node.args[0])
            for a in node.args[1:]:
                out = out * walk(a)
        elif isinstance(node, sm.Pow):
            out = walk(node.base) ** walk(node.exp)
        elif isinstance(node, sm.Piecewise):
            out = namespace["Piecewise"](*((walk(e), walk(c)) for e, c in node.args))
        elif type(node) in relations:
            out = relations[type(node)](walk(node.args[0]), walk(node.args[1]))
        elif isinstance(node, (sm.Function, sm.Min, sm.Max)) and type(node).__name__ in namespace:
            args = [walk(a) for a in node.args]
            fn = namespace[type(node).__name__]
            out = args[0]
            if type(node) in (sm.Min, sm.Max):
                for a in args[1:]:
                    out = fn(out, a)
            else:
                out = fn(*args)
        else:
            raise ValueError(
                f"casadi: cannot translate {type(node).__name__} ({node}); known functions: "
                f"{', '.join(CASADI_FUNCTIONS)}"
            )
        done[key] = (node, out)  # keep node alive so that its id stays unique
        return out

    return walk


def casadi_program(program, values: Mapping[sm.Symbol, object]) -> list:
    """The results of ``program`` as CasADi expressions.

    Parameters
    ----------
    program : symbolic.program.Program
        E.g. ``assemble(...).program(name, results)``.
    values : dict
        A CasADi expression (or a number) for the time, every state, input
        and parameter symbol of the program.

    Returns
    -------
    list
        One CasADi expression per result.
    """
    ca = require("casadi", "optimal", "optimal control")
    env: dict = dict(values)
    missing = [s for s in (program.time, *program.state, *program.parameters) if s not in env]
    if missing:
        raise ValueError(f"casadi_program: no value for {sorted(map(str, missing))}")
    walk = _translator(ca, env)
    for stage in program.stages:
        for target, expr in zip(stage.targets, stage.exprs):
            env[target] = walk(sm.S.Zero + expr)
    return [walk(sm.S.Zero + r) for r in program.results]


def numbers(assignments: Mapping, symbols: Sequence) -> dict:
    """``{symbol: float}`` for the given symbols (helper for fixed parameters)."""
    return {s: float(assignments[s]) for s in symbols}
