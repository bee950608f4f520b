"""The adaptive gain law of Plestan et al. (2010), eq (21)::

    mu' = Xi |s| sgn(|s| - varsigma)   if mu > sigma
    mu' = sigma                        if mu <= sigma

Both switches are handled deliberately (Remark 1 and the docs):

- ``sgn(|s| - varsigma)`` becomes ``sat((|s| - varsigma) / width)``;
- the floor switch at ``mu = sigma`` becomes a linear blend over
  ``sigma <= mu <= sigma + band``: the rate is ``sigma`` at the floor and the
  adaptation rate from ``sigma + band`` up, so the gain never drops below
  ``sigma`` and the right-hand side stays continuous.

With ``width -> 0`` and ``band -> 0`` the law is exactly (21).
"""

from __future__ import annotations

import sympy as sm

from symbolic.functions import sat

__all__ = ["adaptive_gain_rate"]


def adaptive_gain_rate(mu, s_abs, xi, sigma, varsigma, width, band) -> sm.Expr:
    """Rate of the adaptive gain ``mu`` driven by ``|s|`` (eq (21), regularised)."""
    adapt = xi * s_abs * sat(s_abs - varsigma, width)
    blend = (mu - sigma) / band
    return sm.Piecewise(
        (sigma, mu <= sigma),
        (adapt, mu >= sigma + band),
        (blend * adapt + (1 - blend) * sigma, True),
    )
