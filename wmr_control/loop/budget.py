"""What every loop's run is bounded by: the divergence limit, the states it
watches, and the budget of right-hand-side calls (one rule for the
continuous, fused, sampled and batch runs)."""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = [
    "DIVERGENCE_LIMIT",
    "MAX_DEFAULT_RHS_BUDGET",
    "MIN_RHS_BUDGET",
    "RHS_BUDGET_PER_SECOND",
    "UNMONITORED_PREFIXES",
    "UNMONITORED_STATES",
    "check_budget",
    "default_budget",
    "monitored",
]

#: Largest magnitude accepted for a monitored state or a posture error
#: (positions and headings are not monitored: map coordinates may be large).
DIVERGENCE_LIMIT = 1e6
#: States whose size says nothing about divergence (absolute pose, heading
#: integrals, the Table 3 integrals).
UNMONITORED_STATES = ("plant_x", "plant_y", "plant_psi", "reference_psir_int")
UNMONITORED_PREFIXES = ("metrics_",)
#: Right-hand-side calls allowed per simulated second (and at least
#: ``MIN_RHS_BUDGET``) when ``max_rhs_calls`` is not given.
RHS_BUDGET_PER_SECOND = 50_000
MIN_RHS_BUDGET = 200_000
#: The most calls a run gets without asking (``max_rhs_calls``): a few
#: seconds as machine code, minutes in Python, whatever ``t_final`` is, so a
#: run of 10^6 simulated seconds is refused before it starts (an RK4 run)
#: or stops at its budget with a message, instead of running for hours.
MAX_DEFAULT_RHS_BUDGET = 20_000_000


def monitored(labels) -> np.ndarray:
    """Which states the divergence check watches (a boolean mask)."""
    return np.array(
        [
            lbl not in UNMONITORED_STATES and not lbl.startswith(UNMONITORED_PREFIXES)
            for lbl in labels
        ],
        dtype=bool,
    )


def default_budget(t_final: float) -> int:
    """The right-hand-side budget of a run of ``t_final`` seconds (at most
    :data:`MAX_DEFAULT_RHS_BUDGET`)."""
    per_second = RHS_BUDGET_PER_SECOND * min(float(t_final), MAX_DEFAULT_RHS_BUDGET)
    return max(MIN_RHS_BUDGET, min(MAX_DEFAULT_RHS_BUDGET, int(per_second)))


def check_budget(
    max_rhs_calls,
    t_final: float,
    method: str | None = None,
    step: float | None = None,
    step_name: str = "max_step",
) -> int:
    """``max_rhs_calls`` checked (default :func:`default_budget`); for a
    fixed-step RK4 run (``method="rk4"``, steps of ``step`` s, the argument
    ``step_name``) the calls it needs are counted before it starts and a run
    that needs more is refused."""
    if max_rhs_calls is None:
        max_rhs_calls = default_budget(t_final)
    if not (
        isinstance(max_rhs_calls, numbers.Integral)
        and not isinstance(max_rhs_calls, bool)
        and max_rhs_calls > 0
    ):
        raise ValueError(f"max_rhs_calls = {max_rhs_calls!r} is invalid: must be a positive int")
    if method == "rk4" and step is not None:
        needed = 4 * math.ceil(float(t_final) / float(step))
        if needed > max_rhs_calls:
            raise ValueError(
                f"{step_name} = {step!r} is invalid for t_final = {t_final!r}: RK4 needs "
                f"{needed} right-hand-side calls, more than max_rhs_calls = {max_rhs_calls} "
                f"(a larger {step_name}, a shorter run, or a larger max_rhs_calls)"
            )
    return int(max_rhs_calls)
