"""The paper's two simulations (Section 3.3) and their Table 3 values."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Scenario", "SCENARIOS", "PAPER_EVENTS", "PAPER_TABLE3", "get_scenario"]


@dataclass(frozen=True)
class Scenario:
    """One experiment of Section 3.3.

    Attributes
    ----------
    name : str
    path : str or pair
        The reference path (see :func:`wmr_control.blocks.reference.reference_generator`).
    plant_state : tuple of 5 floats
        The robot at t = 0: ``x, y`` (m), ``psi`` (rad), ``v`` (m/s), ``psidot`` (rad/s).
    t_final : float
        Final time (s). The paper does not state it (an open point); 20 s
        covers the uncertainty (5 s) and friction (8 s) events and about two
        periods of Simulation I's figure-eight.
    description : str
    params : dict
        Parameters the scenario sets on the closed loop. For the paper's two
        simulations: the events of Section 3.3 (:data:`PAPER_EVENTS`), which
        the plant alone does not have (:func:`wmr_control.blocks.plant.wmr_plant`).
    """

    name: str
    path: object
    plant_state: tuple
    t_final: float = 20.0
    description: str = ""
    params: dict = field(default_factory=dict)


#: The events of Section 3.3, common to Simulations I and II: +25 % on the
#: mass properties from 5 s, the friction (68) with F_C = 1.5, B = 0.8 from
#: 8 s, acting as a torque on each wheel (docs/design.md, section 6).
PAPER_EVENTS = {
    "plant_uncertainty_time": 5.0,
    "plant_uncertainty_scale": 1.25,
    "plant_friction_time": 8.0,
    "plant_friction_FC": 1.5,
    "plant_friction_B": 0.8,
    "plant_friction_mode": "wheel_torque",
}

SCENARIOS = {
    "sim1": Scenario(
        "sim1",
        "sim1",
        (-0.3, -0.1, math.radians(30.0), 1.0, 0.0),
        description="Simulation I: xr = sin(0.6 t), yr = sin(1.2 t), eq (69)",
        params=dict(PAPER_EVENTS),
    ),
    "sim2": Scenario(
        "sim2",
        "sim2",
        (0.2, -0.1, math.radians(45.0), 0.1, 0.0),
        description="Simulation II: the rippled circle of eq (72)",
        params=dict(PAPER_EVENTS),
    ),
}

#: Table 3 of the paper: integrals over [0, t_f].
PAPER_TABLE3 = {
    "sim1": {
        "oasmc": {
            "int_q1_sq": 0.0019,
            "int_q2_sq": 0.131,
            "int_q3_sq": 0.0254,
            "int_tauR_sq": 48.975,
            "int_tauL_sq": 50.498,
        },
        "asmc": {
            "int_q1_sq": 0.0220,
            "int_q2_sq": 0.014,
            "int_q3_sq": 0.0272,
            "int_tauR_sq": 798.215,
            "int_tauL_sq": 768.637,
        },
    },
    "sim2": {
        "oasmc": {
            "int_q1_sq": 0.0026,
            "int_q2_sq": 0.1620,
            "int_q3_sq": 0.0186,
            "int_tauR_sq": 25.201,
            "int_tauL_sq": 28.975,
        },
        "asmc": {
            "int_q1_sq": 0.0025,
            "int_q2_sq": 0.1885,
            "int_q3_sq": 0.0242,
            "int_tauR_sq": 361.8294,
            "int_tauL_sq": 339.6624,
        },
    },
}


def get_scenario(name: str | Scenario) -> Scenario:
    """A scenario by name (``"sim1"``, ``"sim2"``) or the scenario itself."""
    if isinstance(name, Scenario):
        return name
    if name not in SCENARIOS:
        raise ValueError(f"scenario = {name!r} is invalid: allowed values are {tuple(SCENARIOS)}")
    return SCENARIOS[name]
