"""The posture error and the kinematic adaptive sliding-mode law, eqs (47)–(63).

Posture error of O in the robot frame (Kanayama form), eqs (47)–(48)::

    q1 =  cos(psi)(xr - x) + sin(psi)(yr - y)
    q2 = -sin(psi)(xr - x) + cos(psi)(yr - y)
    q3 = psir - psi, wrapped to (-pi, pi]

Sliding surfaces (57) and the control (59)–(60), ``sgn`` replaced by a
saturation of width ``phi`` (Remark 1; by default the C1 one)::

    s1 = q1,  s2 = q3 + atan(q2 vr)
    u2 = [psidot_r + q2 vr'/D + vr^2 sin(q3)/D + K2 sat(s2/phi)] / (1 + vr q1 / D)
    u1 = q2 u2 + vr cos(q3) + K1 sat(s1/phi),        D = 1 + (q2 vr)^2

The error dynamics (54)–(56) with the robot's *actual* velocities (v, psidot)
give the exact time derivative of the desired velocities ``u = (v_d, psidot_d)``
by the chain rule; the dynamic controller uses it as ``x_d'``.
"""

from __future__ import annotations

from functools import cache
from types import MappingProxyType

import sympy as sm

from symbolic.adaptive import adaptive_gain_rate
from symbolic.functions import sat, smooth_sat

__all__ = ["posture_error", "kinematic_law", "error_dynamics"]


@cache
def posture_error() -> tuple[sm.Matrix, tuple]:
    """Eqs (47)–(48): ``[q1, q2, q3]`` of ``(xr, yr, psir, x, y, psi)``."""
    xr, yr, psir, x, y, psi = sm.symbols("xr yr psir x y psi", real=True)
    dx, dy = xr - x, yr - y
    e = psir - psi
    q = sm.Matrix(
        [
            sm.cos(psi) * dx + sm.sin(psi) * dy,
            -sm.sin(psi) * dx + sm.cos(psi) * dy,
            sm.atan2(sm.sin(e), sm.cos(e)),
        ]
    )
    return sm.ImmutableMatrix(q), (xr, yr, psir, x, y, psi)


def error_dynamics(q, vr, psidot_r, v, psidot) -> sm.Matrix:
    """Eqs (54)–(56) with the robot's velocities ``(v, psidot)``."""
    q1, q2, q3 = q
    return sm.Matrix(
        [vr * sm.cos(q3) - v + q2 * psidot, vr * sm.sin(q3) - q1 * psidot, psidot_r - psidot]
    )


SATURATIONS = {"smooth": smooth_sat, "linear": sat}


@cache
def kinematic_law(saturation: str = "smooth") -> dict:
    """The kinematic ASMC (57)–(60), its adaptive gains (21) and ``x_d'``.

    Parameters
    ----------
    saturation : {"smooth", "linear"}
        The function that replaces ``sgn`` (Remark 1): the C1 saturation
        :func:`symbolic.functions.smooth_sat` (default: its slope is
        continuous, so the exact ``x_d'`` — and the torque, through the
        dynamic controller's feedforward — does not jump when ``s`` enters
        the boundary layer), or the plain ``sat``.

    Returns
    -------
    dict with
        ``args`` : tuple of Symbol — ``q1 q2 q3 vr vr_dot psidot_r vr_ddot
        psidot_r_dot v psidot K1 K2 phi Xi sigma varsigma width band``;
        ``outputs`` : Matrix — ``[v_d, psidot_d, v_d_dot, psidot_d_dot, s1, s2,
        D60]`` (``D60`` the denominator of (60));
        ``gain_rates`` : Matrix — ``[K1', K2']`` by (21);
        ``pose_args``, ``pose_outputs``, ``pose_gain_rates`` — the same law
        with the posture error in front: arguments ``xr yr psir vr … x y psi v
        psidot K1 …``, outputs ``[q1, q2, q3, v_d, …, D60]``;
        ``lyapunov_rate`` : Expr — ``V'`` of (62) along (54)–(56) with the
        robot following ``(v_d, psidot_d)`` exactly (for eq (63)).
    """
    if saturation not in SATURATIONS:
        raise ValueError(
            f"saturation = {saturation!r} is invalid: allowed values are {tuple(SATURATIONS)}"
        )
    switch = SATURATIONS[saturation]
    q1, q2, q3 = sm.symbols("q1 q2 q3", real=True)
    vr, vr_dot, psidot_r, vr_ddot, psidot_r_dot = sm.symbols(
        "vr vr_dot psidot_r vr_ddot psidot_r_dot", real=True
    )
    v, psidot = sm.symbols("v psidot", real=True)
    k1, k2 = sm.symbols("K1 K2", real=True)
    phi, xi, sigma, varsigma, width, band = sm.symbols(
        "phi Xi sigma varsigma width band", positive=True
    )
    q = (q1, q2, q3)
    d = 1 + (q2 * vr) ** 2
    s1 = q1
    s2 = q3 + sm.atan(q2 * vr)
    denominator = 1 + vr * q1 / d
    u2 = (psidot_r + q2 * vr_dot / d + vr**2 * sm.sin(q3) / d + k2 * switch(s2, phi)) / denominator
    u1 = q2 * u2 + vr * sm.cos(q3) + k1 * switch(s1, phi)

    gain_rates = sm.Matrix(
        [
            adaptive_gain_rate(k1, sm.Abs(s1), xi, sigma, varsigma, width, band),
            adaptive_gain_rate(k2, sm.Abs(s2), xi, sigma, varsigma, width, band),
        ]
    )
    qdot = error_dynamics(q, vr, psidot_r, v, psidot)
    rates = {
        **dict(zip(q, qdot)),
        vr: vr_dot,
        vr_dot: vr_ddot,
        psidot_r: psidot_r_dot,
        k1: gain_rates[0],
        k2: gain_rates[1],
    }

    def total_derivative(expr):
        return sum((expr.diff(sym) * rate for sym, rate in rates.items()), sm.S.Zero)

    # V' of (62) along the kinematic model driven by (u1, u2) itself, eq (63).
    qdot_ideal = error_dynamics(q, vr, psidot_r, u1, u2)
    s2dot = sum((s2.diff(sym) * qdot_ideal[i] for i, sym in enumerate(q)), sm.S.Zero)
    s2dot += s2.diff(vr) * vr_dot
    lyapunov_rate = s1 * qdot_ideal[0] + s2 * s2dot

    args = (
        q1,
        q2,
        q3,
        vr,
        vr_dot,
        psidot_r,
        vr_ddot,
        psidot_r_dot,
        v,
        psidot,
        k1,
        k2,
        phi,
        xi,
        sigma,
        varsigma,
        width,
        band,
    )
    outputs = sm.Matrix([u1, u2, total_derivative(u1), total_derivative(u2), s1, s2, denominator])
    # The same law fed by the pose: the posture error (47)-(48) in front.
    q_of_pose, pose_args = posture_error()
    xr, yr, psir, x, y, psi = pose_args
    pose_map = dict(zip(q, q_of_pose))
    pose_law_args = (
        xr,
        yr,
        psir,
        vr,
        vr_dot,
        psidot_r,
        vr_ddot,
        psidot_r_dot,
        x,
        y,
        psi,
        *args[8:],
    )
    # Cached and shared: hand out immutable matrices and a read-only mapping,
    # so that no caller can change what later blocks are built from.
    return MappingProxyType(
        {
            "pose_args": pose_law_args,
            "pose_outputs": sm.ImmutableMatrix(
                sm.Matrix.vstack(q_of_pose, outputs.xreplace(pose_map))
            ),
            "pose_gain_rates": sm.ImmutableMatrix(gain_rates.xreplace(pose_map)),
            "args": args,
            "outputs": sm.ImmutableMatrix(outputs),
            "gain_rates": sm.ImmutableMatrix(gain_rates),
            "lyapunov_rate": lyapunov_rate,
            "surfaces": sm.ImmutableMatrix([s1, s2]),
        }
    )
