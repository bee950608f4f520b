"""Lie derivatives and Sontag's formula (eqs (6)–(8))."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm

from symbolic.lie import lie_derivatives, sontag_law, sontag_vdot


def _random_spd(rng, n):
    A = rng.normal(size=(n, n))
    R = A @ A.T + n * np.eye(n)
    assert abs(R[0, 1]) > 1e-3  # really non-diagonal
    return R


def _random_system(rng, n, m):
    """A random control-affine system x' = f(x) + h(x) u, a quadratic CLF and r(x)."""
    x = sm.symbols(f"x1:{n + 1}", real=True)
    c = rng.uniform(-1, 1, (n, 4)).round(3)
    f = sm.Matrix(
        [
            c[i, 0] * x[(i + 1) % n] + c[i, 1] * sm.sin(x[i]) + c[i, 2] * x[i] * x[(i + 2) % n]
            for i in range(n)
        ]
    )
    e = rng.uniform(-1, 1, (n, m, 2)).round(3)
    h = sm.Matrix(n, m, lambda i, j: e[i, j, 0] + e[i, j, 1] * sm.cos(x[(i + j) % n]))
    P = sm.Matrix(_random_spd(rng, n).round(3))
    xv = sm.Matrix(x)
    V = (xv.T * P * xv)[0, 0] / 2
    Q = sm.Matrix(_random_spd(rng, n).round(3))
    r = (xv.T * Q * xv)[0, 0]
    return x, f, h, V, r


@pytest.mark.parametrize("n, m", [(2, 1), (2, 2), (3, 2)])
def test_lie_derivatives_by_hand(n, m, rng):
    x, f, h, V, _ = _random_system(rng, n, m)
    LfV, LhV = lie_derivatives(f, h, V, x)
    grad = [sm.diff(V, xi) for xi in x]
    assert sm.simplify(LfV - sum(g * fi for g, fi in zip(grad, f, strict=True))) == 0
    assert LhV.shape == (1, m)
    for j in range(m):
        assert sm.simplify(LhV[0, j] - sum(grad[i] * h[i, j] for i in range(n))) == 0


@pytest.mark.parametrize("n, m", [(2, 2), (3, 2), (3, 3)])
def test_sontag_law_gives_the_stated_vdot(n, m, rng):
    """V' = L_f V + L_h V u1 = -sqrt(m^2 + r n^T R^-1 n), for a non-diagonal SPD R."""
    x, f, h, V, r = _random_system(rng, n, m)
    R = _random_spd(rng, m)
    LfV, LhV = lie_derivatives(f, h, V, x)
    u1 = sontag_law(LfV, LhV, r, sm.Matrix(R))
    assert u1.shape == (m, 1)
    vdot = LfV + (LhV * u1)[0, 0]
    vdot_fn = sm.lambdify(x, vdot)
    stated_fn = sm.lambdify(x, sontag_vdot(LfV, LhV, r, sm.Matrix(R)))
    parts = sm.lambdify(x, [LfV, *LhV, r])
    R_inv = np.linalg.inv(R)
    for _ in range(10):
        point = rng.uniform(-2, 2, n)
        mv, *nv, rv = parts(*point)
        nv = np.array(nv, dtype=float)
        expected = -np.sqrt(mv**2 + rv * nv @ R_inv @ nv)  # written independently
        assert expected < 0
        assert float(vdot_fn(*point)) == pytest.approx(expected, rel=1e-10)
        assert float(stated_fn(*point)) == pytest.approx(expected, rel=1e-10)


def test_sontag_law_is_zero_where_n_vanishes():
    m_, n1, n2, rx = sm.symbols("m n1 n2 r", real=True)
    R = sm.Matrix([[2, 0.5], [0.5, 1]])
    u1 = sontag_law(m_, sm.Matrix([[n1, n2]]), rx, R)
    at_zero = u1.xreplace({n1: 0, n2: 0, m_: -0.7, rx: 1.3})
    assert list(at_zero) == [0, 0]
    # away from n = 0 the general form -R^-1 n (m + sqrt(m^2 + r q)) / q, q = n^T R^-1 n
    vals = {n1: 0.3, n2: -1.1, m_: 0.4, rx: 2.0}
    nv = np.array([0.3, -1.1])
    Ri = np.linalg.inv(np.array([[2, 0.5], [0.5, 1]]))
    q = nv @ Ri @ nv
    want = -Ri @ nv * (0.4 + np.sqrt(0.4**2 + 2.0 * q)) / q
    np.testing.assert_allclose(np.array(u1.xreplace(vals), dtype=float).ravel(), want, rtol=1e-12)


def test_sontag_law_zero_at_a_state_with_zero_lhv():
    """A system whose input direction is tangent to the level set at x = (1, 0)."""
    x1, x2 = sm.symbols("x1 x2", real=True)
    f = sm.Matrix([-x1, -x2])
    h = sm.Matrix([x2, 1 - x1])  # L_h V = x1 x2 + x2 (1 - x1) = x2, zero on x2 = 0
    V = (x1**2 + x2**2) / 2
    LfV, LhV = lie_derivatives(f, h, V, [x1, x2])
    assert sm.simplify(LhV[0, 0] - x2) == 0
    u1 = sontag_law(LfV, LhV, x1**2 + x2**2, sm.Matrix([[3]]))
    assert u1.xreplace({x1: 1, x2: 0})[0] == 0
    assert u1.xreplace({x1: 1, x2: 0.2})[0] != 0


def test_scalar_r_equal_rho_i_is_the_papers_print():
    """With R = rho I the general law is the paper's (8):
    u1 = -n (m + sqrt(m^2 + r n^T n / rho)) / n^T n."""
    m_, n1, n2 = sm.symbols("m n1 n2", real=True)
    rx, rho = sm.symbols("r rho", positive=True)
    u1 = sontag_law(m_, [n1, n2], rx, rho * sm.eye(2))
    nn = n1**2 + n2**2
    paper = -(m_ + sm.sqrt(m_**2 + rx * nn / rho)) / nn * sm.Matrix([n1, n2])
    for k in range(2):
        assert isinstance(u1[k], sm.Piecewise)
        # the n != 0 branch of every Piecewise (the last, "otherwise" one)
        general = u1[k].replace(lambda e: isinstance(e, sm.Piecewise), lambda e: e.args[-1][0])
        assert sm.simplify(general - paper[k]) == 0


def test_shape_errors():
    x1, x2 = sm.symbols("x1 x2")
    with pytest.raises(ValueError, match="shapes"):
        lie_derivatives([x1, x2, 1], sm.Matrix([1, 0]), x1**2, [x1, x2])
    with pytest.raises(ValueError, match="R must be"):
        sontag_law(x1, [x1, x2], 1, sm.eye(3))


def test_generated_sontag_law_is_zero_at_n_zero():
    """In generated code (cse evaluates shared subexpressions before the branch)
    the law must give 0 at n = 0, not a NaN or a ZeroDivisionError, in both forms."""
    from symbolic.codegen import generate

    m_, n1, n2, rx = sm.symbols("m n1 n2 r", real=True)
    R = sm.Matrix([[2, 0.5], [0.5, 1]])
    fn = generate("u1", sontag_law(m_, [n1, n2], rx, R), (m_, n1, n2, rx))
    assert fn.scalar(-0.3, 0.0, 0.0, 1.0) == [0.0, 0.0]
    # NumPy's select evaluates every branch (a harmless divide-by-zero warning)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = fn.vectorized(np.array([-0.3, 0.4]), np.zeros(2), np.zeros(2), np.ones(2))
    np.testing.assert_array_equal(out, np.zeros((2, 2)))
    # and away from n = 0 it is the formula
    point = (0.4, 0.3, -1.1, 2.0)
    want = np.array(
        sontag_law(m_, [n1, n2], rx, R).subs(dict(zip((m_, n1, n2, rx), point, strict=True))),
        dtype=float,
    )
    np.testing.assert_allclose(fn.scalar(*point), want.ravel(), rtol=1e-12)
