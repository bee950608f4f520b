"""A discrete controller as a self-contained C99 library.

:func:`c_library` prints a :class:`~wmr_control.engine.discrete.DiscreteProgram`
(the stages of the connected declarations and the state update) with SymPy's
C99 code printer (:class:`sympy.printing.c.C99CodePrinter`), one common-
subexpression elimination per stage exactly as the Python program
(:func:`symbolic.program.program_source`): the same expressions, the same
temporaries, in the same order, squares as products on both sides, so the
C step equals the Python one bit for bit where the C library and CPython
share the platform's ``libm`` (the tests ask 1e-12 relative at random
inputs, and the same bits in the sampled loop). A math error of CPython
(``x / 0.0``) ends in the Python step as IEEE arithmetic ends it here
(:mod:`wmr_control.engine.ieee`): both return the same code. The rules
between parameters are printed from their one SymPy definition
(:mod:`wmr_control.engine.rules`), which the Python check runs too.

The library (``<prefix>.h`` and ``<prefix>.c``) has no ``malloc``, no global
or static variables, and includes only ``<math.h>``:

- ``<prefix>_params``: every numeric parameter by its key (matrices as 2-D
  arrays), each documented with its unit, meaning and default;
  ``<prefix>_default_params(&p)`` fills the defaults;
- ``<prefix>_state``: the controller's states (adaptive gains, integral
  sliding-mode states, previous samples);
- ``<prefix>_measurements`` and ``<prefix>_reference``: the inputs of one
  sample;
- ``<prefix>_check_params(&p)``: 0, or the code of the first parameter out
  of its range (the rule of its :class:`~wmr_control.core.parameters.Param`
  kind, as ``Param.check``) or of the first broken rule between parameters
  (the declarations' ``validate`` hooks, :func:`param_rules`);
- ``<prefix>_init(&p, &s, &m0)``: checks the parameters (returns their code,
  ``*s`` untouched, when one is refused), then the state at the first sample;
- ``<prefix>_step(&p, &s, &m, &r, torques)``: one sample: the laws, the
  torques, the state update; returns 0 or a guard's code (the state and the
  torques are then left as they were); it does not check the parameters
  again (``init`` did; call ``check_params`` after changing them);
- ``<prefix>_evaluate(...)``: the same without changing anything, every
  output of the laws and the next state (for tests and logging);
- ``<prefix>_status_message(code)``: what a code means (a refused parameter
  by its key and allowed range).

Return codes never overlap: 0 is success, ``1 ..`` the step's guards, ``< 0``
a non-finite output or next state, :data:`PARAM_CODE_BASE` ``+ i`` the
``i``-th field of ``<prefix>_params`` out of its range and
:data:`RULE_CODE_BASE` ``+ j`` the ``j``-th rule between parameters; each has
a macro (``<PREFIX>_BAD_PARAM_<KEY>``, ``<PREFIX>_BAD_RULE_<NAME>``).

:func:`compile_library` builds a shared object with the system compiler
(``$CC`` split with ``shlex``, else ``cc``; ``-std=c99 -O2 -Wall -Wextra
-Werror -pedantic``) and :class:`CController` calls it through ``ctypes``.
To load a generated library, build it with
:func:`wmr_control.engine.c_build.build_c_library` (once per content, in the
trusted cache, verified before every load) and give that path to
:class:`CController`.

No user text reaches the C as code: every name (prefix, states, inputs,
outputs, parameters, guards) must be a C identifier that is no keyword,
``<math.h>`` macro or reserved name (:func:`_ident`, a ValueError naming
it); titles, notes, units, docs and messages are escaped into one-line ASCII
comments (no ``*/``, ``/*`` or trigraph) or string literals.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import re
import shlex
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy as sm
from sympy.printing.c import C99CodePrinter

from symbolic.program import SquareAsProduct

# The range texts of Param.check, so that C's messages say what Python's say.
from wmr_control.core.parameters import _RANGES
from wmr_control.engine.discrete import SAMPLE_TIME_KEY, DiscreteProgram
from wmr_control.engine.rules import ATOL, RTOL, field_symbol, rule_form

__all__ = [
    "CFLAGS",
    "PARAM_CODE_BASE",
    "RULE_CODE_BASE",
    "CController",
    "CParameterError",
    "CompilerError",
    "CompilerNotFound",
    "ParamChecks",
    "ParamRule",
    "c_compiler",
    "c_library",
    "compile_library",
    "compiler_command",
    "param_codes",
    "param_rules",
    "write_c_library",
]

#: The flags the library is checked with (and built with by compile_library).
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")


class CompilerNotFound(RuntimeError):
    """No C compiler on this machine (``$CC``, ``cc``, ``gcc`` or ``clang``), or
    ``$CC`` names a program that is not there (one line, naming it)."""


#: A compiler's line that reports an error (``x.c:1:2: error: ...``, ``ld: fatal error:``).
_ERROR_LINE = re.compile(r"\berror\b\s*:", re.IGNORECASE)


class CompilerError(RuntimeError):
    """The C compiler failed (or timed out). The message is one line: the
    compiler command and the first line of its messages that says ``error``
    (else its first line); :attr:`output` holds all of them."""

    def __init__(self, command: Sequence[str], returncode, output: str, status: str = "") -> None:
        lines = [line.strip() for line in output.splitlines() if line.strip()]
        first = next((line for line in lines if _ERROR_LINE.search(line)), None)
        first = first or (lines[0] if lines else "it printed nothing")
        status = status or f"exit status {returncode}"
        super().__init__(f"C compiler {shlex.join(command)!r} failed ({status}): {first}")
        self.command, self.returncode, self.output = list(command), returncode, output


class _Printer(SquareAsProduct, C99CodePrinter):
    """C99 with every symbol by a fixed C name and the project's functions.

    Numbers print as Python's ``repr`` of the double (round-trip exact);
    ``pi`` as its digits (``M_PI`` is not C99); ``x^(-1/2)`` as
    ``1.0/sqrt(x)``, ``x^(1/3)`` as ``pow`` (Python's forms: no ``cbrt``) and
    ``x^2`` as ``(x*x)`` (:class:`symbolic.program.SquareAsProduct`).
    """

    def __init__(self, names: Mapping) -> None:
        super().__init__({"strict": True})
        self.names = names

    def _print_Symbol(self, expr):
        try:
            return self.names[expr]
        except KeyError:
            raise ValueError(
                f"C code: the symbol {expr} is neither an argument nor a signal"
            ) from None

    _print_Dummy = _print_Symbol

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Pi(self, expr):
        return repr(float(sm.pi))

    def _print_Exp1(self, expr):
        return repr(float(sm.E))

    def _print_Pow(self, expr):
        base, exp = expr.args
        if exp == -sm.S.Half:
            return f"(1.0/sqrt({self._print(base)}))"
        if exp == sm.Rational(1, 3):
            return f"pow({self._print(base)}, 1.0/3.0)"
        return super()._print_Pow(expr)

    def _print_Piecewise(self, expr):
        if expr.args[-1].cond != sm.true:
            raise ValueError(f"C code: Piecewise {expr} has no otherwise branch")
        text = self._print(expr.args[-1].expr)
        for value, cond in reversed(expr.args[:-1]):
            text = f"(({self._print(cond)}) ? ({self._print(value)}) : ({text}))"
        return text

    def _print_Max(self, expr):
        return self._python_extremum(expr, ">")

    def _print_Min(self, expr):
        return self._python_extremum(expr, "<")

    def _python_extremum(self, expr, op: str) -> str:
        """Python's ``max``/``min`` (the first argument unless a later one is
        strictly beyond it), not ``fmax``/``fmin``, which skip a NaN: the
        same value as the Python form for NaN and for signed zeros."""
        text = self._print(expr.args[0])
        for arg in expr.args[1:]:
            value = self._print(arg)
            text = f"(({value}) {op} ({text}) ? ({value}) : ({text}))"
        return text

    # symbolic.functions: the same templates as their Python forms.
    def _print_Sat(self, expr):
        z = self._print(expr.args[0])
        return f"fmin(1.0, fmax(-1.0, {z}))"

    def _print_SatSlope(self, expr):
        z = self._print(expr.args[0])
        return f"((fabs({z}) < 1.0) ? 1.0 : 0.0)"

    def _print_SmoothSat(self, expr):
        z = self._print(expr.args[0])
        return f"((fabs({z}) < 1.0) ? (0.5*({z})*(3.0 - ({z})*({z}))) : (({z}) > 0 ? 1.0 : -1.0))"

    def _print_SmoothSatSlope(self, expr):
        z = self._print(expr.args[0])
        return f"((fabs({z}) < 1.0) ? (1.5*(1.0 - ({z})*({z}))) : 0.0)"

    def _print_sign(self, expr):
        z = self._print(expr.args[0])
        return f"(({z}) == 0 ? 0.0 : copysign(1.0, {z}))"


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: C99's keywords (6.4.1): never a name in generated C.
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split()
)
#: Object-like macros of ``<math.h>`` (C99 7.12): a field of that name would
#: be replaced by the preprocessor.
MATH_MACROS = frozenset(
    "HUGE_VAL HUGE_VALF HUGE_VALL INFINITY NAN FP_INFINITE FP_NAN FP_NORMAL FP_SUBNORMAL "
    "FP_ZERO FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0 FP_ILOGBNAN MATH_ERRNO "
    "MATH_ERREXCEPT math_errhandling".split()
)


def _ident(name, what: str) -> str:
    """``name`` when it may be a C name: ``[A-Za-z_][A-Za-z0-9_]*``, not a C99
    keyword, not a macro of ``<math.h>``, not reserved to the implementation
    (``__x``, ``_X``, C99 7.1.3); else ValueError naming it. Every name of a
    generated library that comes from a user (robot, block, signal, state,
    parameter, prefix) passes here before it is printed as code."""
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise ValueError(
            f"{what} {name!r} is not a C identifier (letters, digits and _, not starting "
            "with a digit)"
        )
    if name in C_KEYWORDS or name in MATH_MACROS:
        raise ValueError(f"{what} {name!r} is a C keyword or a macro of <math.h>")
    if name.startswith("__") or re.match(r"_[A-Z]", name):
        raise ValueError(f"{what} {name!r} is reserved in C (starts with __ or _ and a capital)")
    return name


def _escape_char(ch: str) -> str:
    return f"<U+{ord(ch):04X}>"


def _plain(text) -> str:
    """``text`` as printable ASCII on one line: white space (newlines, tabs)
    as one space, every other character outside ``' '..'~'`` and the
    backslash as ``<U+XXXX>``."""
    text = re.sub(r"\s+", " ", str(text))
    return "".join(ch if " " <= ch <= "~" and ch != "\\" else _escape_char(ch) for ch in text)


def _c_string(text: str) -> str:
    """A C string literal of ``text`` (``{...}`` placeholders as ``?``): one
    line, printable ASCII, ``\\`` and ``"`` escaped, the second ``?`` of ``??`` as
    ``\\?`` (no trigraph can form), other characters as octal escapes of UTF-8."""
    text = re.sub(r"\{[^}]*\}", "?", str(text))
    text = re.sub(r"\s+", " ", text)
    out = []
    for k, ch in enumerate(text):
        if ch in '\\"' or (ch == "?" and k and text[k - 1] == "?"):
            out.append("\\" + ch)
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.extend(f"\\{b:03o}" for b in ch.encode("utf-8"))
    return '"' + "".join(out) + '"'


def _comment(text) -> str:
    """``text`` safe inside a C comment ``/* ... */``: one line of printable
    ASCII (:func:`_plain`), no ``*/`` or ``/*`` (split by a space), no
    trigraph (``??x`` as ``? ?x``)."""
    text = _plain(text)
    while "*/" in text or "/*" in text or "??" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
    return text


def _wrap(text: str, indent: str, width: int = 96) -> list[str]:
    words, lines, line = text.split(), [], ""
    for w in words:
        if line and len(indent) + len(line) + 1 + len(w) > width:
            lines.append(indent + line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    if line:
        lines.append(indent + line)
    return lines


def _number(value) -> str:
    return repr(float(value))


# -- the parameters' checks ----------------------------------------------------------------

#: Code of a parameter out of its range: ``PARAM_CODE_BASE + i``, ``i`` the
#: parameter's position among the fields of ``<prefix>_params``.
PARAM_CODE_BASE = 1000
#: Code of a broken rule between parameters: ``RULE_CODE_BASE + j``, ``j`` the
#: rule's position in :attr:`ParamChecks.rules`.
RULE_CODE_BASE = 2000

#: The C test of each scalar :class:`~wmr_control.core.parameters.Param` kind,
#: in ``{v}`` (the field): true exactly when ``Param.check`` accepts the value
#: (every test is false for NaN). ``matrix``: every entry finite; ``choice``
#: options are no field (they chose the generated code).
_KIND_TESTS = {
    "positive": "isfinite({v}) && {v} > 0.0",
    "nonnegative": "isfinite({v}) && {v} >= 0.0",
    "real": "isfinite({v})",
    "fraction": "{v} >= 0.0 && {v} < 1.0",
    "scale": "isfinite({v}) && {v} > 0.0",
    "odd": "isfinite({v}) && {v} >= 1.0 && floor({v}) == {v} && fmod({v}, 2.0) == 1.0",
}


class CParameterError(ValueError):
    """The C library refused its parameters (``<prefix>_check_params`` or
    ``<prefix>_init`` returned ``code``); the message names the parameter (or
    rule) and the allowed range."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class ParamRule:
    """A condition between parameters, tested by ``<prefix>_check_params``
    after every parameter's own range.

    Attributes
    ----------
    name : str
        A C identifier; the macro is ``<PREFIX>_BAD_RULE_<NAME>`` (upper case).
    message : str
        What ``<prefix>_status_message`` says when it fails.
    ok : str
        A C expression in ``p->...`` and ``lines``' locals, true when the rule
        holds (false when a value in it is NaN).
    lines : tuple of str
        C declarations computed before ``ok`` (in a block of their own).
    """

    name: str
    message: str
    ok: str
    lines: tuple = ()


@dataclass(frozen=True)
class ParamChecks:
    """The rules between parameters a C library tests (:func:`param_rules`)
    and, in words, what its declarations' checks hold that C cannot."""

    rules: tuple = ()
    unchecked: tuple = ()


def _param_shapes(dp: DiscreteProgram) -> dict:
    """``{key: None | (rows, cols)}``: the fields of ``<prefix>_params``, in order."""
    shapes: dict = {}
    for key, entry in dp.slots:
        if entry is None:
            shapes.setdefault(key, None)
        else:
            shape = shapes.get(key) or (0, 0)
            shapes[key] = (max(shape[0], entry[0] + 1), max(shape[1], entry[1] + 1))
    return shapes


def param_codes(dp: DiscreteProgram) -> dict[str, int]:
    """``{key: code}``: what ``<prefix>_check_params`` returns when that
    parameter is out of its range (:data:`PARAM_CODE_BASE` + its field's
    position)."""
    return {key: PARAM_CODE_BASE + i for i, key in enumerate(_param_shapes(dp))}


def _macro(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").upper()


def _field(key: str, entry=None) -> str:
    return f"p->{key}" if entry is None else f"p->{key}[{entry[0]}][{entry[1]}]"


def _kind_check(key: str, param, shape) -> tuple[str, str]:
    """``(C test, message)`` of one field: the rule of ``param.kind``."""
    if param.kind == "matrix":
        rows, cols = shape
        test = " && ".join(
            f"isfinite({_field(key, (i, j))})" for i in range(rows) for j in range(cols)
        )
        return test, f"{key} must be a {rows}x{cols} matrix of finite numbers ({param.unit})"
    if param.kind not in _KIND_TESTS:
        raise ValueError(f"C code: parameter {key} has kind {param.kind!r}, which has no C test")
    if shape is not None:
        raise ValueError(f"C code: parameter {key} of kind {param.kind!r} is not a scalar")
    test = _KIND_TESTS[param.kind].format(v=_field(key))
    if param.kind == "odd":
        return test, f"{key} must be an odd positive integer"
    if param.kind == "real":
        return test, f"{key} must be finite ({param.unit})"
    return test, f"{key} must be finite and {_RANGES[param.kind][0]} ({param.unit})"


def _param_symbol(dp: DiscreteProgram, key: str):
    for pset in dp.param_sets():
        if key in pset.keys():
            return pset.symbol(key)
    raise KeyError(key)


def param_rules(dp: DiscreteProgram) -> ParamChecks:
    """The rules between parameters of ``dp``'s declarations as C: each
    declaration's :class:`~wmr_control.engine.declaration.Constraint` data
    (what its Python ``validate`` checks), in order. A constraint C cannot
    test here (a parameter that is not a field, a matrix beyond 2 x 2) and a
    ``validate`` hook without constraints give a line of
    :attr:`ParamChecks.unchecked` (the library's header lists them)."""
    rules: list = []
    unchecked: list = []
    shapes = _param_shapes(dp)
    names = {sym: _field(key, entry) for (key, entry), sym in zip(dp.slots, dp.program.parameters)}
    printer = _Printer(names)
    for bname, spec, choices in dp.blocks:
        decl = spec.declaration(choices)
        hook = decl.validate
        if hook is not None and not decl.constraints:
            where = f"{getattr(hook, '__module__', '?')}.{getattr(hook, '__qualname__', hook)}"
            unchecked.append(
                f"block {bname}: its own check ({where}) has no C form (no constraints "
                "declared); validate its parameters in Python (the Python block refuses what "
                "it refuses)"
            )
        for constraint in decl.constraints:
            rule, missed = _constraint_rule(constraint, shapes, printer)
            if rule is not None:
                rules.append(rule)
            else:
                unchecked.append(f"block {bname}: {constraint.message}: {missed}")
    seen: set = set()
    for rule in rules:
        _ident(rule.name, "rule")
        if rule.name in seen:
            raise ValueError(f"two parameter rules are named {rule.name!r}")
        seen.add(rule.name)
    return ParamChecks(tuple(rules), tuple(unchecked))


def _constraint_rule(c, shapes: dict, printer) -> tuple[ParamRule | None, str]:
    """The C test of one constraint, printed from its one definition
    (:func:`wmr_control.engine.rules.rule_form`, the form the Python check
    runs), or ``(None, why not)``."""
    form = rule_form(c, shapes)
    if isinstance(form, str):
        return None, form
    for key, entry in form.fields:
        printer.names[field_symbol(key, entry)] = _field(key, entry)
    fresh = _namer()
    needed = _needed([form.ok], form.lines)  # the reported value is Python's only
    lines = []
    for target, expr in form.lines:
        lines += _stage_lines((target,), (expr,), printer, fresh, needed, lambda t, _: t.name)
    if c.kind == "symmetric":
        message = f"{c.keys[0]} {c.message} (to {RTOL:g} relative, {ATOL:g} absolute)"
    elif c.kind == "ratio":
        message = f"{c.subject}: {c.message}"
    elif c.kind == "min_eigenvalue":
        message = f"{c.keys[0]} {c.message}"
    else:
        message = c.message
    ok = printer.doprint(form.ok) if form.ok is not sm.true else "1"
    return ParamRule(c.name, message, ok, tuple(line.strip() for line in lines)), ""


def _stage_lines(targets, exprs, printer, fresh, needed=None, name=None) -> list[str]:
    """``const double`` lines of one stage: the common subexpressions of the
    whole stage as :func:`symbolic.program.program_source` eliminates them
    (the same temporaries in the same order), then the targets in
    ``needed`` (all by default) and the temporaries they use. ``name(target,
    kind)`` names a target (default: a fresh ``v<k>``)."""
    temps, reduced = sm.cse(list(exprs), symbols=sm.numbered_symbols("_c"), order="none")
    pairs = [(t, e) for t, e in zip(targets, reduced) if needed is None or t in needed]
    used = _needed([e for _, e in pairs], temps)
    out = []
    for temp, expr in temps:
        if temp in used:
            printer.names[temp] = fresh("c")
            out.append(f"    const double {printer.names[temp]} = {printer.doprint(expr)};")
    for target, expr in pairs:
        printer.names[target] = name(target, "v") if name else fresh("v")
        out.append(f"    const double {printer.names[target]} = {printer.doprint(expr)};")
    return out


def c_library(
    dp: DiscreteProgram,
    *,
    prefix: str,
    measurements: Sequence[str],
    reference: Sequence[str],
    torques: Sequence[str] = ("tau_R_cmd", "tau_L_cmd"),
    defaults: Mapping | None = None,
    init: Mapping[str, tuple] | None = None,
    units: Mapping[str, str] | None = None,
    title: str = "",
    notes: Sequence[str] = (),
    checks: ParamChecks | None = None,
) -> tuple[str, str]:
    """The header and the source of the C library of ``dp`` (module doc).

    Parameters
    ----------
    dp : DiscreteProgram
    prefix : str
        Names of the files, types and functions (``"wmr_oasmc"``).
    measurements, reference : sequence of str
        ``dp.input_labels`` split into the two input structs (every input in
        exactly one). Either may be empty: C99 has no empty struct, so that
        struct is not declared and no function takes its pointer (``_init(&p,
        &s)`` without measurements, ``_step(&p, &s, &m, torques)`` without a
        reference).
    torques : pair of str
        The outputs ``step`` writes to ``torques_out[0]`` and ``[1]``.
    defaults : dict, optional
        Values by full key (``dp.defaults()`` by default): the documented
        defaults and ``<prefix>_default_params``.
    init : dict, optional
        ``{state label: ("param", key) | ("input", name) | ("value", x) |
        ("expr", e)}``: how ``<prefix>_init`` sets each state (unlisted states
        start at 0): a scalar parameter, a measurement, a number, or a SymPy
        expression ``e`` whose free symbols are among ``dp.program.parameters``
        and the external inputs' symbols (``dp.program.state`` after the
        states), printed with the library's printer (inputs read from ``*m``
        and ``*r``). When an expression reads a reference input, ``_init``
        takes ``r`` too (``_init(&p, &s, &m, &r)``) and the library has
        ``int <prefix>_init_reads_reference(void)`` (returns 1), which
        :class:`CController` looks for.
    units : dict, optional
        Units of measurements, reference signals and states (for comments).
    title : str
        One line for the header comment.
    notes : sequence of str
        More paragraphs for the header comment.
    checks : ParamChecks, optional
        The rules between parameters ``<prefix>_check_params`` tests after
        every parameter's range (:func:`param_rules` of ``dp`` by default).

    Returns
    -------
    (str, str)
        The header and the source.
    """
    prefix = _ident(prefix, "prefix")
    up = prefix.upper()
    defaults = dict(dp.defaults() if defaults is None else defaults)
    init = dict(init or {})
    units = dict(units or {})
    measurements, reference = list(measurements), list(reference)
    both = set(measurements) & set(reference)
    if both:
        raise ValueError(f"inputs {sorted(both)} are both measurements and reference")
    missing = [i for i in dp.input_labels if i not in measurements and i not in reference]
    extra = [i for i in (*measurements, *reference) if i not in dp.input_labels]
    if missing or extra:
        raise ValueError(
            f"measurements + reference must be the inputs {dp.input_labels}: missing {missing}, "
            f"not inputs {extra}"
        )
    for label in dp.output_labels:
        _ident(label, "output")
    for t in torques:
        if t not in dp.output_labels:
            raise ValueError(f"torques: {t!r} is not an output of {dp.output_labels}")
    program = dp.program
    n_states, n_out = len(dp.state_labels), len(dp.output_labels)

    # -- names of every argument ----------------------------------------------
    names: dict = {}
    for label, sym in zip(dp.state_labels, program.state[:n_states]):
        names[sym] = f"s->{_ident(label, 'state')}"
    for label, sym in zip(dp.input_labels, program.state[n_states:]):
        struct = "m" if label in measurements else "r"
        names[sym] = f"{struct}->{_ident(label, 'input')}"
    for (key, entry), sym in zip(dp.slots, program.parameters):
        names[sym] = _field(_ident(key, "parameter"), entry)
    shapes = _param_shapes(dp)
    printer = _Printer(names)
    init_c = _init_lines(dp, init, names, printer, shapes, measurements)
    init_reads_reference = any(init_c[label][1] for label in dp.state_labels)
    has_m, has_r = bool(measurements), bool(reference)
    init_r = init_reads_reference and has_r
    checks = param_rules(dp) if checks is None else checks
    codes = param_codes(dp)
    kind_checks = {key: _kind_check(key, dp.param(key), shape) for key, shape in shapes.items()}
    rule_codes = {rule.name: RULE_CODE_BASE + j for j, rule in enumerate(checks.rules)}
    if len(codes) >= RULE_CODE_BASE - PARAM_CODE_BASE:
        raise ValueError(
            f"C code: {len(codes)} parameters do not fit the codes from {PARAM_CODE_BASE}"
        )

    # -- which stage targets are read later (the rest is not computed) ----------
    read = [*program.results]
    for guard in program.guards:
        read += [sm.S.Zero + e for e in (guard.value, guard.quantity) if e is not None]
    needed = _needed(read, [line for st in program.stages for line in zip(st.targets, st.exprs)])

    # -- the body of evaluate --------------------------------------------------
    fresh = _namer()
    body: list[str] = []
    guard_number = 0
    guard_info = []
    for stage in program.stages:
        body.append(f"    /* {_comment(stage.name)} */")
        body += _stage_lines(stage.targets, stage.exprs, printer, fresh, needed)
        for guard in stage.guards:
            guard_number += 1
            guard_info.append(guard)
            body.append(f"    if (!({printer.doprint(sm.S.Zero + guard.value)} >= 0.0)) {{")
            quantity = getattr(guard, "quantity", None)
            if quantity is not None:
                body.append(f"        out[0] = {printer.doprint(sm.S.Zero + quantity)};")
            body.append(f"        return {guard_number};")
            body.append("    }")
    if guard_number >= PARAM_CODE_BASE:
        raise ValueError(f"C code: {guard_number} guards do not fit below {PARAM_CODE_BASE}")
    body.append("    /* results: the outputs, then the next state */")
    for i, expr in enumerate(program.results[:n_out]):
        body.append(f"    out[{i}] = {printer.doprint(expr)};")
    for label, expr in zip(dp.state_labels, program.results[n_out:]):
        body.append(f"    next->{label} = {printer.doprint(expr)};")
    for i in range(n_out):
        body.append(f"    if (!isfinite(out[{i}])) return {-1 - i};")
    for j, label in enumerate(dp.state_labels):
        body.append(f"    if (!isfinite(next->{label})) return {-1 - n_out - j};")
    body.append("    return 0;")

    # -- header ------------------------------------------------------------------
    h: list[str] = _header_start(
        prefix,
        title,
        notes,
        up,
        [
            " * Generated by wmr-control (wmr_control.engine.ccode) from the SymPy",
            " * expressions of the laws; do not edit. C99, only <math.h>, no malloc,",
            " * no global or static variables: every call works on the structs it is given.",
        ],
    )
    h += [
        f"#define {up}_N_STATES {n_states}",
        f"#define {up}_N_OUTPUTS {n_out}",
        "",
        "/* Return codes of _step and _evaluate. */",
        f"#define {up}_OK 0",
    ]
    for k, guard in enumerate(guard_info, start=1):
        macro = f"{up}_GUARD_{re.sub(r'[^A-Za-z0-9]+', '_', guard.signal).strip('_').upper()}"
        h.append(f"#define {macro} {k} /* {_comment(re.sub(r'{[^}]*}', '?', guard.message))} */")
    h += [
        f"/* A code < 0: output -1-code (or, from {up}_N_OUTPUTS on, next state",
        f"   -1-code-{up}_N_OUTPUTS) is not finite. */",
        "",
        *_check_codes_doc(up, codes, kind_checks, checks, rule_codes),
        "",
        "/* Indices of the outputs of _evaluate. */",
    ]
    for i, label in enumerate(dp.output_labels):
        h.append(f"#define {up}_OUT_{label.upper()} {i}")
    h += [
        "",
        "/* Parameters: ",
        " * defaults from _default_params; SI units. */",
        "typedef struct {",
    ]
    for key, shape in shapes.items():
        param = dp.param(key)
        value = defaults[key]
        if shape is None:
            h.append(f"    double {key};")
            shown = _number(value)
        else:
            h.append(f"    double {key}[{shape[0]}][{shape[1]}];")
            shown = np.asarray(value, dtype=float).tolist()
        h += _wrap(f"/* {_comment(f'{param.unit}: {param.doc}; default {shown}')} */", "        ")
    h += ["}" + f" {prefix}_params;", ""]
    h += ["/* The controller's state (set by _init, advanced by _step). */", "typedef struct {"]
    for label in dp.state_labels:
        h.append(f"    double {label};")
        how = init.get(label, ("value", 0.0))
        start = {
            "param": lambda v: f"starts at p->{v}",
            "input": lambda v: f"starts at the measured {v}",
            "value": lambda v: f"starts at {_number(v)}",
            "expr": lambda v, label=label: f"starts at {init_c[label][0]}",
        }[how[0]](how[1])
        what = units.get(label, "")
        h += _wrap(f"/* {_comment(f'{what}; {start}')} */", "        ")
    h += ["}" + f" {prefix}_state;", ""]
    for struct, fields, what in (
        ("measurements", measurements, "What the robot measures at each sample."),
        ("reference", reference, "The reference at the sample time."),
    ):
        if not fields:
            h += [
                f"/* No {struct}: C99 has no empty struct, so there is no {prefix}_{struct}",
                f"   type and no function takes a {struct} argument. */",
                "",
            ]
            continue
        h += [f"/* {what} */", "typedef struct {"]
        for name in fields:
            h.append(
                f"    double {name};" + (f" /* {_comment(units[name])} */" if name in units else "")
            )
        h += ["}" + f" {prefix}_{struct};", ""]
    m_arg = f"const {prefix}_measurements *m" if has_m else ""
    r_arg = f"const {prefix}_reference *r" if has_r else ""
    inputs_arg = ", ".join(a for a in (m_arg, r_arg) if a)
    sig_eval = (
        f"int {prefix}_evaluate(const {prefix}_params *p, const {prefix}_state *s,\n"
        + (f"    {inputs_arg},\n" if inputs_arg else "")
        + f"    double out[{up}_N_OUTPUTS], {prefix}_state *next)"
    )
    if has_m and has_r:  # the paper's controllers: their text as it always was
        sig_step = (
            f"int {prefix}_step(const {prefix}_params *p, {prefix}_state *s,\n"
            f"    {inputs_arg}, double torques_out[2])"
        )
    else:
        sig_step = (
            f"int {prefix}_step(const {prefix}_params *p, {prefix}_state *s,\n"
            f"    {inputs_arg + ', ' if inputs_arg else ''}double torques_out[2])"
        )
    init_args = ", ".join(a for a in (m_arg, r_arg if init_r else "") if a)
    sig_init = f"int {prefix}_init(const {prefix}_params *p, {prefix}_state *s"
    sig_init += f",\n    {init_args})" if init_args else ")"
    call_inputs = "".join(f"{v}, " for v, ok in (("m", has_m), ("r", has_r)) if ok)
    sig_check = f"int {prefix}_check_params(const {prefix}_params *p)"
    h += [
        "/* The default parameters (the values documented above). */",
        f"void {prefix}_default_params({prefix}_params *p);",
        "",
        f"/* 0 ({up}_OK) when every field of *p is in its range and every rule between",
        f"   them holds; else the first failure's {up}_BAD_PARAM_* or {up}_BAD_RULE_* code",
        "   (fields in struct order, then the rules). Reads *p only. */",
        sig_check + ";",
        "",
        "/* The state at the first sample, from the first measurements. Calls",
        f"   {prefix}_check_params first: returns its code and leaves *s untouched when",
        "   a parameter is refused; else sets *s and returns 0. */",
        sig_init + ";",
        "",
        f"/* One sample: torques_out[0] = {torques[0]}, torques_out[1] = {torques[1]} (N m),",
        "   then *s becomes the next sample's state. Returns 0, or a guard's or a",
        "   non-finite code above (nothing is written then: the caller keeps or zeroes",
        "   its torques). It does not check *p again (that costs more than a guard,",
        f"   and _init did): after changing a field of *p, call {prefix}_check_params",
        "   and step only when it returns 0. */",
        sig_step + ";",
        "",
        "/* One sample without side effects: every output and the next state. */",
        sig_eval + ";",
        "",
        "/* What a return code means (a string literal). */",
        f"const char *{prefix}_status_message(int code);",
        "",
        *(
            [
                "/* 1: _init reads the reference (its initial states need it). */",
                f"int {prefix}_init_reads_reference(void);",
                "",
            ]
            if init_r
            else []
        ),
        f"#endif /* {up}_H */",
        "",
    ]

    # -- source ------------------------------------------------------------------
    c: list[str] = [
        f"/* {prefix}.c: generated by wmr-control from the SymPy expressions; do not edit. */",
        f'#include "{prefix}.h"',
        "",
        f"void {prefix}_default_params({prefix}_params *p)",
        "{",
    ]
    for key, shape in shapes.items():
        value = defaults[key]
        if shape is None:
            c.append(f"    p->{key} = {_number(value)};")
        else:
            arr = np.asarray(value, dtype=float)
            for i in range(shape[0]):
                for j in range(shape[1]):
                    c.append(f"    p->{key}[{i}][{j}] = {_number(arr[i, j])};")
    c += ["}", "", sig_check, "{"]
    for key, (test, _) in kind_checks.items():
        c += _test_lines(test, _code_macro(up, key), "    ")
    for rule in checks.rules:
        c.append("    {")
        c += _wrap(f"/* {_comment(rule.message)} */", "        ")
        c += [f"        {line}" for line in rule.lines]
        c += _test_lines(rule.ok, _rule_macro(up, rule.name), "        ")
        c.append("    }")
    c += ["    return 0;", "}", "", sig_init, "{"]
    c += [
        f"    const int status = {prefix}_check_params(p);",
        *(["    (void)m;"] if has_m else []),
        *(["    (void)r;"] if init_r else []),
        "    if (status != 0) return status;",
    ]
    for label in dp.state_labels:
        c.append(f"    s->{label} = {init_c[label][0]};")
    c += [
        "    return 0;",
        "}",
        "",
        sig_eval,
        "{",
        "    (void)p;",
        "    (void)s;",
        *(["    (void)m;"] if has_m else []),
        *(["    (void)r;"] if has_r else []),
    ]
    c += body
    idx = [dp.output_labels.index(t) for t in torques]
    c += [
        "}",
        "",
        sig_step,
        "{",
        f"    double out[{up}_N_OUTPUTS];",
        f"    {prefix}_state next;",
        f"    const int status = {prefix}_evaluate(p, s, {call_inputs}out, &next);",
        "    if (status != 0) return status;",
        "    *s = next;",
        f"    torques_out[0] = out[{idx[0]}];",
        f"    torques_out[1] = out[{idx[1]}];",
        "    return 0;",
        "}",
        "",
        f"const char *{prefix}_status_message(int code)",
        "{",
        "    switch (code) {",
        '    case 0: return "ok";',
    ]
    for k, guard in enumerate(guard_info, start=1):
        c.append(f"    case {k}: return {_c_string(guard.message)};")
    for key, (_, message) in kind_checks.items():
        c.append(f"    case {_code_macro(up, key)}: return {_c_string(message)};")
    for rule in checks.rules:
        c.append(f"    case {_rule_macro(up, rule.name)}: return {_c_string(rule.message)};")
    c += [
        "    default: break;",
        "    }",
        f'    if (code < 0 && code >= -{n_out}) return "an output is not finite";',
        f'    if (code < -{n_out}) return "a next state is not finite";',
        '    return "unknown code";',
        "}",
        "",
    ]
    if init_r:
        c += [f"int {prefix}_init_reads_reference(void)", "{", "    return 1;", "}", ""]
    return "\n".join(h), "\n".join(c)


def _init_lines(dp: DiscreteProgram, init: Mapping, names: Mapping, printer, shapes, measurements):
    """``{state label: (C expression, reads the reference)}``: the initial
    value ``<prefix>_init`` gives each state (``init`` of :func:`c_library`)."""
    unknown = [label for label in init if label not in dp.state_labels]
    if unknown:
        raise ValueError(f"init: {unknown} are not states of {dp.state_labels}")
    n_states = len(dp.state_labels)
    inputs = set(dp.program.state[n_states:])
    allowed = inputs | set(dp.program.parameters)
    out = {}
    for label in dp.state_labels:
        how = init.get(label, ("value", 0.0))
        if not (isinstance(how, tuple) and len(how) == 2):
            raise ValueError(f"init: {label!r}: {how!r} is not a pair (kind, what)")
        kind, what = how
        if kind == "param":
            if what not in shapes or shapes[what] is not None:
                raise ValueError(f"init: {label!r} starts at {what!r}, not a scalar parameter")
            out[label] = (f"p->{what}", False)
        elif kind == "input":
            if what not in measurements:
                raise ValueError(f"init: {label!r} starts at {what!r}, not a measurement")
            out[label] = (f"m->{what}", False)
        elif kind == "value":
            out[label] = (_number(what), False)
        elif kind == "expr":
            if not isinstance(what, sm.Basic):
                raise ValueError(
                    f"init: {label!r}: ('expr', e) needs a SymPy expression, not {what!r}"
                )
            expr = sm.S.Zero + what
            stray = sorted(str(x) for x in expr.free_symbols - allowed)
            if stray:
                raise ValueError(
                    f"init: {label!r} starts at {expr}, which reads {stray}: only the "
                    "parameters and the external inputs are known at the first sample"
                )
            reads_r = any(names[x].startswith("r->") for x in expr.free_symbols if x in inputs)
            out[label] = (printer.doprint(expr), reads_r)
        else:
            raise ValueError(f"init: {label!r}: unknown kind {kind!r}")
    return out


def _test_lines(test: str, code: str, indent: str, width: int = 96) -> list[str]:
    """``if (!(test)) return code;``: on one line, else the return on the
    next, the ``&&`` terms one a line when the test alone is too long."""
    line = f"{indent}if (!({test})) return {code};"
    if len(line) <= width:
        return [line]
    ret = f"{indent}    return {code};"
    if len(f"{indent}if (!({test}))") <= width:
        return [f"{indent}if (!({test}))", ret]
    terms = test.split(" && ")
    out = [f"{indent}if (!({terms[0]}"]
    out += [f"{indent}      && {t}" for t in terms[1:]]
    out[-1] += "))"
    return [*out, ret]


def _code_macro(up: str, key: str) -> str:
    return f"{up}_BAD_PARAM_{_macro(key)}"


def _rule_macro(up: str, name: str) -> str:
    return f"{up}_BAD_RULE_{_macro(name)}"


def _check_codes_doc(up: str, codes, kind_checks, checks: ParamChecks, rule_codes) -> list[str]:
    """The header's macros of the codes of _check_params (and _init), with
    what each means and what C does not check."""
    macros = [_code_macro(up, k) for k in codes] + [_rule_macro(up, r) for r in rule_codes]
    clash = sorted({m for m in macros if macros.count(m) > 1})
    if clash:
        raise ValueError(f"C code: parameters or rules share the macro names {clash}")
    h = [
        "/* Return codes of _check_params and _init: a parameter out of its range is",
        f"   {up}_PARAM_CODE_BASE + its field's position in the params struct (its",
        f"   {up}_BAD_PARAM_<KEY> macro below; the range is that of the parameter's",
        "   declared kind, the rule the Python side applies), a broken rule between",
        f"   parameters {up}_RULE_CODE_BASE + its position ({up}_BAD_RULE_<NAME>). One",
        "   base per class, away from the guards (1 ..) and the non-finite codes (< 0),",
        "   so that a code's class is a range test, code - base indexes the struct's",
        "   fields (or the rules) in order, and adding a guard shifts no parameter code;",
        "   the macros name each code. */",
        f"#define {up}_PARAM_CODE_BASE {PARAM_CODE_BASE}",
        f"#define {up}_N_PARAMS {len(codes)}",
    ]
    for key, code in codes.items():
        h.append(f"#define {_code_macro(up, key)} {code} /* {_comment(kind_checks[key][1])} */")
    h += [
        f"#define {up}_RULE_CODE_BASE {RULE_CODE_BASE}",
        f"#define {up}_N_RULES {len(rule_codes)}",
    ]
    for rule in checks.rules:
        h.append(f"#define {_rule_macro(up, rule.name)} {rule_codes[rule.name]}")
        h += _wrap(f"/* {_comment(rule.message)} */", "        ")
    unchecked = [
        *checks.unchecked,
        "the options (kinds 'choice') are not fields: they chose the generated code",
        f"p->{SAMPLE_TIME_KEY} must be the period at which step is called; C cannot know it",
    ]
    h.append("/* Not checked by _check_params:")
    for line in unchecked:
        h += _wrap(f"- {_comment(line)};", "   ")
    h[-1] = h[-1][:-1] + ". */"
    return h


def _needed(read, lines) -> set:
    """The symbols the expressions ``read`` use, directly or through
    ``lines`` (``(target, expr)`` in the order they are computed)."""
    needed: set = set()
    for e in read:
        needed |= e.free_symbols
    for target, expr in reversed(lines):
        if target in needed:
            needed |= expr.free_symbols
    return needed


def _namer():
    """``fresh(kind)``: ``kind`` and the next number of one counter
    (``c1``, ``v2``, ``c3`` …), the local names of a generated function."""
    numbers = itertools.count(1)
    return lambda kind: f"{kind}{next(numbers)}"


def _header_start(prefix: str, title: str, notes, up: str, generated: list[str]) -> list[str]:
    """The opening of a generated header: the comment (title, notes, how it
    was generated), the include guard and ``<math.h>``."""
    h = [f"/* {prefix}.h: {_comment(title)}", " *"]
    for para in notes:
        h += [" * " + line.strip() for line in _wrap(_comment(para), "")] + [" *"]
    return h + [
        *generated,
        " */",
        f"#ifndef {up}_H",
        f"#define {up}_H",
        "",
        "#include <math.h>",
        "",
    ]


def write_c_library(
    folder: str | os.PathLike, prefix: str, header: str, source: str
) -> tuple[Path, Path]:
    """Write ``<prefix>.h`` and ``<prefix>.c`` into ``folder`` as a pair.

    Both are written (and ``fsync``-ed) into a private staging folder inside
    ``folder`` first, then renamed into place, the header first; should the
    source's rename fail, the previous header is put back (a hard link kept
    in the stage). A failure leaves the previous pair (or none) and no
    staging folder, never a new header beside an old or missing source."""
    from wmr_control.core.atomic import _fsync_dir

    prefix = _ident(prefix, "prefix")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{prefix}.stage-", dir=folder))
    names = (f"{prefix}.h", f"{prefix}.c")
    try:
        for name, text in zip(names, (header, source)):
            _write_synced(stage / name, text)
        backups = {}
        for name in names:
            backup = stage / f"previous-{name}"
            try:
                os.link(folder / name, backup, follow_symlinks=False)
            except FileNotFoundError:
                continue
            except OSError:  # no hard links here: a copy
                shutil.copy2(folder / name, backup, follow_symlinks=False)
            backups[name] = backup
        done: list[str] = []
        try:
            for name in names:
                os.replace(stage / name, folder / name)
                done.append(name)
        except BaseException:
            for name in done:  # undo: the previous file, or none
                with contextlib.suppress(OSError):
                    if name in backups:
                        os.replace(backups[name], folder / name)
                    else:
                        os.unlink(folder / name)
            raise
        _fsync_dir(folder)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return folder / names[0], folder / names[1]


def _write_synced(path: Path, text: str) -> None:
    """Write ``text`` to a new file ``path`` (mode 0o644 less the umask) and ``fsync`` it."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(text.encode())
        fh.flush()
        os.fsync(fh.fileno())


def compiler_command() -> list[str]:
    """The C compiler as a command: ``$CC`` split as a shell would
    (``shlex.split``: ``CC='gcc -m32'`` gives ``[/usr/bin/gcc, -m32]``, its
    program found on the PATH), else ``cc``, ``gcc`` or ``clang``.

    Raises
    ------
    CompilerNotFound
        When ``$CC`` cannot be parsed or names no program, or there is no
        compiler (one line, naming ``$CC``).
    """
    cc = os.environ.get("CC", "")
    if cc.strip():
        try:
            words = shlex.split(cc)
        except ValueError as exc:
            raise CompilerNotFound(f"$CC = {cc!r} cannot be parsed: {exc}") from None
        found = shutil.which(words[0])
        if found is None:
            raise CompilerNotFound(f"$CC = {cc!r}: {words[0]!r} is not a program on the PATH")
        return [os.path.abspath(found), *words[1:]]
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return [os.path.abspath(found)]
    raise CompilerNotFound("no C compiler found ($CC, cc, gcc or clang)")


def c_compiler() -> str | None:
    """The C compiler's program (:func:`compiler_command`'s first word), or
    None when there is none (or ``$CC`` names none)."""
    try:
        return compiler_command()[0]
    except CompilerNotFound:
        return None


#: How long one compilation may take (s) before it is a :class:`CompilerError`.
COMPILE_TIMEOUT = 300.0


def run_compiler(command: Sequence[str], *, cwd=None) -> None:
    """Run a compiler command; :class:`CompilerError` (one line: the command
    and its first error) when it fails, cannot start or times out."""
    try:
        done = subprocess.run(
            list(command),
            capture_output=True,
            text=True,
            errors="replace",
            check=False,
            cwd=cwd,
            timeout=COMPILE_TIMEOUT,
        )
    except subprocess.TimeoutExpired as exc:
        stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else ""
        raise CompilerError(
            command, None, stderr, f"timed out after {COMPILE_TIMEOUT:g} s"
        ) from None
    except OSError as exc:
        raise CompilerError(command, None, str(exc), "could not start") from None
    if done.returncode != 0:
        raise CompilerError(command, done.returncode, f"{done.stderr}\n{done.stdout}")


def shared_library_command(
    cc: Sequence[str], source: str | os.PathLike, out: str | os.PathLike, flags: Sequence[str] = ()
) -> list[str]:
    """The command that builds ``out`` from ``source``: ``cc`` :data:`CFLAGS`
    ``flags -shared -fPIC -o out source -lm``."""
    return [*cc, *CFLAGS, *flags, "-shared", "-fPIC", "-o", str(out), str(source), "-lm"]


def compile_library(
    source: str | os.PathLike, out: str | os.PathLike | None = None, *, flags: Sequence[str] = ()
) -> Path:
    """Build a shared object from ``<prefix>.c`` with :data:`CFLAGS` (plus
    ``-shared -fPIC -lm``); warnings are errors. Returns its path.

    This builds whatever file it is given, where it is told: to load a
    generated library, use :func:`wmr_control.engine.c_build.build_c_library`
    (built from the text in memory, cached and verified).

    Raises
    ------
    CompilerNotFound
        When no C compiler exists (or ``$CC`` names none).
    CompilerError
        A ``RuntimeError`` naming the command and its first error (all of
        the compiler's messages in ``.output``), when it fails.
    """
    cc = compiler_command()
    source = Path(source)
    if out is None:
        out = Path(tempfile.mkdtemp(prefix="wmr-c-")) / f"lib{source.stem}.so"
    out = Path(out)
    run_compiler(shared_library_command(cc, source, out, flags))
    return out


class CController:
    """A compiled C controller, called through ``ctypes``.

    Parameters
    ----------
    library : path
        The shared object: :func:`wmr_control.engine.c_build.build_c_library`
        (cached and verified; the path to use) or :func:`compile_library`.
        It is loaded as it is: give only a library you built.
    dp : DiscreteProgram
        The program it was generated from (for the struct layouts).
    prefix : str
    measurements, reference : sequence of str
        As given to :func:`c_library`; either may be empty (its struct and
        argument are then absent: :meth:`inputs` gives None for it).
    """

    def __init__(self, library, dp: DiscreteProgram, prefix: str, measurements, reference) -> None:
        self.dp, self.prefix = dp, _ident(prefix, "prefix")
        self.lib = ctypes.CDLL(str(library))
        self.shapes = shapes = _param_shapes(dp)
        #: ``{key: code}`` of a parameter out of its range (:func:`param_codes`).
        self.param_codes = param_codes(dp)
        self._rule_codes = None
        d = ctypes.c_double
        pfields = [(k, d if s is None else (d * s[1]) * s[0]) for k, s in shapes.items()]
        self.Params = type("Params", (ctypes.Structure,), {"_fields_": pfields})
        self.State = type(
            "State", (ctypes.Structure,), {"_fields_": [(n, d) for n in dp.state_labels]}
        )
        self.Measurements = type(
            "Measurements", (ctypes.Structure,), {"_fields_": [(n, d) for n in measurements]}
        )
        self.Reference = type(
            "Reference", (ctypes.Structure,), {"_fields_": [(n, d) for n in reference]}
        )
        self.measurements, self.reference = list(measurements), list(reference)
        P, S, M, R = (
            ctypes.POINTER(t) for t in (self.Params, self.State, self.Measurements, self.Reference)
        )
        lib = self.lib
        # C99 has no empty struct: an empty group has no argument (c_library).
        io = [t for t, fields in ((M, self.measurements), (R, self.reference)) if fields]
        marker = getattr(lib, f"{prefix}_init_reads_reference", None) if self.reference else None
        #: Whether ``<prefix>_init`` takes the reference (an initial state reads it).
        self.init_reads_reference = marker is not None
        self._evaluate = getattr(lib, f"{prefix}_evaluate")
        self._evaluate.argtypes = [P, S, *io, ctypes.POINTER(d), S]
        self._evaluate.restype = ctypes.c_int
        self._step = getattr(lib, f"{prefix}_step")
        self._step.argtypes = [P, S, *io, ctypes.POINTER(d)]
        self._step.restype = ctypes.c_int
        self._init = getattr(lib, f"{prefix}_init")
        self._init.argtypes = [P, S, *([M] if self.measurements else [])]
        self._init.argtypes += [R] if self.init_reads_reference else []
        self._init.restype = ctypes.c_int
        self._check = getattr(lib, f"{prefix}_check_params")
        self._check.argtypes = [P]
        self._check.restype = ctypes.c_int
        self._defaults = getattr(lib, f"{prefix}_default_params")
        self._defaults.argtypes = [P]
        self._defaults.restype = None
        self._message = getattr(lib, f"{prefix}_status_message")
        self._message.argtypes = [ctypes.c_int]
        self._message.restype = ctypes.c_char_p
        n_in = len(dp.input_labels)
        self._in_index = [dp.input_labels.index(n) for n in (*measurements, *reference)]
        self._n_in = n_in
        self._out = (d * len(dp.output_labels))()

    def default_params(self):
        p = self.Params()
        self._defaults(ctypes.byref(p))
        return p

    def params(self, values: Mapping):
        """The params struct of validated values by full key."""
        p = self.Params()
        for key, shape in self.shapes.items():
            if shape is None:
                setattr(p, key, float(values[key]))
            else:
                arr = np.asarray(values[key], dtype=float)
                field = getattr(p, key)
                for i in range(shape[0]):
                    for j in range(shape[1]):
                        field[i][j] = float(arr[i, j])
        return p

    def state(self, x):
        return self.State(*[float(v) for v in x])

    def inputs(self, u):
        """(measurements, reference) structs from values in ``dp.input_labels``
        order; None for an empty group."""
        u = [float(v) for v in u]
        ordered = [u[i] for i in self._in_index]
        k = len(self.measurements)
        m = self.Measurements(*ordered[:k]) if self.measurements else None
        r = self.Reference(*ordered[k:]) if self.reference else None
        return m, r

    def _io(self, m, r) -> list:
        """The input arguments of evaluate and step (only the groups that exist)."""
        return [
            ctypes.byref(v) for v, fields in ((m, self.measurements), (r, self.reference)) if fields
        ]

    def evaluate(self, params, x, u) -> tuple[int, np.ndarray, np.ndarray]:
        """``(status, outputs, next state)`` of one sample (nothing changes)."""
        s = self.state(x)
        m, r = self.inputs(u)
        nxt = self.State()
        status = self._evaluate(
            ctypes.byref(params), ctypes.byref(s), *self._io(m, r), self._out, ctypes.byref(nxt)
        )
        out = np.frombuffer(self._out, dtype=float).copy()
        return int(status), out, np.array([getattr(nxt, n) for n in self.dp.state_labels])

    @property
    def rule_codes(self) -> dict[str, int]:
        """``{rule name: code}`` of the rules between parameters, for a
        library made with the default ``checks`` (:func:`param_rules`)."""
        if self._rule_codes is None:
            rules = param_rules(self.dp).rules
            self._rule_codes = {r.name: RULE_CODE_BASE + j for j, r in enumerate(rules)}
        return self._rule_codes

    def check_params(self, params, *, raise_error: bool = False) -> int:
        """``<prefix>_check_params(&params)``: 0, or the code of the first
        refused parameter or rule (:class:`CParameterError` with
        ``raise_error``)."""
        code = int(self._check(ctypes.byref(params)))
        if code and raise_error:
            raise self._refused("check_params", code)
        return code

    def _refused(self, where: str, code: int) -> CParameterError:
        return CParameterError(
            f"{self.prefix}_{where} refused the parameters (code {code}): {self.message(code)}",
            code,
        )

    def init(self, params, m=None, r=None):
        """The state ``<prefix>_init`` sets from the first measurements ``m``
        (and reference ``r`` when :attr:`init_reads_reference`; None for an
        empty group); :class:`CParameterError` (naming the parameter and its
        range) when it refuses the parameters."""
        s = self.State()
        args = [ctypes.byref(params), ctypes.byref(s)]
        if self.measurements:
            if m is None:
                raise ValueError(f"{self.prefix}_init needs the measurements m")
            args.append(ctypes.byref(m))
        if self.init_reads_reference:
            if r is None:
                raise ValueError(f"{self.prefix}_init reads the reference: give r")
            args.append(ctypes.byref(r))
        code = int(self._init(*args))
        if code:
            raise self._refused("init", code)
        return np.array([getattr(s, n) for n in self.dp.state_labels])

    def message(self, code: int) -> str:
        return self._message(int(code)).decode()


def c_time_functions(
    prefix: str,
    outputs: Sequence[tuple[str, sm.Expr, str]],
    time: sm.Symbol,
    *,
    title: str,
    notes: Sequence[str] = (),
    continuous: Mapping[str, str] | None = None,
    guards: Sequence[tuple[str, sm.Expr, str]] = (),
) -> tuple[str, str]:
    """The header and source of ``int <prefix>(double t, const <prefix>_t
    *prev, <prefix>_t *out)``: signals that are expressions of the time
    (a reference path's eq (71)), printed with one CSE, C99, ``<math.h>`` only.

    Parameters
    ----------
    prefix : str
    outputs : sequence of (name, Expr, comment)
        The struct's fields and their expressions in ``time``.
    time : Symbol
    continuous : dict, optional
        ``{field: its wrapped expression's name}``: angles kept on the branch
        nearest ``prev->field`` (``prev`` may be NULL at the first call).
    guards : sequence of (name, Expr, message)
        The function returns ``k`` (1-based) unless ``expr >= 0`` (in ``time``
        or in real symbols named as the outputs); nothing is written then.
    """
    prefix = _ident(prefix, "prefix")
    up = prefix.upper()
    continuous = dict(continuous or {})
    fields = [_ident(name, "output") for name, _, _ in outputs]
    clash = [n for n in fields if n in ("t", "prev", "out") or re.fullmatch(r"c[0-9]+", n)]
    if clash or len(set(fields)) != len(fields):
        raise ValueError(f"outputs {fields}: t, prev, out, c<k> and repeated names are taken")
    for name, _, _ in guards:
        _ident(name, "guard")
    stray = [n for n in continuous if n not in fields]
    if stray:
        raise ValueError(f"continuous: {stray} are not outputs {fields}")
    names = {time: "t"}
    printer = _Printer(names)
    exprs = [sm.S.Zero + e for _, e, _ in outputs]
    temps, reduced = sm.cse(exprs, symbols=sm.numbered_symbols("_c"), order="none")
    body = []
    for k, (temp, expr) in enumerate(temps):
        names[temp] = f"c{k}"
        body.append(f"    const double c{k} = {printer.doprint(expr)};")
    for (name, _, _), expr in zip(outputs, reduced):
        body.append(f"    double {_ident(name, 'output')} = {printer.doprint(expr)};")
    for name, _, _ in outputs:  # guards may name the outputs
        names[sm.Symbol(name, real=True)] = name
    for k, (_name, expr, _) in enumerate(guards, start=1):
        body.append(f"    if (!({printer.doprint(sm.S.Zero + expr)} >= 0.0)) return {k};")
    for name in continuous:
        body += [
            f"    if (prev != 0) {{ /* the branch of {name} nearest the previous one */",
            f"        {name} += 6.283185307179586 * floor((prev->{name} - {name}) "
            "/ 6.283185307179586 + 0.5);",
            "    }",
        ]
    for name, _, _ in outputs:
        body.append(f"    out->{name} = {name};")
    body.append("    return 0;")
    h = _header_start(
        prefix,
        title,
        notes,
        up,
        [
            " * Generated by wmr-control (wmr_control.engine.ccode) from SymPy; do not edit.",
            " * C99, only <math.h>, no malloc, no global or static variables.",
        ],
    )
    for k, (name, _, message) in enumerate(guards, start=1):
        h.append(f"#define {up}_GUARD_{name.upper()} {k} /* {_comment(message)} */")
    h += ["", "typedef struct {"]
    for name, _, comment in outputs:
        h.append(f"    double {name}; /* {_comment(comment)} */")
    h += [
        "}" + f" {prefix}_t;",
        "",
        "/* The signals at time t (s); prev: the previous call's (or NULL). Returns 0 or",
        "   a guard's code (nothing written). */",
        f"int {prefix}(double t, const {prefix}_t *prev, {prefix}_t *out);",
        "",
        f"#endif /* {up}_H */",
        "",
    ]
    c = [
        f"/* {prefix}.c: generated by wmr-control from SymPy; do not edit. */",
        f'#include "{prefix}.h"',
        "",
        f"int {prefix}(double t, const {prefix}_t *prev, {prefix}_t *out)",
        "{",
        "    (void)prev;",
        *body,
        "}",
        "",
    ]
    return "\n".join(h), "\n".join(c)
