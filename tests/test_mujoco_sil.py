"""Software in the loop: the generated C controller drives the MuJoCo robot.

The C library of ``export-c`` (``implementation="c"``) runs the same
discrete program as the Python controller, so on the same MuJoCo plant
(deterministic) the two runs must agree to rounding; the encoders count the
MuJoCo wheel joints, so a wheel that spins on ice shows in the measurement
and not in the robot's motion."""

from __future__ import annotations

import numpy as np
import pytest

#: Ts = 5 ms, 4096-count encoders with odometry, one sample of computation delay.
SAMPLE_TIME = 0.005


def _run(implementation: str, friction: float, t_final: float):
    pytest.importorskip("mujoco")
    from wmr_control import closed_loop
    from wmr_control.blocks.reference import PATHS
    from wmr_control.blocks.sensors import Sensors
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.physics import mujoco_plant

    loop = closed_loop(
        PATHS["sim1"](),
        controller="oasmc",
        sample_time=SAMPLE_TIME,
        implementation=implementation,
        plant=mujoco_plant(friction=friction),
        sensors=Sensors(encoder_counts=4096, pose="odometry"),
        delay=1,
    )
    return loop.simulate(t_final, SCENARIOS["sim1"].plant_state)


def test_the_c_controller_on_mujoco_equals_the_python_one():
    from wmr_control.engine.ccode import c_compiler

    if c_compiler() is None:
        pytest.skip("no C compiler")
    py, c = _run("python", 1.0, 0.25), _run("c", 1.0, 0.25)
    assert list(py.signals) == list(c.signals) and len(py.time) == 51
    # Every signal, the MuJoCo plant's included (measured: 8.5e-13 at most
    # over 0.5 s, in a wheel's normal force of 21 N).
    for name in py.signals:
        a, b = np.asarray(py[name], dtype=float), np.asarray(c[name], dtype=float)
        assert np.max(np.abs(a - b)) <= 1e-9, name
    # It did run closed loop: the delay holds zero torque over the first
    # sample, then the controller pushes.
    tau = np.asarray(c["tau_R_cmd"])
    assert tau[0] == 0.0 and abs(tau[1]) > 0.1


def test_the_encoders_count_the_mujoco_wheels_not_the_robot():
    dry, ice = _run("python", 1.0, 0.25), _run("python", 0.05, 0.25)
    # One count of 4096 over 5 ms is 2 pi 0.08 / 4096 / 0.005 = 0.0245 m/s:
    # on a dry floor the measured speed is the robot's within two counts ...
    count = 2 * np.pi * 0.08 / 4096 / SAMPLE_TIME
    gap = np.abs(np.asarray(dry["meas_v"]) - np.asarray(dry["v"]))
    assert gap[1:].max() < 2 * count
    # ... on ice the wheels spin (slip > 1 m/s) and the encoders see them
    # spin, while the robot barely moves faster.
    assert np.asarray(ice["slip_R"]).max() > 1.0
    excess = np.asarray(ice["meas_v"]) - np.asarray(ice["v"])
    assert excess.max() > 0.5
