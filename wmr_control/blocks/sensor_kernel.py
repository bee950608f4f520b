"""The sensor equations of one sample, on plain floats: one definition for
the Python sensor block and the machine-code sampled loop.

:func:`sensor_step` is written in the subset of Python that numba compiles
(scalars, 1-D float arrays, loops, ``math``). The Python block
(:func:`wmr_control.blocks.sensors.sensor_system`) calls it as it is; the
sampled loop's generated module (:func:`wmr_control.loop.sampled.compiled_module`)
includes this file's source and compiles it with the rest of the loop, so
the two cannot drift apart. The gyro's noise is an argument (a standard
normal number per sample, drawn by the caller from the sensors' seed and
the sample index), not drawn here: both callers draw the same numbers.

The configuration vector ``cfg`` (:data:`CFG_FIELDS`, built by
:func:`wmr_control.blocks.sensors.sensor_config`):

====  =========================================================
0     encoder step 2 pi / N (rad), 0 for exact encoders
1-3   r_R, r_L, d (m): the wheels the odometry believes in
4     Ts (s)
5     pose: 0 truth, 1 odometry, 2 odometry with the gyro's heading
6     yaw rate: 0 encoders, 1 gyro
7     uses the gyro: 0 or 1
8     gyro bias (rad/s)
9     gyro noise per sample, ``gyro_noise / sqrt(Ts)`` (rad/s)
10    velocity window M (samples)
11    exact samples of v, psidot (exact encoders, pose from truth): 0 or 1
====  =========================================================

The state (:func:`wmr_control.blocks.sensors.sensor_states`): ``started,
theta_R_prev, theta_L_prev, x_odo, y_odo, psi_odo, gyro_prev`` and, with a
window ``M > 1``, ``seen`` and the last ``M`` counts of each wheel.
"""

import math

CFG_FIELDS = (
    "encoder_step",
    "r_R",
    "r_L",
    "d",
    "sample_time",
    "pose",
    "yaw_rate",
    "uses_gyro",
    "gyro_bias",
    "gyro_sigma",
    "window",
    "exact",
)


def encoder_angle(theta, step):
    """The angle an encoder reports: a whole number of counts (rad)."""
    if step <= 0.0:
        return theta
    return math.floor(theta / step) * step


def sensor_step(state, true, cfg, noise, meas, nxt):
    """One sample of the sensors: ``meas`` (x, y, psi, v, psidot as the
    controller gets them) and ``nxt`` (the state at the next sample) from
    ``state``, the ``true`` x, y, psi, v, psidot, theta_R, theta_L, the
    configuration ``cfg`` and the gyro's standard normal ``noise``."""
    step = cfg[0]
    r_R = cfg[1]
    r_L = cfg[2]
    d = cfg[3]
    ts = cfg[4]
    pose = int(cfg[5])
    yaw_gyro = int(cfg[6])
    uses_gyro = int(cfg[7])
    window = int(cfg[10])
    exact = int(cfg[11])
    x = true[0]
    y = true[1]
    psi = true[2]
    v = true[3]
    psidot = true[4]
    a_r = encoder_angle(true[5], step)
    a_l = encoder_angle(true[6], step)
    g = 0.0
    if uses_gyro:
        g = psidot + cfg[8] + cfg[9] * noise
    seen = 0
    if window > 1:
        seen = int(state[7])
    if state[0] != 0.0:
        d_r = a_r - state[1]
        d_l = a_l - state[2]
        ds = (r_R * d_r + r_L * d_l) / 2.0
        dpsi_enc = (r_R * d_r - r_L * d_l) / (2.0 * d)
        v_enc = ds / ts
        psidot_enc = dpsi_enc / ts
        if window > 1:  # differences over the last j <= window samples
            j = min(seen, window)
            w_r = a_r - state[8 + j - 1]
            w_l = a_l - state[8 + window + j - 1]
            v_enc = (r_R * w_r + r_L * w_l) / 2.0 / (j * ts)
            psidot_enc = (r_R * w_r - r_L * w_l) / (2.0 * d) / (j * ts)
        dpsi = dpsi_enc
        if pose == 2:
            dpsi = ts * (state[6] + g) / 2.0
        heading = state[5] + dpsi / 2.0
        x_n = state[3] + ds * math.cos(heading)
        y_n = state[4] + ds * math.sin(heading)
        psi_n = state[5] + dpsi
    else:  # the first sample: true velocities, odometry at the true pose
        v_enc = v
        psidot_enc = psidot
        x_n = x
        y_n = y
        psi_n = psi
    if exact:
        v_enc = v  # exact samples, no differencing
        psidot_enc = psidot
    if pose == 0:
        meas[0] = x
        meas[1] = y
        meas[2] = psi
    else:
        meas[0] = x_n
        meas[1] = y_n
        meas[2] = psi_n
    meas[3] = v_enc
    meas[4] = g if yaw_gyro else psidot_enc
    nxt[0] = 1.0
    nxt[1] = a_r
    nxt[2] = a_l
    nxt[3] = x_n
    nxt[4] = y_n
    nxt[5] = psi_n
    nxt[6] = g
    if window > 1:
        nxt[7] = float(min(seen + 1, window))
        for i in range(window - 1, 0, -1):  # newest first: shift the history
            nxt[8 + i] = state[8 + i - 1]
            nxt[8 + window + i] = state[8 + window + i - 1]
        nxt[8] = a_r
        nxt[8 + window] = a_l
