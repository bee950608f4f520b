"""Sensor models: ideal by default, quantised encoders differenced, odometry,
a seeded gyro with bias and white noise, and their validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_control.blocks.sensors import Sensors, sensor_initial_state, sensor_system

R, D = 0.08, 0.145


def _drive(blk, ts, n, v, psidot, pose0=(0.0, 0.0, 0.0)):
    """Feed the block the exact motion at constant (v, psidot) for n samples;
    return (true states, measurements) per sample."""
    x0, y0, p0 = pose0
    xs = sensor_initial_state(pose0)
    truth, meas = [], []
    for k in range(n):
        t = k * ts
        psi = p0 + psidot * t
        if psidot:
            rad = v / psidot
            x = x0 + rad * (math.sin(psi) - math.sin(p0))
            y = y0 - rad * (math.cos(psi) - math.cos(p0))
        else:
            x, y = x0 + v * t * math.cos(p0), y0 + v * t * math.sin(p0)
        th_r, th_l = (v + D * psidot) * t / R, (v - D * psidot) * t / R
        u = [x, y, psi, v, psidot, th_r, th_l]
        meas.append(np.asarray(blk.output(t, xs, u), dtype=float))
        xs = np.asarray(blk.dynamics(t, xs, u), dtype=float)
        truth.append(np.array(u[:5]))
    return np.array(truth), np.array(meas)


def test_default_is_ideal_and_exact():
    assert Sensors().ideal and Sensors().describe() == "ideal"
    blk = sensor_system(None, 0.01)
    assert blk.dt == 0.01 and blk.output_labels[0] == "meas_x"
    truth, meas = _drive(blk, 0.01, 50, 0.8, 0.6)
    np.testing.assert_array_equal(meas, truth)


def test_encoder_velocities_are_differenced_counts_within_one_count():
    ts, counts = 0.005, 1024
    blk = sensor_system(Sensors(encoder_counts=counts), ts, wheel_radius=R, half_track=D)
    truth, meas = _drive(blk, ts, 400, 0.9, 0.7)
    quantum = 2 * math.pi / counts  # one count (rad)
    # v = r (dR + dL) / (2 Ts): at most one count per wheel wrong.
    dv = np.abs(meas[1:, 3] - truth[1:, 3])
    dw = np.abs(meas[1:, 4] - truth[1:, 4])
    assert dv.max() <= R * quantum / ts + 1e-12
    assert dw.max() <= R * quantum / (D * ts) + 1e-12
    assert dv.max() > 0.1 * R * quantum / ts  # quantised: not exact
    # Averaged over the run, the counts lose nothing (no drift).
    assert meas[1:, 3].mean() == pytest.approx(
        truth[1:, 3].mean(), abs=R * quantum / (400 * ts) * 2
    )
    # The pose is the truth (pose="truth").
    np.testing.assert_array_equal(meas[:, :3], truth[:, :3])


def test_a_velocity_window_divides_the_quantum():
    from wmr_control.blocks.sensors import sensor_states

    ts, counts, window = 0.002, 1024, 5
    s = Sensors(encoder_counts=counts, velocity_window=window)
    blk = sensor_system(s, ts, wheel_radius=R, half_track=D)
    assert len(blk.state_labels) == len(sensor_states(s)) == 7 + 1 + 2 * window
    xs = np.zeros(len(blk.state_labels))
    truth, meas = [], []
    for k in range(300):
        t = k * ts
        u = [0.0, 0.0, 0.0, 0.9, 0.7, (0.9 + D * 0.7) * t / R, (0.9 - D * 0.7) * t / R]
        meas.append(blk.output(t, xs, u)[3:5])
        xs = np.asarray(blk.dynamics(t, xs, u), dtype=float)
        truth.append(u[3:5])
    err = np.abs(np.array(meas) - np.array(truth))[window:]
    quantum = 2 * math.pi / counts
    assert err[:, 0].max() <= R * quantum / (window * ts) + 1e-12
    assert err[:, 1].max() <= R * quantum / (D * window * ts) + 1e-12
    with pytest.raises(ValueError, match="velocity_window = 0 is invalid"):
        Sensors(velocity_window=0)


def test_odometry_on_exact_counts_follows_the_robot():
    ts = 0.005
    blk = sensor_system(Sensors(pose="odometry"), ts, wheel_radius=R, half_track=D)
    truth, meas = _drive(blk, ts, 400, 0.9, 0.7, pose0=(0.2, -0.1, 0.5))
    # Midpoint odometry on a circle: heading exact, position to O(dpsi^3) per step.
    np.testing.assert_allclose(meas[:, 2], truth[:, 2], atol=1e-12)
    assert np.abs(meas[:, :2] - truth[:, :2]).max() < 1e-6
    # Quantised counts: the heading error stays within one count's worth.
    blk = sensor_system(
        Sensors(encoder_counts=1024, pose="odometry"), ts, wheel_radius=R, half_track=D
    )
    truth, meas = _drive(blk, ts, 400, 0.9, 0.7, pose0=(0.2, -0.1, 0.5))
    assert np.abs(meas[:, 2] - truth[:, 2]).max() <= R * 2 * math.pi / 1024 / D + 1e-12


def test_gyro_is_seeded_with_bias_and_white_noise():
    ts, density, bias = 0.002, 0.01, 0.05
    s = Sensors(gyro_noise=density, gyro_bias=bias, yaw_rate="gyro", seed=7)
    blk = sensor_system(s, ts)
    _, a = _drive(blk, ts, 3000, 0.5, 0.3)
    _, b = _drive(sensor_system(s, ts), ts, 3000, 0.5, 0.3)
    np.testing.assert_array_equal(a, b)  # same seed, same noise
    err = a[:, 4] - 0.3
    sd = density / math.sqrt(ts)
    assert err.mean() == pytest.approx(bias, abs=4 * sd / math.sqrt(len(err)))
    assert err.std() == pytest.approx(sd, rel=0.06)
    _, c = _drive(sensor_system(Sensors(**{**s.as_dict(), "seed": 8}), ts), ts, 100, 0.5, 0.3)
    assert not np.array_equal(c[:, 4], a[:100, 4])
    # Calling the output twice at a sample gives the same reading.
    x0 = sensor_initial_state([0, 0, 0])
    u = [0, 0, 0, 0.5, 0.3, 0.0, 0.0]
    assert blk.output(0.01, x0, u)[4] == blk.output(0.01, x0, u)[4]


def test_odometry_with_gyro_integrates_the_gyro_heading():
    ts = 0.005
    s = Sensors(pose="odometry_gyro", gyro_bias=0.02)
    _, meas = _drive(sensor_system(s, ts), ts, 201, 0.5, 0.3)
    # A bias of 0.02 rad/s drifts the heading by 0.02 rad/s x 1 s.
    assert meas[-1, 2] - 0.3 * 200 * ts == pytest.approx(0.02 * 200 * ts, rel=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            {"encoder_counts": 0},
            r"Sensors.encoder_counts = 0 is invalid: must be a positive integer",
        ),
        ({"encoder_counts": 10.5}, "encoder_counts = 10.5 is invalid"),
        ({"gyro_noise": -1.0}, r"gyro_noise = -1.0 is invalid: must be >= 0"),
        ({"gyro_bias": math.nan}, "gyro_bias = nan is invalid"),
        ({"pose": "gps"}, r"pose = 'gps' is invalid: allowed values are \('truth'"),
        ({"yaw_rate": "imu"}, r"yaw_rate = 'imu' is invalid"),
        ({"seed": 1.5}, "seed = 1.5 is invalid"),
        ({"wheel_radius": -0.1}, "wheel_radius = -0.1 is invalid"),
    ],
)
def test_invalid_sensors_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Sensors(**kwargs)


def test_sensor_block_refuses_a_bad_sample_time():
    with pytest.raises(ValueError, match=r"sample_time = 0 is invalid"):
        sensor_system(Sensors(), 0)
    with pytest.raises(TypeError, match="sensors must be a Sensors"):
        sensor_system({"encoder_counts": 10}, 0.01)
