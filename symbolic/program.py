"""Straight-line programs: a sequence of symbolic stages printed as one function.

A *program* evaluates a closed loop (or one block) the way a block diagram
does, but as one function: each :class:`Stage` assigns a few named signals
from expressions of the arguments and of earlier stages' signals, and may be
followed by :class:`Guard` checks (a denominator away from zero, a speed
above its minimum). Common subexpressions are eliminated inside every stage,
so a big law is computed once; the signals that link stages are plain
variables, so no expression is ever substituted into another (that would
multiply the size of the code).

:func:`program_source` prints the program as the source of a Python function
that uses only ``math`` on floats, builtin ``min``/``max``/``abs`` and
conditional expressions — a subset that CPython runs as it is and that numba
compiles to machine code without change::

    def name(t, x, p, out):
        ...                  # stage assignments and guard checks
        out[0] = ...         # the results
        return 0             # or the number of the guard (or result) that failed

``x`` and ``p`` are sequences of floats (the state and the parameter
vector), ``out`` a preallocated sequence that receives the results. The
status is ``0`` when every guard held and every result is finite;
``k >= 1`` when guard number ``k`` (1-based, in program order) failed;
``-1 - i`` when result ``i`` is not finite; and, in the Python form
(``catch_zero_division=True``), ``FIRST_STAGE_CODE + j`` when stage ``j``
raised a math error (a division by zero, an overflow, a domain error)
divided by zero.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

import sympy as sm
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

__all__ = ["Guard", "Stage", "Program", "program_source", "FIRST_STAGE_CODE", "SquareAsProduct"]

#: Status codes from this value on name the stage that divided by zero.
FIRST_STAGE_CODE = 10_000


@dataclass(frozen=True)
class Guard:
    """A check after a stage: the program fails unless ``value >= 0``.

    Attributes
    ----------
    value : Expr
        E.g. ``|D| - D_min`` for a denominator ``D``; NaN fails too.
    message : str
        What failed, for the error message.
    signal : str
        The signal to blame.
    quantity : Expr, optional
        The value to report when the guard fails (e.g. the denominator
        itself, not its margin): written to ``out[0]`` before returning.
    """

    value: sm.Expr
    message: str
    signal: str
    quantity: sm.Expr | None = None


@dataclass(frozen=True)
class Stage:
    """Signals assigned together (one block, or the part of one block that
    does not wait for a later signal).

    Attributes
    ----------
    name : str
        What the stage computes (for error messages).
    targets : tuple of Symbol
        The signals it assigns.
    exprs : tuple of Expr
        One expression per target, in the arguments and earlier targets.
    guards : tuple of Guard
        Checked after the stage, in order.
    """

    name: str
    targets: tuple
    exprs: tuple
    guards: tuple = ()

    def __post_init__(self) -> None:
        if len(self.targets) != len(self.exprs):
            raise ValueError(
                f"stage {self.name!r}: {len(self.targets)} targets but {len(self.exprs)} "
                "expressions"
            )


@dataclass(frozen=True)
class Program:
    """Stages and the results a generated function writes to ``out``.

    Attributes
    ----------
    name : str
    time : Symbol
        The time argument ``t``.
    state : tuple of Symbol
        ``x[0] ... x[n-1]``.
    parameters : tuple of Symbol
        ``p[0] ... p[k-1]``.
    stages : tuple of Stage
    results : tuple of Expr
        Written to ``out[0] ...``; usually targets of the stages.
    """

    name: str
    time: sm.Symbol
    state: tuple
    parameters: tuple
    stages: tuple
    results: tuple

    @property
    def guards(self) -> tuple:
        """Every guard, in program order (status ``k`` is ``guards[k - 1]``)."""
        return tuple(g for stage in self.stages for g in stage.guards)


class SquareAsProduct:
    """A code printer's mixin: ``x**2`` as ``(x*x)``, one correctly rounded
    product on every platform. ``pow(x, 2)`` is the C library's, not always
    correctly rounded (glibc's is not on near-ties), and C compilers and
    LLVM (numba) make it the product anyway: printed so, the Python, numba
    and C forms of a program do the same arithmetic to the bit."""

    def _print_Pow(self, expr, **kwargs):
        base, exp = expr.args
        if exp == 2:
            b = self.parenthesize(base, PRECEDENCE["Mul"], strict=True)
            return f"({b}*{b})"
        return super()._print_Pow(expr, **kwargs)


class _Printer(SquareAsProduct, PythonCodePrinter):
    """Python code with every symbol printed by a fixed local name."""

    def __init__(self, names: dict) -> None:
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})
        self.names = names

    def _print_Symbol(self, expr):
        try:
            return self.names[expr]
        except KeyError:
            raise ValueError(
                f"program: the symbol {expr} is neither an argument nor a signal"
            ) from None

    _print_Dummy = _print_Symbol


def _line(printer: _Printer, target: str, expr: sm.Expr) -> str:
    return f"    {target} = {printer.doprint(expr)}"


def program_source(program: Program, *, catch_zero_division: bool = False) -> str:
    """The Python source of ``def <name>(t, x, p, out) -> int`` (module doc).

    Parameters
    ----------
    program : Program
    catch_zero_division : bool
        Wrap the body in ``try``/``except`` (division by zero, overflow,
        domain error) and return the
        stage's code (CPython raises where compiled code, with NumPy's error
        model, gives ``inf``/``nan`` that the guards and the finiteness check
        catch). Numba needs ``False``.

    Returns
    -------
    str
        A module's source: ``import math`` and the function.
    """
    names: dict = {program.time: "t"}
    for i, sym in enumerate(program.state):
        names[sym] = f"x_{i}"
    for i, sym in enumerate(program.parameters):
        names[sym] = f"p_{i}"
    counter = [0]

    def fresh(prefix: str) -> str:
        counter[0] += 1
        return f"{prefix}{counter[0]}"

    body = [f"    x_{i} = x[{i}]" for i in range(len(program.state))]
    body += [f"    p_{i} = p[{i}]" for i in range(len(program.parameters))]
    printer = _Printer(names)
    guard_number = 0
    for j, stage in enumerate(program.stages):
        for target in stage.targets:
            if target in names:
                raise ValueError(f"program: {target} is assigned twice (stage {stage.name!r})")
        if catch_zero_division:
            body.append(f"    stage = {j}")
        temps, reduced = sm.cse(list(stage.exprs), symbols=sm.numbered_symbols("_c"), order="none")
        for temp, expr in temps:
            names[temp] = fresh("c")
            body.append(_line(printer, names[temp], expr))
        for target, expr in zip(stage.targets, reduced):
            names[target] = fresh("s")
            body.append(_line(printer, names[target], expr))
        for guard in stage.guards:
            guard_number += 1
            body.append(f"    if not ({printer.doprint(guard.value)} >= 0.0):")
            if guard.quantity is not None and program.results:
                body.append(f"        out[0] = {printer.doprint(guard.quantity)}")
            body.append(f"        return {guard_number}")
    for i, expr in enumerate(program.results):
        body.append(_line(printer, f"out[{i}]", expr))
    for i in range(len(program.results)):
        body.append(f"    if not math.isfinite(out[{i}]):")
        body.append(f"        return {-1 - i}")
    body.append("    return 0")
    if catch_zero_division:
        inner = ["    stage = 0", "    try:"] + ["    " + line for line in body]
        inner += [
            "    except (ZeroDivisionError, OverflowError, ValueError):",
            f"        return {FIRST_STAGE_CODE} + stage",
        ]
        body = inner
    header = [
        f'"""Generated by symbolic.program from the stages of {program.name!r}; do not edit."""',
        "import math",
        "",
        "",
        f"def {program.name}(t, x, p, out):",
    ]
    return "\n".join(header + body) + "\n"


def source_digest(*parts: str | Sequence[str]) -> str:
    """A short content hash (for cache file names): the same for the same
    parts in every process (no hash randomisation)."""
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, str):
            h.update(part.encode())
        else:
            for item in part:
                h.update(str(item).encode())
        h.update(b"\0")
    return h.hexdigest()[:20]
