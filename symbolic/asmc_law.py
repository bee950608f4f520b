"""The adaptive sliding-mode baseline (ASMC) for ``x' = f(x) + h(x) u``.

The paper compares against an "ASMC" it does not specify. This is the
textbook design (Slotine & Li 1991, ch. 7, with the gain adaptation of
Plestan et al. 2010, the paper's eq (21)) on the velocity-tracking error:

    s = x - x_d                                   (relative degree one)
    u = h^+ ( x_d' - f(x) - k s - K o sw(s) )     (equivalent control + reaching)
    K_i' = eq (21) driven by |s_i|                 (one gain per channel)

with ``sw = sat(s / phi)`` (boundary layer, the default) or ``sgn`` (true
switching, to be simulated on a fixed step).
"""

from __future__ import annotations

import sympy as sm

from symbolic.adaptive import adaptive_gain_rate
from symbolic.functions import left_inverse, sat
from symbolic.safe_expr import safe_matrix, safe_symbols, symbol_map

__all__ = ["asmc_law", "SWITCHING_MODES"]

SWITCHING_MODES = ("sat", "sgn")


def asmc_law(f, h, x, *, switching: str = "sat") -> dict:
    """Build the ASMC law symbolically.

    Returns
    -------
    dict
        ``args`` (``x, xd, xd_dot, K, k, phi, Xi, sigma, varsigma, width, band``
        and the model parameters), ``outputs`` (``[u, s]``), ``rates`` (``[K']``),
        ``sizes``.
    """
    if switching not in SWITCHING_MODES:
        raise ValueError(
            f"switching = {switching!r} is invalid: allowed values are {SWITCHING_MODES}"
        )
    x = sm.Matrix(safe_symbols(x, name="x"))
    n = len(x)
    known = symbol_map(x)
    f = safe_matrix(f, name="f", symbols=known)
    if len(f) != n:
        raise ValueError(f"f must have {n} entries (one per state), got shape {f.shape}")
    f = f.reshape(n, 1)
    h = safe_matrix(h, name="h", symbols=known)
    m = h.cols
    if h.rows != n or m > n:
        raise ValueError(f"h must be {n} x m with m <= {n}, got {h.shape}")
    model = tuple(sorted((f.free_symbols | h.free_symbols) - set(x), key=lambda s: s.name))
    xd = sm.Matrix([sm.Symbol(f"xd_{i}", real=True) for i in range(n)])
    xd_dot = sm.Matrix([sm.Symbol(f"xd_dot_{i}", real=True) for i in range(n)])
    gains = sm.Matrix([sm.Symbol(f"K_{i}", real=True) for i in range(m)])
    k, phi, xi, sigma, varsigma, width, band = sm.symbols(
        "k phi Xi sigma varsigma width band", positive=True
    )
    h_pinv = left_inverse(h)
    s_full = x - xd
    s = h.T * s_full if m != n else s_full
    switch = [sat(si, phi) if switching == "sat" else sm.sign(si) for si in s]
    reaching = sm.Matrix([gains[i] * switch[i] for i in range(m)])
    correction = h * reaching if m != n else reaching
    u = h_pinv * (xd_dot - f - k * s_full - correction)
    rates = sm.Matrix(
        [
            adaptive_gain_rate(gains[i], sm.Abs(s[i]), xi, sigma, varsigma, width, band)
            for i in range(m)
        ]
    )
    args = (*x, *xd, *xd_dot, *gains, k, phi, xi, sigma, varsigma, width, band, *model)
    return {
        "args": args,
        "outputs": sm.Matrix.vstack(u, s),
        "rates": rates,
        "sizes": (n, m),
        "model": model,
    }
