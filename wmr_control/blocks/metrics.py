"""Table 3 of the paper: the integrals of the squared errors and torques.

The integrals are states of a block (:func:`cost_integrals`), so the solver
integrates them to its own tolerance, independent of the output time grid.
"""

from __future__ import annotations

import control as ct

__all__ = ["METRIC_SIGNALS", "METRIC_NAMES", "cost_integrals"]

#: Integrated signals and the Table 3 key of each integral.
METRIC_SIGNALS = ("q1", "q2", "q3", "tau_R", "tau_L")
METRIC_NAMES = ("int_q1_sq", "int_q2_sq", "int_q3_sq", "int_tauR_sq", "int_tauL_sq")
METRIC_UNITS = ("m^2 s", "m^2 s", "rad^2 s", "N^2 m^2 s", "N^2 m^2 s")


def cost_integrals(name: str = "metrics") -> ct.NonlinearIOSystem:
    """Integrators of ``q1^2, q2^2, q3^2, tau_R^2, tau_L^2`` (Table 3).

    Inputs ``q1, q2, q3, tau_R, tau_L``; states and outputs ``int_q1_sq``,
    ``int_q2_sq``, ``int_q3_sq``, ``int_tauR_sq``, ``int_tauL_sq``.
    """

    def rates(time, x, u, params):
        return [float(v) * float(v) for v in u]

    return ct.nlsys(
        rates,
        None,
        inputs=list(METRIC_SIGNALS),
        outputs=list(METRIC_NAMES),
        states=list(METRIC_NAMES),
        name=name,
    )
