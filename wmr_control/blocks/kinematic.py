"""The kinematic adaptive sliding-mode controller, eqs (57)–(60) with (21).

The law is generated from :func:`symbolic.kinematic_smc.kinematic_law`. The
block's states are the adaptive gains ``K1, K2``; its outputs are the desired
velocities ``v_d, psidot_d`` (the paper's u1, u2) and their exact time
derivatives ``v_d_dot, psidot_d_dot`` (chain rule along the error dynamics
(54)–(56) with the robot's actual velocities), which the dynamic controller
needs as ``x_d'``.

The denominator of (60), ``1 + vr q1 / (1 + (q2 vr)^2)``, vanishes when
``vr q1 = -(1 + (q2 vr)^2)``; the block raises :class:`SimulationError` (with
the time) when its magnitude falls below ``kin_min_denominator`` rather than
divide by nearly zero.
"""

from __future__ import annotations

from functools import cache

import control as ct

from symbolic.codegen import generate
from symbolic.kinematic_smc import kinematic_law
from wmr_control.core.errors import SimulationError
from wmr_control.core.parameters import LastCall, Param, ParamSet, by_params

__all__ = ["KINEMATIC_PARAMS", "kinematic_controller"]

KINEMATIC_INPUTS = (
    "xr",
    "yr",
    "psir",
    "vr",
    "vr_dot",
    "psidot_r",
    "vr_ddot",
    "psidot_r_dot",
    "x",
    "y",
    "psi",
    "v",
    "psidot",
)
KINEMATIC_OUTPUTS = (
    "q1",
    "q2",
    "q3",
    "v_d",
    "psidot_d",
    "v_d_dot",
    "psidot_d_dot",
    "s1",
    "s2",
    "K1",
    "K2",
)

KINEMATIC_PARAMS = ParamSet(
    "kin",
    [
        Param(
            "phi", 0.05, "m or rad", "boundary-layer width of sat(s/phi) replacing sgn (Remark 1)"
        ),
        Param("Xi", 0.5, "1/s", "adaptation rate Xi of (21) for K1, K2 (the paper's (70) value)"),
        Param("sigma", 0.8, "m/s or rad/s", "floor and floor rate sigma of (21) for K1, K2"),
        Param(
            "varsigma", 0.08, "m or rad", "threshold varsigma of (21): K grows while |s| > varsigma"
        ),
        Param(
            "width", 0.02, "m or rad", "width of sat((|s|-varsigma)/width) replacing sgn in (21)"
        ),
        Param(
            "band",
            0.01,
            "m/s or rad/s",
            "band above sigma over which (21)'s floor switch is blended",
        ),
        Param("min_denominator", 1e-3, "-", "smallest |1 + vr q1/(1+(q2 vr)^2)| of (60) accepted"),
        Param(
            "derivative",
            "exact",
            "-",
            "x_d' for the dynamic loop: exact chain rule, or zero",
            "choice",
            ("exact", "none"),
        ),
        Param(
            "saturation",
            "smooth",
            "-",
            "sgn replaced by the C1 saturation (continuous x_d') or the plain sat",
            "choice",
            ("smooth", "linear"),
        ),
    ],
)


@cache
def _kinematic_function(saturation: str = "smooth"):
    law = kinematic_law(saturation)
    exprs = list(law["pose_outputs"]) + list(law["pose_gain_rates"])
    return generate("kinematic_asmc", exprs, law["pose_args"])


def kinematic_controller(
    params: dict | None = None, *, name: str = "kinematic"
) -> ct.NonlinearIOSystem:
    """The kinematic adaptive SMC, with the posture error (47)–(48) in front.

    Parameters
    ----------
    params : dict, optional
        Overrides of :data:`KINEMATIC_PARAMS` (keys ``kin_*`` or bare names).
    name : str, optional

    Returns
    -------
    NonlinearIOSystem
        Inputs: the reference ``xr, yr, psir, vr, vr_dot, psidot_r, vr_ddot,
        psidot_r_dot`` and the robot's ``x, y, psi, v, psidot``; states ``K1,
        K2``; outputs ``q1, q2, q3`` (the posture error, the same function as
        :func:`wmr_control.blocks.reference.posture_error_block`; computing it here
        saves the loop one pass of signal propagation), ``v_d`` (m/s),
        ``psidot_d`` (rad/s), ``v_d_dot``, ``psidot_d_dot``, ``s1``, ``s2``,
        ``K1``, ``K2``.
        Start the gains at ``kin_sigma`` (the floor of (21)) unless you know
        better.

    Examples
    --------
    On the reference (zero error) the desired velocities are the reference's:

    >>> kin = kinematic_controller()
    >>> ref = [0.0, 0.0, 0.0, 1.2, 0.0, 0.3, 0.0, 0.0]
    >>> y = kin.output(0, [0.8, 0.8], ref + [0.0, 0.0, 0.0, 1.2, 0.3])
    >>> [round(float(v), 6) for v in y[3:5]]
    [1.2, 0.3]
    """
    defaults = KINEMATIC_PARAMS.defaults(params)
    resolve = KINEMATIC_PARAMS.resolver()
    law_names = ("phi", "Xi", "sigma", "varsigma", "width", "band")

    def law_arguments(params):
        p = resolve(params)
        return p, _kinematic_function(p["saturation"]).scalar, tuple(p[k] for k in law_names)

    prepared = by_params(law_arguments)
    last = LastCall()

    def evaluate(time, x, u, params):
        key = (x[0], x[1], *u)
        hit = last.get(key, params)
        if hit is not None:
            return hit
        p, fn, tail = prepared(params)
        try:
            out = fn(*u, x[0], x[1], *tail)
        except ZeroDivisionError:
            raise SimulationError(
                "kinematic law (60): division by zero (denominator 1 + vr q1/(1 + (q2 vr)^2) "
                "= 0, or vr = 0)",
                time=float(time),
                signal="psidot_d",
            ) from None
        if not abs(out[9]) >= p["min_denominator"]:
            raise SimulationError(
                f"kinematic law (60): denominator 1 + vr q1/(1 + (q2 vr)^2) = {out[9]:.3g} "
                f"(|.| < kin_min_denominator = {p['min_denominator']:g})",
                time=float(time),
                signal="psidot_d",
            )
        if p["derivative"] == "none":
            out[5] = out[6] = 0.0
        return last.put(key, params, out)

    def output(time, x, u, params):
        out = evaluate(time, x.tolist(), u.tolist(), params)
        return [*out[:9], x[0], x[1]]

    def rates(time, x, u, params):
        return evaluate(time, x.tolist(), u.tolist(), params)[10:12]

    return ct.nlsys(
        rates,
        output,
        inputs=list(KINEMATIC_INPUTS),
        outputs=list(KINEMATIC_OUTPUTS),
        states=["K1", "K2"],
        name=name,
        params=defaults,
    )
