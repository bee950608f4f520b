"""What every loop's run is bounded by: the divergence limit, the states it
watches, and the budget of right-hand-side calls (one rule for the
continuous, fused, sampled and batch runs)."""

from __future__ import annotations

import numpy as np

__all__ = [
    "DIVERGENCE_LIMIT",
    "MIN_RHS_BUDGET",
    "RHS_BUDGET_PER_SECOND",
    "UNMONITORED_PREFIXES",
    "UNMONITORED_STATES",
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
    """The right-hand-side budget of a run of ``t_final`` seconds."""
    return max(MIN_RHS_BUDGET, int(RHS_BUDGET_PER_SECOND * float(t_final)))
