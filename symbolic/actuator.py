"""Actuator saturation ``tau = tau_max sat(tau_cmd / tau_max)`` (Section 3.3)."""

from __future__ import annotations

import sympy as sm

from symbolic.functions import sat

__all__ = ["saturation"]


def saturation() -> tuple[sm.Matrix, tuple]:
    """Saturated wheel torques of ``(tau_R_cmd, tau_L_cmd, tau_max)``."""
    tr, tl = sm.symbols("tau_R_cmd tau_L_cmd", real=True)
    tmax = sm.Symbol("tau_max", positive=True)
    return sm.Matrix([tmax * sat(tr, tmax), tmax * sat(tl, tmax)]), (tr, tl, tmax)
