"""The composite optimal–robust law of Section 2, for any control-affine system.

For ``x' = f(x) + h(x) u + h(x) d_t`` (eq (2)) tracking a desired ``x_d(t)``:

- **optimal part** ``u1`` — Sontag's formula (8) for a CLF ``V(e)`` of the
  tracking error ``e = x - x_d``, whose dynamics are
  ``e' = f(x) - x_d' + h(x) u``. Two treatments of the moving target
  (an open point of the paper, see ``docs/design.md``):

  - ``"feedforward"`` (default): ``u1 = u_ff + u_S`` with the nominal inverse
    ``u_ff = h^+ (x_d' - f)`` and Sontag's formula on the remaining error
    dynamics ``e' = (I - h h^+)(f - x_d') + h u_S``; continuous at ``e = 0``;
  - ``"sontag"``: Sontag's formula on the whole error dynamics, drift
    ``f - x_d'`` included; it is discontinuous at ``e = 0`` when the drift is
    not zero (it then acts like a switching law).

- **robust part** ``u2`` — the integral sliding variable (9)
  ``s = a (x - z)``, ``z' = f(x) + h(x) u1`` (so ``s' = a(x' - x'_nom)``, eq (10)),
  the nonsingular terminal variable (12) ``I = s + lambda sig(s')^(alpha/beta)``
  and the second-order law (20)
  ``u2' = -(a h)^-1 [sig(s')^eps / kappa + a h' u2 + mu sat(I/phi) + delta I]``
  with ``kappa = lambda alpha/beta``, ``eps = 2 - alpha/beta``, and the
  adaptive gain ``mu`` of (21).

``s'`` is taken either from a measured ``x'`` (``"measured"``, an ideal
accelerometer: ``s' = a (x' - f - h u1)``) or from a first-order
differentiator of ``s`` with time constant ``T_f`` (``"filter"``).
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sm

from symbolic.adaptive import adaptive_gain_rate
from symbolic.functions import left_inverse, sat, sig, small_inverse
from symbolic.lie import lie_derivatives, sontag_law
from symbolic.safe_expr import safe_matrix, safe_symbols, symbol_map

__all__ = ["composite_law", "TRACKING_MODES", "SDOT_MODES"]

TRACKING_MODES = ("feedforward", "sontag")
SDOT_MODES = ("measured", "filter")


def _matrix_symbols(name: str, rows: int, cols: int) -> sm.Matrix:
    return sm.Matrix(rows, cols, lambda i, j: sm.Symbol(f"{name}_{i}{j}", real=True))


def composite_law(
    f,
    h,
    x: Sequence[sm.Symbol],
    *,
    lyapunov=None,
    tracking: str = "feedforward",
    sdot: str = "measured",
) -> dict:
    """Build the composite law (1), (8), (9)–(21) symbolically.

    Parameters
    ----------
    f : sequence or Matrix (n)
        Nominal drift ``f(x)``; its free symbols other than ``x`` are the
        nominal model parameters.
    h : Matrix (n x m)
        Nominal input matrix ``h(x)``, ``m <= n``.
    x : sequence of Symbol (n)
        The state.
    lyapunov : callable, optional
        ``lyapunov(e) -> Expr``, the CLF of the tracking error ``e`` (a column
        of symbols); default ``e^T e / 2``.
    tracking : {"feedforward", "sontag"}
        How the moving target enters the optimal law (see the module doc).
    sdot : {"measured", "filter"}
        Where ``s'`` comes from.

    Returns
    -------
    dict
        ``symbols`` (groups of argument symbols by role), ``args`` (flat
        argument tuple for code generation), ``outputs`` (Matrix ``[u1, u, s,
        sdot, I, det(a h)]``), ``rates`` (Matrix ``[z', u2', mu', w']``),
        ``sizes`` (n, m), and the intermediate expressions ``u1``, ``V``,
        ``LfV``, ``LhV`` for tests.
    """
    if tracking not in TRACKING_MODES:
        raise ValueError(f"tracking = {tracking!r} is invalid: allowed values are {TRACKING_MODES}")
    if sdot not in SDOT_MODES:
        raise ValueError(f"sdot = {sdot!r} is invalid: allowed values are {SDOT_MODES}")
    x = sm.Matrix(safe_symbols(x, name="x"))
    f = safe_matrix(f, name="f", symbols=symbol_map(x))
    if len(f) != len(x):
        raise ValueError(f"f must have {len(x)} entries (one per state), got shape {f.shape}")
    f = f.reshape(len(x), 1)
    h = safe_matrix(h, name="h", symbols=symbol_map(x))
    n = len(x)
    if h.rows != n:
        raise ValueError(f"h must have {n} rows (one per state), got {h.shape}")
    m = h.cols
    if m > n:
        raise ValueError(f"h has more inputs ({m}) than states ({n})")
    model_params = tuple(sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name))

    xd = sm.Matrix([sm.Symbol(f"xd_{i}", real=True) for i in range(n)])
    xd_dot = sm.Matrix([sm.Symbol(f"xd_dot_{i}", real=True) for i in range(n)])
    xdot_meas = sm.Matrix([sm.Symbol(f"xdot_{i}", real=True) for i in range(n)])
    z = sm.Matrix([sm.Symbol(f"z_{i}", real=True) for i in range(n)])
    u2 = sm.Matrix([sm.Symbol(f"u2_{i}", real=True) for i in range(m)])
    w = sm.Matrix([sm.Symbol(f"w_{i}", real=True) for i in range(m)])
    mu = sm.Symbol("mu", real=True)
    alpha, beta, lam, delta, xi, sigma, varsigma, width, band, phi, t_f = sm.symbols(
        "alpha beta lambda delta Xi sigma varsigma width band phi T_f", positive=True
    )
    Q = _matrix_symbols("Q", n, n)
    R = _matrix_symbols("R", m, m)
    a = _matrix_symbols("a", m, n)

    e_sym = sm.Matrix([sm.Symbol(f"e_{i}", real=True) for i in range(n)])
    V_e = lyapunov(e_sym) if lyapunov is not None else (e_sym.T * e_sym)[0, 0] / 2
    e_map = dict(zip(e_sym, x - xd))
    V = V_e.xreplace(e_map)
    r = (e_sym.T * Q * e_sym)[0, 0].xreplace(e_map)

    drift = f - xd_dot
    if tracking == "feedforward":
        h_pinv = left_inverse(h)
        u_ff = h_pinv * (-drift)
        residual = drift + h * u_ff
        if m == n:
            residual = sm.zeros(n, 1)
    else:
        u_ff = sm.zeros(m, 1)
        residual = drift
    # Lie derivatives along the error dynamics: d/de = d/dx at fixed x_d.
    LfV, LhV = lie_derivatives(residual, h, V, list(x))
    u1 = u_ff + sontag_law(LfV, LhV, r, R)

    s = a * (x - z)
    x_nom_rate = f + h * u1
    if sdot == "measured":
        sdot_expr = a * (xdot_meas - x_nom_rate)
        xdot_for_h = xdot_meas
    else:
        sdot_expr = (s - w) / t_f
        xdot_for_h = f + h * (u1 + u2)
    ratio = alpha / beta
    kappa = lam * ratio
    eps = 2 - ratio
    surface = sm.Matrix([s[i] + lam * sig(sdot_expr[i], ratio) for i in range(m)])
    h_dot = sum((h.diff(xi_) * xdot_for_h[i] for i, xi_ in enumerate(x)), sm.zeros(n, m))
    ah = a * h
    bracket = sm.Matrix(
        [
            sig(sdot_expr[i], eps) / kappa
            + (a * h_dot * u2)[i]
            + mu * sat(surface[i], phi)
            + delta * surface[i]
            for i in range(m)
        ]
    )
    u2_rate = -(small_inverse(ah) * bracket)
    s_norm = sm.sqrt(sum(si**2 for si in s))
    mu_rate = adaptive_gain_rate(mu, s_norm, xi, sigma, varsigma, width, band)
    w_rate = (s - w) / t_f if sdot == "filter" else sm.zeros(0, 1)

    design = (alpha, beta, lam, delta, xi, sigma, varsigma, width, band, phi, t_f)
    symbols = {
        "x": tuple(x),
        "xd": tuple(xd),
        "xd_dot": tuple(xd_dot),
        "xdot": tuple(xdot_meas) if sdot == "measured" else (),
        "z": tuple(z),
        "u2": tuple(u2),
        "mu": (mu,),
        "w": tuple(w) if sdot == "filter" else (),
        "design": design,
        "Q": tuple(Q),
        "R": tuple(R),
        "a": tuple(a),
        "model": model_params,
    }
    args = tuple(
        sym
        for key in (
            "x",
            "xd",
            "xd_dot",
            "xdot",
            "z",
            "u2",
            "mu",
            "w",
            "design",
            "Q",
            "R",
            "a",
            "model",
        )
        for sym in symbols[key]
    )
    outputs = sm.Matrix.vstack(u1, u1 + u2, s, sdot_expr, surface, sm.Matrix([ah.det()]))
    rates = sm.Matrix.vstack(x_nom_rate, u2_rate, sm.Matrix([mu_rate]), w_rate)
    return {
        "symbols": symbols,
        "args": args,
        "outputs": outputs,
        "rates": rates,
        "sizes": (n, m),
        "u1": u1,
        "h": h,
        "V": V,
        "LfV": LfV,
        "LhV": LhV,
        "r": r,
    }
