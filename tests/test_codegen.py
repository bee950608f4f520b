"""Generated numeric functions equal the symbolic expressions they come from."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me

from symbolic.codegen import GeneratedFunction, generate
from symbolic.functions import sat, sig
from symbolic.wmr_model import WMRVariant, wmr_model

a, b, c = sm.symbols("a b c", real=True)

CASES = {
    "polynomial": ([a**3 - 2 * a * b + c, b**2 * c], (a, b, c)),
    "trig_exp": ([sm.sin(a) * sm.exp(-(b**2)) + sm.cos(c) ** 2, sm.atan2(b, a)], (a, b, c)),
    "rational_sqrt": ([sm.sqrt(1 + a**2) / (2 + sm.cos(b)), sm.log(2 + sm.sin(a * c))], (a, b, c)),
    # repeated subexpressions, for the cse path
    "shared": (
        [(a + b * c) ** 2 + sm.sin(a + b * c), sm.sin(a + b * c) / (1 + (a + b * c) ** 2)],
        (a, b, c),
    ),
    "piecewise": ([sat(a, sm.Rational(1, 2)) + b, sig(b, sm.Rational(9, 7)) * c], (a, b, c)),
    "constant_output": ([sm.Integer(3), a * b], (a, b)),
}


def _reference(exprs, args, point):
    sub = dict(zip(args, point, strict=True))
    return [float(sm.sympify(e).evalf(30, subs=sub)) for e in exprs]


@pytest.mark.parametrize("name", list(CASES))
def test_scalar_form_equals_expression(name, rng):
    exprs, args = CASES[name]
    fn = generate(name, exprs, args)
    assert isinstance(fn, GeneratedFunction)
    for _ in range(20):
        point = rng.uniform(-2, 2, len(args)).tolist()
        got = fn.scalar(*point)
        assert len(got) == len(exprs)
        assert all(isinstance(g, (float, int)) for g in got)
        np.testing.assert_allclose(got, _reference(exprs, args, point), rtol=1e-12, atol=1e-14)
        assert fn(*point) == got  # __call__ is the scalar form


@pytest.mark.parametrize("name", list(CASES))
def test_vectorized_form_equals_expression(name, rng):
    exprs, args = CASES[name]
    fn = generate(name, exprs, args)
    batch = rng.uniform(-2, 2, (len(args), 50))
    out = fn.vectorized(*batch)
    assert out.shape == (len(exprs), 50)
    want = np.array([_reference(exprs, args, p) for p in batch.T]).T
    np.testing.assert_allclose(out, want, rtol=1e-12, atol=1e-14)
    # broadcasting: one argument an array, the others scalars
    out2 = fn.vectorized(batch[0], *[float(v) for v in batch[1:, 0]])
    want2 = np.array([_reference(exprs, args, [x0, *batch[1:, 0]]) for x0 in batch[0]]).T
    np.testing.assert_allclose(out2, want2, rtol=1e-12, atol=1e-14)
    # a 2-D grid keeps its shape
    grid = rng.uniform(-2, 2, (len(args), 4, 3))
    assert fn.vectorized(*grid).shape == (len(exprs), 4, 3)


def test_matrix_is_flattened_row_by_row(rng):
    m = sm.Matrix([[a, 2 * b], [sm.sin(c), a * b * c]])
    fn = generate("matrix", m, (a, b, c))
    point = rng.uniform(-1, 1, 3).tolist()
    x, y, z = point
    np.testing.assert_allclose(fn.scalar(*point), [x, 2 * y, math.sin(z), x * y * z], rtol=1e-14)
    assert len(fn.exprs) == 4 and fn.args == (a, b, c)
    assert "matrix" in repr(fn) and "4 outputs" in repr(fn)


def test_free_symbol_not_an_argument_is_refused():
    with pytest.raises(ValueError, match=r"not arguments.*'c'"):
        generate("missing", [a + b * c], (a, b))


def test_time_dependent_symbol_is_refused():
    q = me.dynamicsymbols("q")
    with pytest.raises(ValueError, match="generate"):
        generate("dynamic", [a * q], (a,))
    # even with t given as an argument, the undefined function q(t) is refused
    with pytest.raises(ValueError, match="time-dependent"):
        generate("dynamic", [a * q], (a, me.dynamicsymbols._t))


def test_extra_arguments_are_allowed(rng):
    fn = generate("extra", [a * 2], (a, b, c))
    assert fn.scalar(1.5, 7.0, -3.0) == [3.0]


@pytest.mark.parametrize("variant", [WMRVariant(), WMRVariant(True, True, True, True)])
def test_robot_accelerations_generate_exactly(variant, rng):
    """The plant's use: the model's accelerations, generated, at random states."""
    model = wmr_model(variant)
    acc = model.to_plain(model.accelerations)
    args = (*model.state_symbols(), *model.inputs.values(), *model.parameters.values())
    fn = generate("acc", acc, args)
    for _ in range(5):
        point = [
            *rng.uniform(-1, 1, 5),
            *rng.uniform(-5, 5, 4),
            *rng.uniform(0.05, 1.0, len(model.parameters)),
        ]
        want = _reference(list(acc), args, point)
        np.testing.assert_allclose(fn.scalar(*point), want, rtol=1e-11)
        np.testing.assert_allclose(
            fn.vectorized(*[np.full(3, p) for p in point]), np.array([want] * 3).T, rtol=1e-11
        )
