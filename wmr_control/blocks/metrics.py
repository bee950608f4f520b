"""Table 3 of the paper: the integrals of the squared errors and torques.

The integrals are states of a block (:func:`cost_integrals`), so the solver
integrates them to its own tolerance, independent of the output time grid.
"""

from __future__ import annotations

import control as ct

from wmr_control.core.parameters import ParamSet
from wmr_control.core.signals import METRIC_NAMES, METRIC_SIGNALS, METRIC_UNITS
from wmr_control.engine.blocksystem import declared_block
from wmr_control.engine.declaration import BlockSpec, Declaration, cached_factory, signal_symbols

__all__ = ["METRIC_SIGNALS", "METRIC_NAMES", "METRIC_UNITS", "cost_integrals", "metrics_spec"]


def _declare() -> Declaration:
    s = signal_symbols((*METRIC_SIGNALS, *METRIC_NAMES))
    return Declaration(
        "metrics",
        inputs=METRIC_SIGNALS,
        states=METRIC_NAMES,
        outputs=METRIC_NAMES,
        output_exprs=[s[m] for m in METRIC_NAMES],
        rate_exprs=[s[q] ** 2 for q in METRIC_SIGNALS],
        symbols=s,
        params=ParamSet("metrics", []),
        equations="Table 3",
    )


@cached_factory
def metrics_spec() -> BlockSpec:
    """The declared integrators of Table 3."""
    return BlockSpec("metrics", ParamSet("metrics", []), _declare, key=("metrics",))


def cost_integrals(name: str = "metrics") -> ct.NonlinearIOSystem:
    """Integrators of ``q1^2, q2^2, q3^2, tau_R^2, tau_L^2`` (Table 3).

    Inputs ``q1, q2, q3, tau_R, tau_L``; states and outputs ``int_q1_sq``,
    ``int_q2_sq``, ``int_q3_sq``, ``int_tauR_sq``, ``int_tauL_sq``.
    """
    return declared_block(metrics_spec(), name=name)
