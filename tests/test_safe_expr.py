"""symbolic.safe_expr: strings become SymPy objects without running code."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

from symbolic.safe_expr import (
    ALLOWED_FUNCTIONS,
    MAX_LENGTH,
    parse_expression,
    safe_expr,
    safe_matrix,
    safe_symbols,
)

ROOT = Path(__file__).resolve().parents[1]
x, y, t = sm.symbols("x y t")


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1 + 2*x", 1 + 2 * x),
        ("x**2 - y/3", x**2 - y / 3),
        ("-x", -x),
        ("+x", x),
        ("sin(0.6*t)", sm.sin(0.6 * t)),
        ("atan2(y, x)", sm.atan2(y, x)),
        ("sqrt(x**2 + 1)", sm.sqrt(x**2 + 1)),
        ("abs(x)", sm.Abs(x)),
        ("pi*E", sm.pi * sm.E),
        ("exp(log(x))", x),
        ("2**10", sm.Integer(1024)),
    ],
)
def test_allowed_constructs_give_the_expression(text, expected):
    assert sm.simplify(parse_expression(text) - expected) == 0


@pytest.mark.parametrize(
    "text, construct",
    [
        ("__import__('os').system('echo PWNED')", "a call of"),
        ("x.__class__", "Attribute"),
        ("(lambda: 1)()", "a call of"),
        ("lambda: 1", "Lambda"),
        ("x[0]", "Subscript"),
        ("'abc'", "the constant 'abc'"),
        ("x if y else 1", "IfExp"),
        ("x < y", "Compare"),
        ("x and y", "BoolOp"),
        ("open('f')", "a call of 'open'"),
        ("eval('1')", "a call of 'eval'"),
        ("sin(x, **{})", "keyword"),
        ("sin(*[x])", "keyword or \\*"),
        ("_x + 1", "names may not start with _"),
        ("x ^ 2", "write powers as \\*\\*"),
        ("x % 2", "Mod"),
        ("x // 2", "FloorDiv"),
        ("True", "the constant True"),
        ("1j", "the constant 1j"),
        ("[x for x in y]", "ListComp"),
        ("9**9**9", "digits"),
        ("sin", "without a call"),
        ("f(x)", "a call of 'f'"),
        ("sin(x)(y)", "a call of"),
    ],
)
def test_refused_constructs_name_argument_and_construct(text, construct):
    with pytest.raises(ValueError) as err:
        parse_expression(text, name="xr")
    message = str(err.value)
    assert message.startswith("xr = ")
    assert re.search(construct, message), message
    assert "allowed:" in message


def test_syntax_error_and_length_limit():
    with pytest.raises(ValueError, match="not an expression"):
        parse_expression("x +", name="f")
    with pytest.raises(ValueError, match=f"longer than the allowed {MAX_LENGTH}"):
        parse_expression("x+" * MAX_LENGTH + "x", name="f")
    with pytest.raises(ValueError, match="nesting deeper"):
        parse_expression("-" * 450 + "x", name="f")
    with pytest.raises(ValueError, match="nesting deeper"):  # Python's own parser gives up
        parse_expression("+".join(["x"] * 3000), name="f")


def test_names_become_given_symbols():
    tr = sm.Symbol("t", real=True)
    out = parse_expression("sin(t) + u", symbols={"t": tr})
    assert tr in out.free_symbols and sm.Symbol("u") in out.free_symbols


@pytest.mark.parametrize(
    "value, expected",
    [
        (2, sm.Integer(2)),
        (np.int64(2), sm.Integer(2)),
        (np.float32(0.5), sm.Float(0.5)),
        (0.25, sm.Float(0.25)),
        (x + 1, x + 1),
    ],
)
def test_numbers_and_sympy_objects_accepted(value, expected):
    assert safe_expr(value) == expected


@pytest.mark.parametrize("value", [True, np.bool_(False), 1 + 2j, object(), None, b"x"])
def test_other_objects_refused(value):
    with pytest.raises((ValueError, TypeError), match="expr"):
        safe_expr(value, name="expr")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), np.float64("-inf")])
def test_non_finite_numbers_refused(value):
    with pytest.raises(ValueError, match="finite"):
        safe_expr(value, name="c")


def test_safe_matrix_forms():
    assert safe_matrix("[[1, x], [0, 1]]") == sm.Matrix([[1, x], [0, 1]])
    assert safe_matrix(["x", 2]).shape == (2, 1)
    assert safe_matrix(np.eye(2)) == sm.Matrix(np.eye(2))  # Floats, as sm.Matrix gives
    arr = np.array([["x", "1"], ["0", "y"]], dtype=object)
    assert safe_matrix(arr) == sm.Matrix([[x, 1], [0, y]])
    m = sm.ImmutableMatrix([[x]])
    assert safe_matrix(m) == sm.Matrix([[x]])
    with pytest.raises(ValueError, match="h = "):
        safe_matrix([["__import__('os')"]], name="h")


def test_safe_symbols():
    assert safe_symbols("x1 x2") == (sm.Symbol("x1", real=True), sm.Symbol("x2", real=True))
    assert safe_symbols([x, "y"])[0] is x
    with pytest.raises(ValueError, match="identifier"):
        safe_symbols(["x-1"])
    with pytest.raises(TypeError, match="Symbol"):
        safe_symbols([1.5])


def test_allow_list_is_pure_sympy():
    for fn in ALLOWED_FUNCTIONS.values():
        assert fn.__module__.startswith("sympy")


EVAL_LIKE = re.compile(r"\b(sympify|parse_expr|S)\s*\(|\beval\s*\(|\bexec\s*\(|\bparse_expr\b")


def test_no_module_calls_sympify_parse_expr_or_eval():
    """No library module hands anything to sympify, parse_expr, eval or exec.

    (``def eval(cls, ...)`` is SymPy's Function protocol, not Python's eval.)
    """
    offenders = []
    for folder in ("symbolic", "wmr_control"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                code = line.split("#", 1)[0]
                if re.match(r"\s*def eval\(", code):
                    continue
                if EVAL_LIKE.search(code) and "``" not in code:
                    offenders.append(f"{path.relative_to(ROOT)}:{lineno}: {line.strip()}")
    assert offenders == []


INJECTION = "__import__('os').system('echo PWNED > PWNED_FILE')"


def _entry_points():
    from symbolic.asmc_law import asmc_law
    from symbolic.codegen import generate
    from symbolic.composite_law import composite_law
    from symbolic.lie import lie_derivatives, sontag_law
    from symbolic.reference import reference_expressions
    from wmr_control.blocks.composite import composite_controller
    from wmr_control.blocks.reference import reference_generator

    return {
        "reference_expressions xr": lambda: reference_expressions(INJECTION, "t"),
        "reference_expressions yr": lambda: reference_expressions("t", INJECTION),
        "reference_generator": lambda: reference_generator((INJECTION, "t")),
        "generate": lambda: generate("g", [INJECTION], []),
        "composite_law f": lambda: composite_law([INJECTION], [[1]], ["x"]),
        "composite_law h": lambda: composite_law(["-x"], [[INJECTION]], ["x"]),
        "asmc_law f": lambda: asmc_law([INJECTION], [[1]], ["x"]),
        "lie_derivatives f": lambda: lie_derivatives([INJECTION], [[1]], "x**2", ["x"]),
        "lie_derivatives V": lambda: lie_derivatives(["-x"], [[1]], INJECTION, ["x"]),
        "sontag_law R": lambda: sontag_law(sm.Symbol("m"), [sm.Symbol("n")], 1, [[INJECTION]]),
        "composite_controller f": lambda: composite_controller(
            [INJECTION], [[1]], ["x"], x_names=["x"], u_names=["u"]
        ),
        "composite_controller h": lambda: composite_controller(
            ["-x"], [INJECTION], ["x"], x_names=["x"], u_names=["u"]
        ),
    }


@pytest.mark.parametrize("entry", sorted(_entry_points()))
def test_no_public_entry_point_runs_code_from_a_string(entry, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="is not allowed in an expression"):
        _entry_points()[entry]()
    assert not (tmp_path / "PWNED_FILE").exists()
    assert "PWNED" not in capfd.readouterr().out


def test_strings_still_work_where_expressions_are_expected():
    from symbolic.codegen import generate
    from symbolic.lie import lie_derivatives

    fn = generate("g", ["x**2 + 1"], ["x"])
    assert fn(3.0) == [10.0]
    LfV, LhV = lie_derivatives(["-x"], [[2]], "x**2/2", ["x"])
    xs = sm.Symbol("x", real=True)
    assert sm.simplify(LfV + xs**2) == 0 and LhV == sm.Matrix([[2 * xs]])


def test_a_long_sum_is_not_too_deep():
    assert len(parse_expression("+".join(f"x{i}" for i in range(300))).args) == 300
