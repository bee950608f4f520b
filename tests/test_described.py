"""What a robot description carries reaches the loop (the torque limit)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from symbolic.robot import paper_robot
from symbolic.urdf import load_urdf
from wmr_control.loop.closed_loop import closed_loop, described_params
from wmr_control.loop.simulate import simulate

FIXTURES = Path(__file__).parent / "fixtures" / "urdf"


def test_the_torque_limit_of_a_description_is_the_actuators():
    robot = replace(paper_robot(), torque_limit=8.0)
    assert described_params(robot, None) == {"act_tau_max": 8.0}
    assert described_params(robot, {"act_tau_max": 3.0}) == {"act_tau_max": 3.0}  # yours wins
    assert described_params(paper_robot(), {}) == {}  # no limit given: the paper's 15 N m
    loop = closed_loop("sim1", robot=robot, fused=False)
    assert loop.params["act_tau_max"] == 8.0
    assert closed_loop("sim1", fused=False).params.get("act_tau_max", 15.0) == 15.0


@pytest.mark.parametrize(
    ("name", "effort"), [("unequal_wheels.urdf", 10.0), ("mast_casters.urdf", 20.0)]
)
def test_a_urdf_effort_limit_reaches_the_loop(name, effort):
    """Issue: notebook 07 printed 'torque limit 100 N m' while the loop kept 15."""
    robot = load_urdf(FIXTURES / name)
    assert robot.torque_limit == effort  # the smaller of the two wheels' <limit effort>
    assert closed_loop("sim1", robot=robot, fused=True).params["act_tau_max"] == effort
    sampled = closed_loop("sim1", robot=robot, sample_time=0.005)
    assert sampled.params["act_tau_max"] == effort


def test_the_applied_torque_never_exceeds_the_described_limit():
    robot = replace(paper_robot(), torque_limit=4.0)
    loop = closed_loop("sim1", robot=robot, fused=True)
    from wmr_control.loop.closed_loop import initial_state

    x0 = initial_state(loop, [0.0, -0.5, 0.0, 0.0, 0.0])
    res = simulate(loop, x0, t_final=2.0)
    tau = np.abs(np.vstack([res["tau_R"], res["tau_L"]]))
    assert tau.max() == pytest.approx(4.0, abs=1e-9)  # saturated at 4 N m, not 15
    assert np.abs(np.vstack([res["tau_R_cmd"], res["tau_L_cmd"]])).max() > 4.0
