"""wmr-control: composite optimal–robust control of a wheeled mobile robot.

Blocks are ``control.NonlinearIOSystem`` objects with named signals; see the
README for how they fit together (the paper's Fig. 5).
"""

from symbolic.wmr_model import WMRVariant
from wmr_control.actuator import actuator_saturation
from wmr_control.asmc import wmr_asmc
from wmr_control.closed_loop import closed_loop, initial_state
from wmr_control.composite import composite_controller, wmr_oasmc
from wmr_control.errors import SimulationError
from wmr_control.interconnect import sorted_interconnect
from wmr_control.kinematic import kinematic_controller
from wmr_control.metrics import cost_integrals
from wmr_control.plant import plant_parameters, wmr_plant
from wmr_control.reference import posture_error_block, reference_generator
from wmr_control.simulate import SimulationResult, run_scenario, simulate

__all__ = [
    "SimulationError",
    "SimulationResult",
    "WMRVariant",
    "actuator_saturation",
    "closed_loop",
    "composite_controller",
    "cost_integrals",
    "initial_state",
    "kinematic_controller",
    "plant_parameters",
    "posture_error_block",
    "reference_generator",
    "run_scenario",
    "simulate",
    "sorted_interconnect",
    "wmr_asmc",
    "wmr_oasmc",
    "wmr_plant",
]
__version__ = "0.1.0"
